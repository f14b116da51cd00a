"""The generator driver: one synthetic shape, a whole repository on disk, and the ground truth.

Layout written by :func:`generate` (``out/<category>/``)::

    models/<category>_<index>.glb|obj   the "online repository" (what training reads)
    groundtruth/<category>_<index>.npz  per-face leaf label, face centroids, per-node labels
    hierarchy.json                      the ground-truth CanonicalHierarchy
    tags.yaml                           the category's curated tag dictionary
    run_synth.json                      config, version, seed (partminer.runinfo)

Every shape is seeded from ``(seed, category, index)`` alone, so the files do not depend on
``n``, on the number of workers or on the order in which workers finish.

Ground truth (:func:`ground_truth`) is the one function evaluation uses: it matches the faces of
a shape read back from a file to the sidecar by face centroid (so a reader may reorder or drop
faces) and labels every node of the read scene graph: the lowest ground-truth label covering its
faces when its faces are *all* the faces of that label's subtree present in the shape (a wheel,
or all four wheels), else ``-1`` (the node mixes parts, e.g. a cross-cutting "Left" group).
"""

from __future__ import annotations

import io
import json
import logging
import zipfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import ValidationError
from ..geometry import count_pairs
from ..scene import Mesh, SceneGraph, Shape
from . import geometry as sg
from .authors import PRESETS, carried_tags, category_key, make_authors, naming_rank, pick_author
from .categories import CATEGORIES, get
from .grammar import Builder, check_instances
from .structure import realise

log = logging.getLogger(__name__)

#: per-category resolution factor (face counts grow roughly with its square)
CATEGORY_RES = {"car": 0.9, "airplane": 2.2, "chair": 3.6, "table": 4.5, "sofa": 3.0, "rifle": 3.4, "bus": 0.85,
                "guitar": 2.8, "motorbike": 1.3}
CENTROID_TOLERANCE = 1e-4  # in the canonical frame (unit bounding-box diagonal)


@dataclass
class SynthShape:
    """One generated shape with its ground truth (in memory)."""

    shape: Shape
    face_leaf: np.ndarray  #: (m,) int, ground-truth leaf label of every face
    node_label: np.ndarray  #: (k,) int, ground-truth label of every node, -1 where it mixes parts
    author: int
    carried: list[str]
    kinds: list[str]  #: node kinds (object, wrapper, group, unit, component, cross, extra)

    def expected_graph(self) -> SceneGraph:
        """The scene graph a reader should give back: nodes without geometry (cameras, lights) pruned."""
        return prune_empty(self.shape.graph)


def prune_empty(graph: SceneGraph) -> SceneGraph:
    """Drop nodes whose subtree owns no face (order kept; the graph must be in preorder)."""
    keep = graph.face_count > 0
    keep[0] = True
    idx = np.flatnonzero(keep)
    new = np.full(graph.n_nodes, -1)
    new[idx] = np.arange(len(idx))
    parent = np.where(graph.parent[idx] >= 0, new[np.maximum(graph.parent[idx], 0)], -1)
    return SceneGraph(parent, [graph.name[i] for i in idx], new[graph.face_node])


@dataclass
class GroundTruth:
    """What evaluation gets for one shape (see :func:`ground_truth`)."""

    face_leaf: np.ndarray  #: (m,) int
    node_label: np.ndarray  #: (k,) int
    hierarchy: object  #: CanonicalHierarchy


def shape_name(category: str, index: int) -> str:
    return f"{category}_{index:05d}"


@lru_cache(maxsize=32)
def _authors(category: str, seed: int, noise: str):
    return make_authors(category, seed, noise)


@lru_cache(maxsize=16)
def _dictionary(category: str):
    return get(category).dictionary()


@lru_cache(maxsize=16)
def _hierarchy(category: str):
    return get(category).hierarchy()


