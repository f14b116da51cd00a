"""One way to run per-shape work: in-process, on a local process pool, or on a Dask cluster.

:func:`map_shapes` is the only entry point; ingest uses it, and so does every later per-shape
stage (features, prediction). The same call runs

* **in-process** with ``jobs=1`` (no pickling; handy under a debugger);
* on a **local process pool** with ``jobs=N`` (the default: one worker per available core);
* on a **Dask distributed cluster** when ``scheduler="tcp://HOST:PORT"`` is given, or the
  environment variable ``PARTMINER_SCHEDULER`` is set. Dask is an optional extra
  (``pip install 'partminer[dask]'``), imported only here and only then. Workers must run the
  same partminer version and see the same file paths (a shared file system).

Either way one progress bar (tqdm, to stderr) counts finished items, and a failing item does not
stop the others: its exception comes back in the ``error`` slot of the result.

``fn`` must be picklable for the pool and Dask modes: a module-level function, or a
:func:`functools.partial` of one.
"""

from __future__ import annotations

import logging
import os
import sys
import uuid
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from .errors import ConfigError, PartminerError

log = logging.getLogger(__name__)

#: environment variable naming a Dask scheduler address (``tcp://HOST:PORT``)
SCHEDULER_ENV = "PARTMINER_SCHEDULER"
#: environment variable overriding the process start method (fork, forkserver, spawn)
START_METHOD_ENV = "PARTMINER_START_METHOD"
#: seconds to wait for a Dask scheduler to answer (env PARTMINER_SCHEDULER_TIMEOUT overrides)
CONNECT_TIMEOUT = 20.0

#: modules the forkserver imports once, so that every worker starts with them loaded
FORKSERVER_PRELOAD = ["numpy", "scipy.sparse", "scipy.spatial", "partminer.scene", "partminer.io",
                      "partminer.workspace", "partminer.ingest"]

# thread pools of numeric libraries: one thread per worker process, or N workers oversubscribe
_THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS")


