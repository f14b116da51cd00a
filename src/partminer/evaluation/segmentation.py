"""Segmentation experiments (Sec. 6, Fig. ``fig:segeva``) and their metrics.

Metrics (pure functions of label arrays):

:func:`level_labels`
    The label of every face at each depth of a hierarchy (a label shallower than the depth
    keeps itself, as PartNet's levels do).
:func:`level_scores`
    Per-face accuracy at the leaf level and at every depth, and per-depth mIoU (IoU per
    ground-truth part class over all test faces, averaged over the classes; PartNet-style
    part-category mIoU).

Protocols (functions of a workspace):

:func:`evaluate_groundtruth`
    On a synthetic workspace: segment the held-out shapes (``split.json`` of train-seg) in CC
    and face mode, map our labels onto the ground-truth hierarchy by name (a label without a
    matching name takes the mapping of its nearest named ancestor) and, for the unsupervised
    labels, by majority overlap on the training shapes (:func:`overlap_mapping`), and score
    against the sidecars.
:func:`supervised_curve`
    Fig. ``fig:segeva``: the same face classifier trained on N = 5, 10, 25, 50, 100 shapes with
    full ground-truth leaf labels, against ours with direct label mapping, ours with the
    matched mapping (``ours_matched``) and ours + 5-shot SVM adaptation; per-face accuracy of the CC-averaged unary prediction (Eq. ``eq:segunary``, no
    MRF, as in the paper's comparison).
:func:`evaluate_labeled`
    Real files whose node names give the ground truth through a tag dictionary: strip the scene
    graph, segment, and score the tag of every face (our label -> the deepest label on its
    path that is one of the tags the collection uses).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np

from ..analysis.hierarchy import CanonicalHierarchy
from ..geometry import count_pairs

log = logging.getLogger(__name__)

N_SUPERVISED = (5, 10, 25, 50, 100)


# ---------------------------------------------------------------------------- metrics
def level_labels(labels: np.ndarray, hierarchy: CanonicalHierarchy) -> np.ndarray:
    """(D+1, n): the ancestor of every label at depth 0..D (``-1`` stays ``-1``)."""
    labels = np.asarray(labels, dtype=np.int64)
    D = int(hierarchy.depth.max())
    table = np.stack([hierarchy.ancestor_at_depth(np.arange(hierarchy.n_labels), d) for d in range(D + 1)])
    safe = np.maximum(labels, 0)
    out = table[:, safe]
    out[:, labels < 0] = -1
    return out


def iou_per_class(pred: np.ndarray, true: np.ndarray, weights=None) -> dict[int, float]:
    """IoU of every class present in ``true`` (weights: per-face, e.g. area)."""
    pred, true = np.asarray(pred), np.asarray(true)
    w = np.ones(len(true)) if weights is None else np.asarray(weights, float)
    out = {}
    for c in np.unique(true[true >= 0]):  # classes, not faces
        inter = w[(pred == c) & (true == c)].sum()
        union = w[(pred == c) | (true == c)].sum()
        out[int(c)] = float(inter / union) if union > 0 else 0.0
    return out


def level_scores(pred: np.ndarray, true: np.ndarray, hierarchy: CanonicalHierarchy,
                 weights=None) -> dict:
    """Leaf accuracy, accuracy and mIoU at every depth 1..D.

    Parameters
    ----------
    pred, true : (n,) int
        Labels in ``hierarchy`` (``pred`` may be ``-1``: wrong everywhere).
    """
    pred, true = np.asarray(pred, np.int64), np.asarray(true, np.int64)
    w = np.ones(len(true)) if weights is None else np.asarray(weights, float)
    ok = true >= 0
    pred, true, w = pred[ok], true[ok], w[ok]
    if len(true) == 0:
        return {"face_accuracy": float("nan"), "level_accuracy": [], "level_miou": [], "n_faces": 0}
    P, T = level_labels(pred, hierarchy), level_labels(true, hierarchy)
    acc = [float((w * (P[d] == T[d])).sum() / w.sum()) for d in range(1, len(T))]
    miou = [float(np.mean(list(iou_per_class(P[d], T[d], w).values()))) for d in range(1, len(T))]
    return {"face_accuracy": float((w * (pred == true)).sum() / w.sum()), "level_accuracy": acc,
            "level_miou": miou, "n_faces": len(true)}


def name_mapping(ours: CanonicalHierarchy, theirs: CanonicalHierarchy) -> np.ndarray:
    """(L_ours,) int: our label -> their label by name, via the nearest named ancestor. The
    inner label of a nest split, ``<tag>_part``, stands for its tag
    (:func:`~partminer.analysis.nesting.part_synonyms`)."""
    from ..adaptation import LabelMapping
    from ..analysis.nesting import part_synonyms

    if ours == theirs:
        return np.arange(ours.n_labels)
    syn = {k: v for k, v in part_synonyms(ours.labels).items() if k not in theirs.labels}
    mp = LabelMapping.from_names(ours, theirs.labels, syn)
    t = mp.table
    t[0] = 0  # root is root
    return t


def overlap_mapping(ours_labels, true_labels, ours: CanonicalHierarchy, theirs: CanonicalHierarchy,
                    fallback: np.ndarray | None = None) -> np.ndarray:
    """(L_ours,) int: each of our labels -> the ground-truth label it overlaps most.

    The standard many-to-one mapping for unsupervised labels (majority vote): ``C[l, g]`` =
    number of faces labeled ``l`` by us and ``g`` by the ground truth; label ``l`` maps to
    ``argmax_g C[l, g]`` (ties: the smaller ground-truth index). A label without faces of its
    own takes the majority over the faces of its subtree (its descendants' faces); a label
    with none there either takes ``fallback[l]`` (default ``-1``: always wrong). ``root`` maps
    to ``root``. Compute it on *training* faces only, never on the scored shapes.

    Parameters
    ----------
    ours_labels, true_labels : (n,) int or list of (n_i,) int
        Our label (in ``ours``) and the ground-truth label (in ``theirs``) of every face;
        negative entries are ignored.
    ours, theirs : CanonicalHierarchy
    fallback : (L_ours,) int, optional

    Returns
    -------
    (L_ours,) int64, labels of ``theirs`` (``-1`` where unmapped).
    """
    if isinstance(ours_labels, (list, tuple)):
        ours_labels = np.concatenate([np.asarray(x, np.int64).ravel() for x in ours_labels]) \
            if len(ours_labels) else np.zeros(0, np.int64)
        true_labels = np.concatenate([np.asarray(x, np.int64).ravel() for x in true_labels]) \
            if len(true_labels) else np.zeros(0, np.int64)
    a = np.asarray(ours_labels, np.int64).ravel()
    g = np.asarray(true_labels, np.int64).ravel()
    if len(a) != len(g):
        raise ValueError(f"{len(a)} of our labels for {len(g)} ground-truth labels")
    Lo, Lt = ours.n_labels, theirs.n_labels
    ok = (a >= 0) & (a < Lo) & (g >= 0) & (g < Lt)
    C = count_pairs(a[ok], g[ok], Lo, Lt)
    sub = ours.ancestor_matrix.astype(np.int64) @ C  # faces of each label's subtree
    use = np.where((C.sum(axis=1) > 0)[:, None], C, sub)
    out = np.where(use.sum(axis=1) > 0, np.argmax(use, axis=1), -1).astype(np.int64)
    if fallback is not None:
        fb = np.asarray(fallback, np.int64)
        out = np.where(out < 0, fb, out)
    out[0] = 0
    return out


def _split(ws) -> dict:
    """``WS/models/segmentation/split.json`` of ``train-seg`` (``train``, ``holdout``,
    ``labels``, ``seed``), or ``{}`` when the workspace has none."""
    import json

    sp = ws.path / "models" / "segmentation" / "split.json"
    return json.loads(sp.read_text()) if sp.is_file() else {}


def training_node_labels(ws, synth_root, label_source=None) -> dict:
    """``{shape id: (k,) node labels}``: the labels the segmenter was trained on
    (``WS/models/analysis`` or the sidecars; ``split.json`` says which unless
    ``label_source`` does)."""
    from ..segmentation.pipeline import workspace_labels

    return workspace_labels(ws, label_source or _split(ws).get("labels", "analysis"), synth_root)[1]


def _face_labels(shape, node_labels) -> np.ndarray:
    """Every face's deepest known label among its node's ``node_labels``, as in training."""
    from ..segmentation.classifier import deepest_known_labels

    return deepest_known_labels(shape.graph.face_node, shape.graph.parent, node_labels)


def matched_mapping(workspace, synth_root, segmenter, train_ids=None, label_source=None,
                    node_labels=None) -> np.ndarray:
    """:func:`overlap_mapping` of a workspace's training shapes.

    Every training face's label is the deepest known label of its node (the labels the
    segmenter was trained on: ``WS/models/analysis`` or the sidecars, ``split.json`` says
    which; ``node_labels``, the output of :func:`training_node_labels`, skips reading them
    again), its ground truth ``ground_truth(shape).face_leaf``. ``train_ids`` default: the
    ``train`` list of ``split.json``. Labels seen on no training face fall back to the name
    mapping.
    """
    from ..synth import ground_truth
    from ..workspace import Workspace

    ws = workspace if isinstance(workspace, Workspace) else Workspace.open(workspace)
    if train_ids is None:
        train_ids = _split(ws).get("train", [])
    if node_labels is None:
        node_labels = training_node_labels(ws, synth_root, label_source)
    ours_l, true_l, gh = [], [], None
    for sid in train_ids:
        if sid not in node_labels:
            continue
        shape = ws.load_shape(sid)
        gt = ground_truth(shape, synth_root)
        gh = gt.hierarchy
        ours_l.append(_face_labels(shape, node_labels[sid]))
        true_l.append(gt.face_leaf)
    if gh is None:
        raise ValueError(f"workspace {ws.path}: no labeled training shapes for the matched mapping")
    fb = name_mapping(segmenter.hierarchy_, gh)
    return overlap_mapping(ours_l, true_l, segmenter.hierarchy_, gh, fallback=fb)


def own_labels_score(ids, shapes, gts, node_labels, mapping) -> dict | None:
    """The scored shapes' own training labels, mapped by ``mapping`` and scored like a
    prediction: how good the labels are that the segmenter learns from, on these shapes.

    ``node_labels``: :func:`training_node_labels`. A face's label is the deepest known label
    of its node, as in training; the analysis labels every shape of the workspace, the
    held-out ones too. This is *not* a ceiling of the segmenter, which learns the majority
    over many shapes and predicts leaves where a label stops at an inner one (2,000 cars,
    session 14: these labels score 0.707 at the leaf level, the segmenter trained on them
    0.8999 in CC mode). Returns ``{"mapping", face_accuracy, level_accuracy, level_miou,
    n_faces}``, or None when a shape has no labels (e.g. a workspace analysed before it was
    extended) or there are no shapes.
    """
    if not len(ids) or any(sid not in node_labels for sid in ids):
        return None
    pred = [np.asarray(mapping)[_face_labels(shape, node_labels[sid])] for sid, shape in zip(ids, shapes)]
    true = [gt.face_leaf for gt in gts]
    return {"mapping": "matched", **level_scores(np.concatenate(pred), np.concatenate(true), gts[0].hierarchy)}


def part_scores(pred: np.ndarray, true: np.ndarray, hierarchy: CanonicalHierarchy) -> dict:
    """Where the leaf accuracy is lost, per ground-truth part: ``{label name: {"share": its
    faces' share of all scored faces, "accuracy": share of its faces predicted right, "lost":
    its wrong faces' share of all faces (the accuracy's shortfall is the sum of these),
    "taken_for": the label its wrong faces get most often (None when none is wrong or the
    prediction is ``-1``)}}``, in ``hierarchy``'s label order.

    Parameters
    ----------
    pred, true : (n,) int
        Labels in ``hierarchy``; ``true < 0`` is ignored, ``pred = -1`` is wrong.
    """
    pred, true = np.asarray(pred, np.int64), np.asarray(true, np.int64)
    ok = true >= 0
    pred, true = pred[ok], true[ok]
    n, L = len(true), hierarchy.n_labels
    if n == 0:
        return {}
    C = count_pairs(true, np.where(pred >= 0, pred, L), L, L + 1)  # column L: unmapped
    out = {}
    for g in np.flatnonzero(C.sum(axis=1)):
        row = C[g].copy()
        right = row[g]
        row[g] = 0
        wrong = int(row.sum())
        t = int(np.argmax(row))
        out[hierarchy.labels[g]] = {
            "share": float(C[g].sum() / n), "accuracy": float(right / C[g].sum()),
            "lost": float(wrong / n),
            "taken_for": (hierarchy.labels[t] if t < L else None) if wrong else None}
    return out


# ---------------------------------------------------------------------------- protocols
def evaluate_groundtruth(workspace, synth_root, modes=("cc", "face"), max_shapes: int | None = None,
                         segmenter=None, mappings=("names", "matched")) -> dict:
    """Per-face and per-level scores of the held-out shapes of a synthetic workspace.

    Two mappings of our labels onto the ground-truth hierarchy:

    ``names``
        By name, a label without a matching name via its nearest named ancestor
        (:func:`name_mapping`); the discovered ``cluster_N`` labels count as that ancestor.
        Its scores are the top-level keys of ``res["modes"][mode]``.
    ``matched``
        Each of our labels -> the ground-truth label it overlaps most on the *training*
        shapes of ``split.json`` (:func:`matched_mapping`; never the scored shapes), the
        standard mapping for unsupervised labels. In ``res["modes"][mode]["matched"]``.

    Every held-out shape is segmented once per mode (features are computed once per shape
    and shared by the modes).

    Returns
    -------
    dict
        ``n_shapes``, ``hierarchy_levels``, ``modes: {mode: {"mapping": "names",
        face_accuracy, level_accuracy, level_miou, n_faces, seconds_per_shape (as ``predict``
        in that mode alone), "matched":
        {"mapping": "matched", face_accuracy, level_accuracy, level_miou, n_faces, per_part
        (:func:`part_scores`)}}}``, ``matched_mapping: {our label name: ground-truth label name}`` and
        ``mapping_train_shapes``, ``own_labels`` (:func:`own_labels_score`: the scored
        shapes' own training labels through the matched mapping), ``seconds_per_shape_all_modes``
        (wall time of every mode of one shape together).
    """
    from ..segmentation.pipeline import load_workspace_model
    from ..synth import ground_truth
    from ..workspace import Workspace

    ws = workspace if isinstance(workspace, Workspace) else Workspace.open(workspace)
    seg = segmenter or load_workspace_model(ws)
    split = _split(ws)
    ids = (split["holdout"] if split else ws.shape_ids())[: max_shapes or None]
    res = {"n_shapes": len(ids), "modes": {}}
    cache = []
    for sid in ids:
        shape = ws.load_shape(sid)
        gt = ground_truth(shape, synth_root)
        cache.append((shape, gt))
    if not cache:
        return res
    gh = cache[0][1].hierarchy
    maps = {"names": name_mapping(seg.hierarchy_, gh)}
    if "matched" in mappings:
        held = set(ids)
        train = [t for t in split.get("train", []) if t not in held]
        if train:
            t0 = time.perf_counter()
            node_labels = training_node_labels(ws, synth_root)  # read once for both uses
            maps["matched"] = matched_mapping(ws, synth_root, seg, train, node_labels=node_labels)
            res["matched_mapping"] = {seg.hierarchy_.labels[i]: (gh.labels[j] if j >= 0 else None)
                                      for i, j in enumerate(maps["matched"])}
            res["mapping_train_shapes"] = len(train)
            log.info("matched mapping from %d training shapes in %.1f s", len(train),
                     time.perf_counter() - t0)
            own = own_labels_score(ids, [sh for sh, _ in cache], [gt for _, gt in cache],
                                   node_labels, maps["matched"])
            if own is not None:
                res["own_labels"] = own
        else:
            log.warning("no training shapes in split.json: no matched mapping")
    preds = {m: {k: [] for k in maps} for m in modes}
    secs = {m: [] for m in modes}
    trues, wall = [], []
    for shape, gt in cache:
        bare = shape.bare()
        t0 = time.perf_counter()
        labs = seg.predict_modes(bare, modes)  # features once per mesh, shared by the modes
        wall.append(time.perf_counter() - t0)
        for mode in modes:
            s = labs[mode]
            secs[mode].append(s.info["total_s"])
            for k, mp in maps.items():
                preds[mode][k].append(mp[s.face_label])
        trues.append(gt.face_leaf)
    true = np.concatenate(trues)
    for mode in modes:
        sc = {"mapping": "names", **level_scores(np.concatenate(preds[mode]["names"]), true, gh)}
        sc["seconds_per_shape"] = float(np.mean(secs[mode]))
        if "matched" in maps:
            pm = np.concatenate(preds[mode]["matched"])
            sc["matched"] = {"mapping": "matched", **level_scores(pm, true, gh),
                             "per_part": part_scores(pm, true, gh)}
        res["modes"][mode] = sc
    res["hierarchy_levels"] = int(gh.depth.max())
    res["seconds_per_shape_all_modes"] = float(np.mean(wall))
    return res


def _gt_training_shape(shape, face_leaf, hierarchy):
    """A shape whose scene graph is the ground-truth leaf partition, with its node labels."""
    from ..scene import SceneGraph, Shape

    leaves = np.unique(face_leaf)
    pos = np.searchsorted(leaves, face_leaf)
    g = SceneGraph([-1] + [0] * len(leaves), [None] * (len(leaves) + 1), pos + 1)
    return Shape(shape.id, shape.category, shape.mesh, g, shape.source), np.r_[0, leaves]


def supervised_curve(workspace, synth_root, ns=N_SUPERVISED, n_shot: int = 5, max_test: int = 30,
                     seed: int = 0, config=None, segmenter=None, progress: bool = False) -> dict:
    """Fig. ``fig:segeva`` on a synthetic workspace (see the module docstring).

    The supervised classifiers draw their N training shapes from the workspace's training
    split; the 5 adaptation shapes too; all are scored on the same held-out shapes. They are
    the paper's classifier, without self-training (``self_training_rounds=0`` unless
    ``config`` says otherwise): on clean ground-truth labels it only costs (2,000 cars,
    session 15: N = 50 0.924 without, 0.908 with one round).
    """

    from ..adaptation import SVMAdapter
    from ..segmentation.classifier import cc_probabilities
    from ..segmentation.pipeline import load_workspace_model
    from ..segmentation.segmenter import HierarchicalSegmenter
    from ..synth import ground_truth
    from ..workspace import Workspace

    ws = workspace if isinstance(workspace, Workspace) else Workspace.open(workspace)
    seg = segmenter or load_workspace_model(ws)
    split = _split(ws)
    test_ids = (split["holdout"] if split else ws.shape_ids())[:max_test]
    train_ids = split["train"] if split else ws.shape_ids()
    rng = np.random.default_rng(seed)
    pool = list(rng.permutation(train_ids))
    tests = []
    for sid in test_ids:
        shape = ws.load_shape(sid)
        gt = ground_truth(shape, synth_root)
        X = seg.face_features(shape.mesh)  # same features for every model: computed once
        tests.append((shape, gt, X))
    gh = tests[0][1].hierarchy
    true = np.concatenate([gt.face_leaf for _, gt, _ in tests])

    def cc_argmax(P, shape, cols):
        Pc = cc_probabilities(P, shape.mesh.face_cc, shape.mesh.n_components)
        return np.asarray(cols)[np.argmax(Pc, axis=1)][shape.mesh.face_cc]

    out = {"n_test": len(tests), "supervised": {}, "ns": list(ns)}
    cfg = config or seg._cfg.replace(mrf_lambda=1.0, mode="cc", self_training_rounds=0)
    for n in ns:
        if n > len(pool):
            log.info("supervised N=%d skipped: only %d training shapes", n, len(pool))
            continue
        data = []
        for sid in pool[:n]:
            shape = ws.load_shape(sid)
            gt = ground_truth(shape, synth_root)
            data.append(_gt_training_shape(shape, gt.face_leaf, gh))
        sup = HierarchicalSegmenter(cfg.replace(val_fraction=0.15 if n >= 5 else 0.0),
                                    features=seg.features, feature_config=seg.feature_config,
                                    random_state=seed, progress=progress)
        sup.fit([d[0] for d in data], [d[1] for d in data], gh)
        pred = np.concatenate([cc_argmax(sup.classifier_.predict_proba(X), s, sup.classifier_.leaves_)
                               for s, _, X in tests])
        out["supervised"][str(n)] = float((pred == true).mean())
    # ours, direct mapping
    mp = name_mapping(seg.hierarchy_, gh)
    pred = np.concatenate([mp[cc_argmax(seg.classifier_.predict_proba(X), s, seg.classifier_.leaves_)]
                           for s, _, X in tests])
    out["ours_direct"] = float((pred == true).mean())
    # ours, matched mapping (majority overlap on the training shapes, never the test shapes)
    train_only = [t for t in train_ids if t not in set(test_ids)]
    if train_only:
        mm = matched_mapping(ws, synth_root, seg, train_only)
        pred = np.concatenate([mm[cc_argmax(seg.classifier_.predict_proba(X), s, seg.classifier_.leaves_)]
                               for s, _, X in tests])
        out["ours_matched"] = float((pred == true).mean())
    # ours + n-shot SVM on g(y)
    shots = pool[:n_shot]
    meshes, targets = [], []
    for sid in shots:
        shape = ws.load_shape(sid)
        meshes.append(shape.mesh)
        targets.append(ground_truth(shape, synth_root).face_leaf)
    ad = SVMAdapter(random_state=seed).fit(seg, meshes, targets)
    pred = np.concatenate([cc_argmax(ad.predict_proba(seg.classifier_.embed(X)), s, ad.classes_)
                           for s, _, X in tests])
    out[f"ours_{n_shot}shot"] = float((pred == true).mean())
    return out


def face_tags(shape, dictionary) -> np.ndarray:
    """(m,) tag index (into ``sorted(dictionary.tags)``) of every face from its node names:
    the tag of the deepest tagged node on the face's path; ``-1`` where none."""
    tags = sorted(dictionary.tags)
    g = shape.graph
    node_tag = np.array([tags.index(t) if (t := dictionary.tag_of(n)) is not None else -1
                         for n in g.name], dtype=np.int64)
    eff = node_tag.copy()
    for i in range(1, g.n_nodes):  # topological order: parents first (node-sized loop)
        if eff[i] < 0:
            eff[i] = eff[g.parent[i]]
    return eff[g.face_node]