def make_shape(category: str, index: int, seed: int = 0, noise: str = "paper", weld: bool = False) -> SynthShape:
    """Generate shape ``index`` of ``category`` (deterministic in ``(seed, category, index, noise)``).

    Parameters
    ----------
    category : str
    index : int
    seed : int
    noise : {"clean", "paper", "hard"}
    weld : bool
        Snap every component onto its nearest neighbouring component so that connected components
        span parts (for the segmentation mode without connected components).
    """
    if noise not in PRESETS:
        raise ValueError(f"noise must be one of {', '.join(PRESETS)}, got {noise!r}")
    grammar = get(category)
    dictionary = _dictionary(category)
    hier = _hierarchy(category)
    authors = _authors(category, seed, noise)
    rank = naming_rank(category, seed, index)
    author = pick_author(authors, rank)
    carried = carried_tags(grammar, seed, index, noise)
    rng = np.random.default_rng([seed, category_key(category), index, 1])
    base = CATEGORY_RES[category]
    res = float(np.clip(base * author.res * np.exp(rng.normal(0, 0.4)), 0.6 * base, 3.0 * base))
    scale = PRESETS[noise]["carry"] or 0.0
    carry = {grammar.tag_label(t): scale * v / 100 for t, v in grammar.init.items()}
    forced = {grammar.tag_label(t) for t in carried} if carried else set()
    b = Builder(grammar, rng, res, forced, carry)
    grammar.build(b)
    check_instances(grammar, b.instances)
    comps, comp_of = [], []
    for inst in b.instances:
        comp_of.append(list(range(len(comps), len(comps) + len(inst.components))))
        comps.extend(inst.components)
    v, f, comp = sg.concat(comps)
    labels = hier.labels
    inst_label = np.array([labels.index(i.label) for i in b.instances])
    comp_label = np.repeat(inst_label, [len(i.components) for i in b.instances])
    face_leaf = comp_label[comp]  # ground truth: the leaf part of every face (faces keep their order)
    # canonical frame: bounding box centred at the origin, unit diagonal (partminer.geometry)
    v = _normalise(v)
    if weld:
        v = _normalise(_weld_components(v, f, comp, len(comps)))
    elif rng.random() < author.soup:
        v, f, comp, patch_comp = _soup(v, f, comp, author.patch, rng)
        v = _normalise(v)
        # the patches are the components now (an author exporting one node per component gets
        # one node per patch: the scene graphs with thousands of nodes)
        lo = np.searchsorted(patch_comp, np.arange(len(comps)))
        hi = np.searchsorted(patch_comp, np.arange(len(comps)), side="right")
        comp_of = [[p for c in cs for p in range(lo[c], hi[c])] for cs in comp_of]
    n_comp = int(comp.max()) + 1
    # vertices of one component are contiguous (concatenation order, kept by the soup)
    vcomp = np.zeros(len(v), dtype=np.int64)
    vcomp[f.ravel()] = np.repeat(comp, 3)
    vstart = np.searchsorted(vcomp, np.arange(n_comp))
    comp_box = np.stack([np.minimum.reduceat(v, vstart), np.maximum.reduceat(v, vstart)], 1)
    nodes = realise(grammar, b.instances, comp_of, comp_box, author, rng, dictionary, carried, noise,
                    shape_name(category, index))
    node_of_comp = np.full(n_comp, -1, dtype=np.int64)
    for k, n in enumerate(nodes):
        node_of_comp[n.comps] = k
    if (node_of_comp < 0).any():  # every component is owned by exactly one node
        raise RuntimeError(f"{category} {index}: components without a node")
    face_node = node_of_comp[comp]
    graph = SceneGraph([n.parent for n in nodes], [n.name for n in nodes], face_node)
    name = shape_name(category, index)
    tagged = sorted({t for t in (dictionary.tag_of(n.name) for n in nodes) if t})
    shape = Shape(name, category, Mesh(v, f), graph, None,
                  {"synth": {"seed": seed, "index": index, "noise": noise, "author": author.id,
                             "variants": dict(b.chosen), "res": res}})
    node_label = node_labels(graph, face_leaf, hier)
    return SynthShape(shape, face_leaf, node_label, author.id, tagged, [n.kind for n in nodes])


def _normalise(v: np.ndarray) -> np.ndarray:
    lo, hi = v.min(axis=0), v.max(axis=0)
    return (v - (lo + hi) / 2) / np.linalg.norm(hi - lo)