def available_cores() -> int:
    """Cores this process may use (CPU affinity where the OS reports it)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def resolve_scheduler(scheduler: str | None) -> str | None:
    """The scheduler address in effect: the argument, else ``$PARTMINER_SCHEDULER``, else None."""
    if scheduler is None:
        scheduler = os.environ.get(SCHEDULER_ENV) or None
    if scheduler is not None and not isinstance(scheduler, str):
        return scheduler  # a distributed.Client
    if scheduler is not None and "://" not in scheduler:
        raise ConfigError(
            f"scheduler address {scheduler!r} must look like tcp://HOST:PORT (from --scheduler or "
            f"${SCHEDULER_ENV})"
        )
    return scheduler


def _worker_init() -> None:
    for var in _THREAD_VARS:
        os.environ.setdefault(var, "1")
    torch = sys.modules.get("torch")
    if torch is not None:  # already imported (fork start): limit its intra-op threads
        torch.set_num_threads(1)


def _progress(total: int | None, desc: str, enabled: bool):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc or None, file=sys.stderr, disable=not enabled,
                unit="item", dynamic_ncols=True, leave=True)


def map_shapes(
    fn: Callable[[Any], Any],
    items: Iterable[Any],
    jobs: int | None = None,
    scheduler: str | Any | None = None,
    desc: str = "",
    progress: bool = True,
) -> Iterator[tuple[Any, Any, BaseException | None]]:
    """Apply ``fn`` to every item, in parallel, yielding results as they finish.

    Parameters
    ----------
    fn : callable
        ``fn(item) -> result``; picklable unless ``jobs=1``.
    items : iterable
        Work items (paths, shape ids, ...); consumed up front.
    jobs : int, optional
        Local worker processes (default: the available cores). ``1`` runs in this process.
        Ignored when a scheduler is used.
    scheduler : str or distributed.Client, optional
        ``"tcp://HOST:PORT"`` of a Dask scheduler (default: ``$PARTMINER_SCHEDULER``), or a
        connected ``distributed.Client``.
    desc : str
        Label of the progress bar.
    progress : bool
        Show the progress bar (on stderr).

    Yields
    ------
    item, result, error
        In completion order. ``error`` is the exception ``fn`` raised (then ``result`` is None),
        or None. ``KeyboardInterrupt`` is not caught.
    """
    items = list(items)
    sched = resolve_scheduler(scheduler)
    if sched is not None:
        yield from _map_dask(fn, items, sched, desc, progress)
        return
    if jobs is None:
        jobs = available_cores()
    if not isinstance(jobs, int) or isinstance(jobs, bool) or jobs < 1:
        raise ConfigError(f"jobs must be a positive integer, got {jobs!r}")
    workers = min(jobs, len(items))
    if workers <= 1:
        yield from _map_serial(fn, items, desc, progress)
    else:
        yield from _map_pool(fn, items, workers, desc, progress)


def _map_serial(fn, items, desc, progress):
    with _progress(len(items), desc, progress) as bar:
        for item in items:
            try:
                res, err = fn(item), None
            except Exception as e:  # noqa: BLE001 - returned, not raised: one bad item never stops a batch
                res, err = None, e
            bar.update(1)
            yield item, res, err


def _start_method() -> str:
    import multiprocessing as mp

    m = os.environ.get(START_METHOD_ENV)
    if m:
        if m not in mp.get_all_start_methods():
            raise ConfigError(f"${START_METHOD_ENV}={m!r}: expected one of {mp.get_all_start_methods()}")
        return m
    # forkserver: safe with threads in the parent (tqdm, torch), cheap after the first worker
    return "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"


def _module_of(fn) -> str:
    f = getattr(fn, "func", fn)  # functools.partial
    return getattr(f, "__module__", None) or type(f).__module__


def _map_pool(fn, items, workers, desc, progress):
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    ctx = mp.get_context(_start_method())
    if ctx.get_start_method() == "forkserver":
        # set before the server starts (no effect later); import errors there are ignored
        ctx.set_forkserver_preload(list(dict.fromkeys([*FORKSERVER_PRELOAD, _module_of(fn)])))
    window = 4 * workers  # bounded number of submitted-but-unfinished items
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init)
    log.debug("process pool: %d workers (%s), %d items", workers, ctx.get_start_method(), len(items))
    pending: dict = {}
    it = iter(items)
    done_all = False
    try:
        with _progress(len(items), desc, progress) as bar:
            while True:
                while not done_all and len(pending) < window:
                    try:
                        item = next(it)
                    except StopIteration:
                        done_all = True
                        break
                    pending[pool.submit(fn, item)] = item
                if not pending:
                    break
                finished, _ = wait(list(pending), return_when=FIRST_COMPLETED)
                for fut in finished:
                    item = pending.pop(fut)
                    try:
                        res, err = fut.result(), None
                    except Exception as e:  # noqa: BLE001 - includes BrokenProcessPool when a worker died
                        res, err = None, e
                    bar.update(1)
                    yield item, res, err
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _import_distributed():
    try:
        import distributed
    except ImportError as e:
        raise PartminerError(
            "running on a Dask cluster needs the optional extra: pip install 'partminer[dask]' "
            f"({e})"
        ) from e
    return distributed


def _map_dask(fn, items, scheduler, desc, progress):
    distributed = _import_distributed()
    own = isinstance(scheduler, str)
    if own:
        try:
            timeout = float(os.environ.get("PARTMINER_SCHEDULER_TIMEOUT", CONNECT_TIMEOUT))
            client = distributed.Client(scheduler, timeout=f"{timeout}s", set_as_default=False)
        except OSError as e:
            raise PartminerError(f"cannot reach the Dask scheduler at {scheduler}: {e}") from e
    else:
        client = scheduler
    log.info("dask: %s, %d items", scheduler if own else client, len(items))
    futures = []
    tag = uuid.uuid4().hex[:12]
    try:
        futures = client.map(fn, items, pure=False, key=[f"partminer-{tag}-{i}" for i in range(len(items))])
        item_of = {f.key: item for f, item in zip(futures, items)}
        with _progress(len(items), desc, progress) as bar:
            for fut in distributed.as_completed(futures, loop=client.loop):
                item = item_of[fut.key]
                try:
                    res, err = fut.result(), None
                except Exception as e:  # noqa: BLE001 - the task's own error, re-raised by dask
                    res, err = None, e
                fut.release()
                bar.update(1)
                yield item, res, err
    finally:
        for f in futures:
            f.cancel()
        if own:
            client.close()
