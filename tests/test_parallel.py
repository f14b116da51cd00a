"""Tests of partminer.parallel.map_shapes: serial, process pool, Dask, errors per item."""

from __future__ import annotations

import builtins
import functools
import os

import pytest

from partminer.errors import ConfigError, PartminerError
from partminer.parallel import map_shapes, resolve_scheduler


def square_or_fail(x: int) -> int:
    if x == 3:
        raise ValueError(f"item {x} is bad")
    return x * x


def pid_of(_x) -> int:
    return os.getpid()


def scaled(x: int, k: int) -> int:
    return k * x


def _collect(it):
    out, errs = {}, {}
    for item, res, err in it:
        if err is None:
            out[item] = res
        else:
            errs[item] = err
    return out, errs


@pytest.mark.parametrize("jobs", [1, 2])
def test_results_and_errors_per_item(jobs):
    out, errs = _collect(map_shapes(square_or_fail, range(6), jobs=jobs, progress=False))
    assert out == {0: 0, 1: 1, 2: 4, 4: 16, 5: 25}
    assert list(errs) == [3]
    assert isinstance(errs[3], ValueError) and str(errs[3]) == "item 3 is bad"


def test_pool_uses_other_processes_and_partial():
    pids = {r for _, r, e in map_shapes(pid_of, range(8), jobs=2, progress=False)}
    assert os.getpid() not in pids and 1 <= len(pids) <= 2
    out, _ = _collect(map_shapes(functools.partial(scaled, k=3), [1, 2], jobs=2, progress=False))
    assert out == {1: 3, 2: 6}


def test_serial_runs_in_process_and_single_item():
    assert {r for _, r, _ in map_shapes(pid_of, range(3), jobs=1, progress=False)} == {os.getpid()}
    # one item never starts a pool
    assert [r for _, r, _ in map_shapes(pid_of, [0], jobs=4, progress=False)] == [os.getpid()]
    assert list(map_shapes(pid_of, [], jobs=4, progress=False)) == []


def test_progress_bar_goes_to_stderr(capsys):
    list(map_shapes(square_or_fail, range(4), jobs=1, desc="squares", progress=True))
    cap = capsys.readouterr()
    assert cap.out == ""
    assert "squares" in cap.err and "4/4" in cap.err


def test_bad_jobs_and_scheduler(monkeypatch):
    with pytest.raises(ConfigError, match="jobs must be a positive integer, got 0"):
        list(map_shapes(pid_of, [1], jobs=0))
    with pytest.raises(ConfigError, match="must look like tcp://HOST:PORT"):
        list(map_shapes(pid_of, [1], scheduler="localhost:8786"))
    monkeypatch.setenv("PARTMINER_SCHEDULER", "tcp://127.0.0.1:1")
    assert resolve_scheduler(None) == "tcp://127.0.0.1:1"
    assert resolve_scheduler("tcp://h:2") == "tcp://h:2"
    monkeypatch.delenv("PARTMINER_SCHEDULER")
    assert resolve_scheduler(None) is None


def test_missing_dask_names_the_extra(monkeypatch):
    real_import = builtins.__import__

    def fake_import(name, *a, **k):
        if name == "distributed" or name.startswith("distributed."):
            raise ImportError("No module named 'distributed'")
        return real_import(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", fake_import)
    with pytest.raises(PartminerError, match=r"pip install 'partminer\[dask\]'"):
        list(map_shapes(pid_of, [1], scheduler="tcp://127.0.0.1:8786", progress=False))


def test_unreachable_scheduler_is_a_clear_error(monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.setenv("PARTMINER_SCHEDULER_TIMEOUT", "1")
    with pytest.raises(PartminerError, match="cannot reach the Dask scheduler at tcp://127.0.0.1:9"):
        list(map_shapes(pid_of, [1], scheduler="tcp://127.0.0.1:9", progress=False))


@pytest.fixture(scope="module")
def dask_cluster():
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       host="127.0.0.1", dashboard_address=None)
    try:
        yield cluster
    finally:
        cluster.close()


def test_dask_cluster_results_and_errors(dask_cluster):
    out, errs = _collect(map_shapes(square_or_fail, range(6), scheduler=dask_cluster.scheduler_address,
                                    progress=False))
    assert out == {0: 0, 1: 1, 2: 4, 4: 16, 5: 25}
    assert isinstance(errs[3], ValueError) and str(errs[3]) == "item 3 is bad"
    pids = {r for _, r, _ in map_shapes(pid_of, range(6), scheduler=dask_cluster.scheduler_address,
                                        progress=False)}
    assert os.getpid() not in pids


def test_dask_via_environment(dask_cluster, monkeypatch):
    monkeypatch.setenv("PARTMINER_SCHEDULER", dask_cluster.scheduler_address)
    out, _ = _collect(map_shapes(functools.partial(scaled, k=2), [1, 2, 5], jobs=1, progress=False))
    assert out == {1: 2, 2: 4, 5: 10}