def _soup(v, f, comp, patch: float, rng):
    """Crack every component into patches of about ``patch`` faces (a "polygon soup" export).

    Each patch gets its own vertices, shifted by a few 1e-4 of the diagonal (above the weld
    tolerance), so connected components become small, as in ShapeNet (Sec. 6: 4169 per shape).

    Returns
    -------
    vertices : (3m, 3) float
    faces : (m, 3) int
    patch : (m,) int
        Patch of every face (patches numbered by component, then position: contiguous).
    patch_comp : (p,) int
        Component of every patch (non-decreasing).
    """
    m = len(f)
    starts = np.flatnonzero(np.r_[True, comp[1:] != comp[:-1]])
    local = np.arange(m) - np.repeat(starts, np.diff(np.r_[starts, m]))
    size = max(1, int(rng.poisson(patch)) + 1)
    key = comp * (m + 1) + local // size
    _, pid = np.unique(key, return_inverse=True)
    d = rng.normal(size=(pid.max() + 1, 3))
    d *= (rng.uniform(2e-4, 6e-4, len(d)) / np.linalg.norm(d, axis=1))[:, None]
    nv = (v[f] + d[pid][:, None, :]).reshape(-1, 3)
    patch_comp = np.zeros(pid.max() + 1, dtype=np.int64)
    patch_comp[pid] = comp
    return nv, np.arange(3 * m, dtype=np.int64).reshape(m, 3), pid, patch_comp


def _weld_components(v: np.ndarray, f: np.ndarray, comp: np.ndarray, n_comp: int) -> np.ndarray:
    """Snap one vertex of every component onto the nearest vertex of another component."""
    from scipy.spatial import cKDTree

    vc = np.full(len(v), -1)
    vc[f.ravel()] = np.repeat(comp, 3)
    v = v.copy()
    tree = cKDTree(v)
    for c in range(1, n_comp):  # per component, not per face
        own = np.flatnonzero(vc == c)
        if len(own) == 0:
            continue
        d, j = tree.query(v[own], k=8)
        other = vc[j] != c
        if not other.any():
            continue
        d = np.where(other, d, np.inf)
        r, col = np.unravel_index(np.argmin(d), d.shape)
        if d[r, col] < 0.05:
            v[own[r]] = v[j[r, col]]
    return v


def node_labels(graph: SceneGraph, face_leaf: np.ndarray, hierarchy) -> np.ndarray:
    """Ground-truth label of every node from its faces' leaf labels (-1 where it mixes parts).

    A node gets label ``a`` when ``a`` is the lowest label whose subtree holds all the node's
    faces' leaves and the node's leaves are exactly the leaves of ``a`` that occur in the shape.

    Parameters
    ----------
    graph : SceneGraph
    face_leaf : (m,) int
    hierarchy : CanonicalHierarchy

    Returns
    -------
    (k,) int
    """
    k, L = graph.n_nodes, hierarchy.n_labels
    own = count_pairs(graph.face_node, face_leaf, k, L)
    has = graph.subtree_sum(own) > 0  # (k, L): leaf labels present in each subtree
    anc = np.asarray(hierarchy.ancestor_matrix, dtype=bool)  # anc[b, a]: b is a or an ancestor of a
    in_shape = np.zeros(L, dtype=bool)
    in_shape[np.unique(face_leaf)] = True
    # covers[n, b]: every label present in n lies under b
    covers = (has.astype(np.int64) @ (~anc).T.astype(np.int64)) == 0
    depth = np.asarray(hierarchy.depth)
    score = np.where(covers, depth[None, :], -1)
    lca = np.argmax(score, axis=1)
    expected = anc[lca] & in_shape[None, :]  # (k, L) leaves of lca present in the shape
    exact = (expected == has).all(axis=1)
    out = np.where(exact & has.any(axis=1), lca, -1)
    return out.astype(np.int64)