def evaluate_labeled(segmenter, folder, dictionary, mode: str | None = None,
                     extensions=None, exclude: tuple[str, ...] = ()) -> dict:
    """Score the segmenter on real files whose node names give the ground truth.

    ``exclude``: file-name prefixes to leave out (e.g. loose wheels and debris of a kit)."""
    from ..adaptation import LabelMapping
    from ..io import SUPPORTED_EXTENSIONS, read

    exts = tuple(extensions or SUPPORTED_EXTENSIONS)
    files = sorted(p for p in Path(folder).rglob("*") if p.is_file() and p.suffix.lower() in exts
                   and not p.name.startswith(tuple(exclude)))
    tags = sorted(dictionary.tags)
    h = segmenter.hierarchy_
    loaded, errors = [], []
    for f in files:
        try:
            shape = read(f)
        except Exception as e:  # an unreadable file is reported, not fatal
            errors.append({"path": str(f), "error": str(e)})
            continue
        true = face_tags(shape, dictionary)
        if (true >= 0).sum():
            loaded.append((f, shape, true))
    # map our labels onto the tags this collection actually uses (a predicted tire counts as a
    # wheel where the ground truth only says wheel): the paper's direct label mapping
    present = sorted({tags[i] for _, _, t in loaded for i in np.unique(t[t >= 0])})
    mp = LabelMapping.from_names(h, present)
    to_global = np.array([tags.index(x) for x in present] + [-1], dtype=np.int64)
    preds, trues, per, secs = [], [], [], []
    for f, shape, true in loaded:
        t0 = time.perf_counter()
        s = segmenter.predict(shape.bare(), mode=mode)
        secs.append(time.perf_counter() - t0)
        pred = to_global[mp(s.face_label)]  # -1 (unmapped) -> -1
        ok = true >= 0
        preds.append(pred[ok])
        trues.append(true[ok])
        per.append({"file": f.name, "faces": int(ok.sum()), "accuracy": float((pred[ok] == true[ok]).mean())})
    res = {"n_files": len(per), "files": per, "errors": errors, "tags": present}
    if per:
        p, t = np.concatenate(preds), np.concatenate(trues)
        res["face_accuracy"] = float((p == t).mean())
        res["miou"] = float(np.mean(list(iou_per_class(p, t).values())))
        res["seconds_per_shape"] = float(np.mean(secs))
    return res