# ---------------------------------------------------------------------------- files
def _npz_bytes(arrays: dict) -> bytes:
    """A deterministic .npz (fixed zip timestamps), loadable with numpy.load."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as z:
        for key in sorted(arrays):
            a = io.BytesIO()
            np.lib.format.write_array(a, np.asarray(arrays[key]), allow_pickle=False)
            info = zipfile.ZipInfo(key + ".npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_STORED  # deflate costs more than the whole shape
            z.writestr(info, a.getvalue())
    return buf.getvalue()


def sidecar_arrays(s: SynthShape) -> dict:
    g = s.shape.graph
    return {
        "face_leaf": s.face_leaf.astype(np.int16),
        "face_centroid": s.shape.mesh.face_centroids.astype(np.float32),
        "node_label": s.node_label.astype(np.int16),
        "node_parent": np.asarray(g.parent, dtype=np.int32),
        "info": np.array(json.dumps({"names": list(g.name), "kinds": s.kinds, "author": s.author,
                                     "tags": s.carried, "category": s.shape.category,
                                     "meta": s.shape.meta["synth"]}, sort_keys=True)),
    }


def _replace(path: Path, data: bytes) -> None:
    """Write to a temporary file beside ``path`` and rename it into place (atomic, no fsync)."""
    import os
    import tempfile

    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _write_one(args) -> dict:
    """Worker: generate one shape and write its model file and sidecar; returns its statistics."""
    category, index, seed, noise, fmt, out, weld = args
    from ..io.writers import glb_bytes, obj_text

    s = make_shape(category, index, seed, noise, weld)
    name = shape_name(category, index)
    root = Path(out) / category
    model = root / "models" / f"{name}.{fmt}"
    # the bytes of partminer.io.write_glb / write_obj, written atomically but without a per-file
    # fsync (4 ms each; thousands of small files): a crash leaves whole files or none
    _replace(model, glb_bytes(s.shape) if fmt == "glb" else obj_text(s.shape).encode())
    _replace(root / "groundtruth" / f"{name}.npz", _npz_bytes(sidecar_arrays(s)))
    g = s.shape.graph
    return {"index": index, "faces": int(s.shape.mesh.n_faces), "nodes": int(g.n_nodes),
            "depth": int(g.max_depth), "tags": s.carried, "author": s.author}


def generate(category: str, n: int, out, seed: int = 0, noise: str = "paper", fmt: str = "glb",
             jobs: int | None = None, weld: bool = False, progress: bool = True, start: int = 0) -> Path:
    """Write a synthetic repository of ``n`` shapes of ``category`` (``"all"``: every category).

    Returns
    -------
    Path
        ``out/<category>`` (``out`` itself for ``"all"``).
    """
    from ..runinfo import atomic_write_bytes, write_run_record

    if category == "all":
        for c in CATEGORIES:
            generate(c, n, out, seed, noise, fmt, jobs, weld, progress, start)
        return Path(out)
    get(category)
    if fmt not in ("glb", "obj"):
        raise ValueError(f"format must be glb or obj, got {fmt!r}")
    if noise not in PRESETS:
        raise ValueError(f"noise must be one of {', '.join(PRESETS)}, got {noise!r}")
    root = Path(out) / category
    (root / "models").mkdir(parents=True, exist_ok=True)
    (root / "groundtruth").mkdir(parents=True, exist_ok=True)
    _hierarchy(category).save(root / "hierarchy.json")
    from importlib import resources

    shipped = resources.files("partminer") / "data" / "tags" / f"{category}.yaml"
    text = shipped.read_text() if shipped.is_file() else _dictionary(category).to_yaml()
    atomic_write_bytes(root / "tags.yaml", text.encode())
    items = [(category, i, seed, noise, fmt, str(out), weld) for i in range(start, start + n)]
    stats = []
    errors = []
    for item, res, err in _map(items, jobs, f"synth {category}", progress):
        if err is not None:
            errors.append((item[1], repr(err)))
        else:
            stats.append(res)
    if errors:
        raise RuntimeError(f"synth {category}: {len(errors)} shapes failed, first: index {errors[0][0]}: {errors[0][1]}")
    stats.sort(key=lambda r: r["index"])
    write_run_record(root, "synth", {"category": category, "n": n, "start": start, "noise": noise, "format": fmt,
                                     "weld": weld}, seed, n_shapes=len(stats),
                     faces_mean=float(np.mean([r["faces"] for r in stats])) if stats else 0.0)
    return root


def _map(items, jobs, desc, progress):
    try:
        from ..parallel import map_shapes
    except ImportError:  # the parallel helper is not there yet: a plain process pool
        map_shapes = None
    if map_shapes is not None:
        yield from map_shapes(_write_one, items, jobs=jobs, desc=desc, progress=progress)
        return
    if jobs == 1:
        for it in items:
            try:
                yield it, _write_one(it), None
            except Exception as e:  # noqa: BLE001 - reported per shape
                yield it, None, e
        return
    from concurrent.futures import ProcessPoolExecutor, as_completed

    with ProcessPoolExecutor(jobs) as ex:
        futs = {ex.submit(_write_one, it): it for it in items}
        for fu in as_completed(futs):
            try:
                yield futs[fu], fu.result(), None
            except Exception as e:  # noqa: BLE001
                yield futs[fu], None, e


# ---------------------------------------------------------------------------- evaluation
def _sidecar_path(shape: Shape, root) -> Path:
    if not shape.source:
        raise ValidationError(f"Shape {shape.id!r}", ["has no source file; ground_truth needs the file it was read from"])
    stem = Path(shape.source).stem
    root = Path(root)
    cat = shape.category or stem.rsplit("_", 1)[0]
    for p in (root / cat / "groundtruth" / f"{stem}.npz", root / "groundtruth" / f"{stem}.npz",
              Path(shape.source).parent.parent / "groundtruth" / f"{stem}.npz"):
        if p.is_file():
            return p
    raise ValidationError(f"Shape {shape.id!r} ({shape.source})",
                          [f"no ground-truth sidecar {stem}.npz under {root} (expected {root}/<category>/groundtruth/)"])


def ground_truth(shape: Shape, root) -> GroundTruth:
    """The ground truth of a shape read from a synthetic repository (the one function evaluation uses).

    Parameters
    ----------
    shape : Shape
        As returned by :func:`partminer.io.read` (or from a workspace); ``shape.source`` names the
        model file, whose stem names the sidecar.
    root : path
        The repository (``out`` of :func:`generate`, or ``out/<category>``).

    Returns
    -------
    GroundTruth
        ``face_leaf (m,)`` for the shape's faces (matched by centroid, so the reader's face order
        does not matter), ``node_label (k,)`` for the shape's own scene graph, and the hierarchy.

    Raises
    ------
    ValidationError
        When the sidecar is missing or the faces do not match it.
    """
    from scipy.spatial import cKDTree

    path = _sidecar_path(shape, root)
    with np.load(path, allow_pickle=False) as z:
        leaf = z["face_leaf"].astype(np.int64)
        cen = z["face_centroid"].astype(np.float64)
        info = json.loads(str(z["info"]))
    hier_path = path.parent.parent / "hierarchy.json"
    if hier_path.is_file():
        from ..analysis.hierarchy import CanonicalHierarchy

        hier = CanonicalHierarchy.load(hier_path)
    else:
        hier = _hierarchy(info["category"])
    d, j = cKDTree(cen).query(shape.mesh.face_centroids)
    if len(d) and d.max() > CENTROID_TOLERANCE:
        bad = int(np.argmax(d))
        raise ValidationError(f"Shape {shape.id!r} ({shape.source})", [
            f"{int((d > CENTROID_TOLERANCE).sum())} of {len(d)} faces match no face of {path.name} "
            f"(worst: face {bad} is {d[bad]:.2e} from the nearest sidecar face; tolerance {CENTROID_TOLERANCE})"])
    face_leaf = leaf[j]
    return GroundTruth(face_leaf, node_labels(shape.graph, face_leaf, hier), hier)


# ---------------------------------------------------------------------------- description
def measure_tags(category: str, n: int, seed: int = 0, noise: str = "paper", start: int = 0) -> dict[str, float]:
    """Percent of ``n`` generated shapes with a node whose name maps to each tag (in memory)."""
    d = _dictionary(category)
    names = [list(make_shape(category, i, seed, noise).shape.graph.name) for i in range(start, start + n)]
    return d.frequency(names)


def describe(category: str, measure: int = 0, seed: int = 0) -> str:
    """The grammar, the dictionary synonyms and the noise figures of a category, as text."""
    from .authors import PRESETS

    g = get(category)
    lines = [g.describe(), "", "tag dictionary (tags.yaml; foreign words and misspellings mostly NOT in it):"]
    for t, syn in g.synonyms.items():
        lines.append(f"  {t:<12} {', '.join(syn)}")
    if g.exclude:
        lines.append(f"  exclude: {', '.join(g.exclude)}")
    lines += ["", "target % of shapes carrying each tag (paper = Table tab:labelfrequency Init; "
                  "hard = half, plus 0.3% of part nodes mislabelled with any tag; clean = every present part named):"]
    meas = {p: measure_tags(category, measure, seed, p) for p in PRESETS} if measure else {}
    head = f"  {'tag':<12} {'paper':>6} {'hard':>6}" + (f"   measured on {measure}: " + " ".join(f"{p:>6}" for p in PRESETS)
                                                        if measure else "")
    lines.append(head)
    for t, v in g.init.items():
        row = f"  {t:<12} {v:6.1f} {v * PRESETS['hard']['carry']:6.1f}"
        if meas:
            row += "   " + " " * 13 + " ".join(f"{meas[p].get(t, 0.0):6.1f}" for p in PRESETS)
        lines.append(row)
    lines += ["", "noise presets (multipliers on the author habits, docs/synth.md):"]
    for p, v in PRESETS.items():
        lines.append(f"  {p:<6} " + ", ".join(f"{k}={x}" for k, x in v.items()))
    return "\n".join(lines)
