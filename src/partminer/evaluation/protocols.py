"""The paper's experiments on the part-based analysis (Sec. 6), and ground-truth checks.

Each experiment is a function of :class:`~partminer.analysis.PartData` (the arrays of one
category) and an :class:`~partminer.config.AnalysisConfig`:

:func:`tag_accuracy_experiment`
    Table ``tab:tagacc``: hold out the tags of 30% of the tagged parts, run the analysis on the
    rest, accuracy of the predicted tags on the held-out parts, for the rows ``chance``, ``lfd``
    (1-NN on the LFD), ``x`` (1-NN on x), ``no_ec`` (λc = 0), ``no_em`` (λm = 0), ``ours``.
:func:`nmi_experiment`
    Table ``tab:embedeva``: 3-fold split of the tag vocabulary; analysis with the training tags
    only; k-means (k = number of test tags) on the parts with test tags; NMI against those tags.
:func:`tag_frequency_table`
    Table ``tab:labelfrequency``: percentage of shapes with each tag before (Init) and after
    (Final) the analysis.
:func:`ground_truth_evaluation`
    Beyond the paper, on synthetic repositories: accuracy of every node's label, recovery of the
    canonical hierarchy, and whether the never-named parts were found as clusters.

Row definitions where the paper is not explicit (documented in ``docs/analysis.md``):

* ``chance`` (tag accuracy): a guess drawn from the training tags' frequencies,
  ``Σ_t q_t p_t`` (q: training tag frequencies, p: held-out ones). ``chance`` (NMI): the
  expected NMI of a uniformly random assignment to k clusters (mean of 5 draws).
* ``no_ec``, ``no_em`` and ``ours`` predict a held-out part's tag by 1-NN (L1, the metric f is
  trained in) in their embedding f(x) among the training-tagged parts, as the ``lfd`` and ``x``
  rows do in their spaces: the paper, "as our method is based on nearest-neighbors (NN)
  classification, we compare against NN on features computed in the following ways". Beside
  them, ``ours_label`` and ``no_em_label`` score the fitted labeling itself (the tag matched to a
  part's argmax label, Sec. 4.3; a part in an unmatched ``cluster_N`` counts as wrong), and
  ``supervised_rf`` (beyond the paper) a random forest trained on x of the training-tagged
  parts: a reference for how far x separates the tags at all, not a row of the table.
* NMI folds: the tag vocabulary, in a seeded random order, is split into 3 folds; a fold with
  fewer than 2 tags is merged with the next one (k-means with k = 1 has no information). With
  3 tags, each fold tests 2 and the analysis trains on the third (3 folds); with 2 tags the
  single fold tests both (the analysis then sees no tags).
"""

from __future__ import annotations

import logging
import warnings
from pathlib import Path

import numpy as np

from ..errors import ConvergenceWarning
from . import metrics

logger = logging.getLogger(__name__)

ROWS = ("chance", "lfd", "x", "no_ec", "no_em", "ours")


def _fit(data, tags, tag_names, config, seed, **overrides):
    from ..analysis.em import PartAnalyzer

    params = {**config.to_dict(), **overrides}
    model = PartAnalyzer(**params, random_state=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        model.fit(data.features, data.shape_index, data.parent, tags, tag_names)
    return model


def _x(data, groups=None):
    keys = [k for k in ("lfd", "pca", "com", "diameter", "area") if k in data.features]
    keys = keys if groups is None else [k for k in keys if k in groups]
    return np.concatenate([data.features[k] for k in keys], 1).astype(np.float32)


def _nn_predict(feat, train_idx, test_idx, train_labels, chunk=4096, p=2.0):
    """1-NN label of every test row among the train rows (Minkowski ``p``: 2 Euclidean, 1 L1)."""
    import torch

    a = torch.from_numpy(np.ascontiguousarray(feat[train_idx], np.float32))
    out = np.empty(len(test_idx), np.int64)
    for s in range(0, len(test_idx), chunk):
        b = torch.from_numpy(np.ascontiguousarray(feat[test_idx[s:s + chunk]], np.float32))
        out[s:s + chunk] = train_labels[torch.cdist(b, a, p=p).argmin(1).numpy()]
    return out


def _f_nn(model, data, train, held):
    """1-NN tags of ``held`` in the model's embedding f(x) (L1, the metric of Eqs. Ec–Ed)."""
    fx = model.transform(data.features)
    return _nn_predict(fx, train, held, data.tags[train], p=1.0)


def _model_tags(model, tag_names):
    """(N,) predicted tag index of every training node (-1: root or unmatched cluster): the
    tag its label stands for (:meth:`PartAnalyzer.label_tags`)."""
    names = model.label_tags() if hasattr(model, "label_tags") else model.hierarchy_.labels
    lut = np.array([tag_names.index(n) if n in tag_names else -1 for n in names], np.int64)
    return lut[model.labels_]


def _config(config):
    from ..config import AnalysisConfig

    return config or AnalysisConfig()


def holdout_split(tags, seed: int = 0, holdout: float = 0.3):
    """(train, held) indices of the tagged parts: ``holdout`` of them, seeded, lose their tag."""
    rng = np.random.default_rng(seed)
    tagged = np.flatnonzero(np.asarray(tags) >= 0)
    held = rng.choice(tagged, max(1, int(round(holdout * len(tagged)))), replace=False)
    return np.setdiff1d(tagged, held), held


def supervised_rf_predict(data, train, held, seed: int = 0) -> np.ndarray:
    """Tags of ``held`` predicted by a 200-tree random forest trained on x of ``train``."""
    from sklearn.ensemble import RandomForestClassifier

    X = _x(data)
    rf = RandomForestClassifier(n_estimators=200, random_state=seed, n_jobs=1)
    return rf.fit(X[train], data.tags[train]).predict(X[held])


def supervised_rf_accuracy(data, train, held, seed: int = 0) -> float:
    """Accuracy on ``held`` of a 200-tree random forest trained on x of ``train`` (a reference
    for how far x separates the tags; not a row of Table ``tab:tagacc``)."""
    return metrics.accuracy(supervised_rf_predict(data, train, held, seed), data.tags[held])


# ============================================================================ Table tab:tagacc
def tag_accuracy_experiment(data, config=None, seed: int = 0, holdout: float = 0.3,
                            rows=ROWS, supervised: bool = True, tag_right=None) -> dict:
    """Tag accuracy on held-out tagged parts (Table ``tab:tagacc``).

    Returns ``{row: accuracy}`` plus ``"n_heldout"``, ``"ours_label"`` / ``"no_em_label"`` (the
    fitted labeling's own accuracy) and, with ``supervised``, ``"supervised_rf"`` (see the
    module docstring).

    ``tag_right`` (beyond the paper, synthetic data): a boolean per node, True where the input
    tag is true of the part by the ground truth (:func:`tag_truth`). The result then also holds
    ``"heldout_tag_noise"`` (share of held-out tags that are wrong: no geometric classifier
    can predict them, so ``1 − heldout_tag_noise`` bounds every row, up to lucky guesses) and
    ``"right_tags"``: every row scored on the held-out parts whose tag is right."""
    cfg = _config(config)
    if (data.tags >= 0).sum() < 2:
        return {r: float("nan") for r in rows} | {"n_heldout": 0}
    train, held = holdout_split(data.tags, seed, holdout)
    n_out = len(held)
    tags = data.tags.copy()
    tags[held] = -1
    truth = data.tags[held]
    names = list(data.tag_names)
    out: dict = {"n_heldout": int(n_out)}
    T = len(names)
    q = np.bincount(data.tags[train], minlength=T) / max(len(train), 1)

    def chance(t):  # Σ_t q_t p_t: a guess from the training frequencies q, scored on t
        return float((q * np.bincount(t, minlength=T) / len(t)).sum())

    if "chance" in rows:
        out["chance"] = chance(truth)
    pred: dict = {}
    if "lfd" in rows:
        pred["lfd"] = _nn_predict(data.features["lfd"], train, held, data.tags[train])
    if "x" in rows:
        pred["x"] = _nn_predict(_x(data), train, held, data.tags[train])
    if "no_ec" in rows:
        m = _fit(data, tags, names, cfg, seed, lambda_c=0.0)
        pred["no_ec"] = _f_nn(m, data, train, held)
    if "no_em" in rows:
        m = _fit(data, tags, names, cfg, seed, lambda_m=0.0)
        pred["no_em"] = _f_nn(m, data, train, held)
        pred["no_em_label"] = _model_tags(m, names)[held]
    if "ours" in rows:
        m = _fit(data, tags, names, cfg, seed)
        pred["ours"] = _f_nn(m, data, train, held)
        pred["ours_label"] = _model_tags(m, names)[held]
    if supervised and len(np.unique(data.tags[train])) > 1:
        pred["supervised_rf"] = supervised_rf_predict(data, train, held, seed)
    for row, pr in pred.items():
        out[row] = metrics.accuracy(pr, truth)
    if tag_right is not None:
        right = np.asarray(tag_right, bool)[held]
        out["heldout_tag_noise"] = float(1.0 - right.mean())
        out["right_tags"] = {"n": int(right.sum())}
        if right.any():
            if "chance" in out:
                out["right_tags"]["chance"] = chance(truth[right])
            for row, pr in pred.items():
                out["right_tags"][row] = metrics.accuracy(pr[right], truth[right])
    logger.info("tag accuracy: %s", out)
    return out


# ============================================================================ Table tab:embedeva
def tag_folds(n_tags: int, n_folds: int = 3, seed: int = 0) -> list[list[int]]:
    """Test-tag folds of the NMI experiment (see the module docstring)."""
    if n_tags < 2:
        return []
    if n_tags == 2:
        return [[0, 1]]
    if n_tags == 3:  # every pair of test tags, the third one trains
        return [[1, 2], [0, 2], [0, 1]]
    order = np.random.default_rng(seed).permutation(n_tags).tolist()
    folds = [order[i::n_folds] for i in range(n_folds)]
    merged: list[list[int]] = []
    for f in folds:
        if merged and len(merged[-1]) < 2:
            merged[-1] = merged[-1] + f
        else:
            merged.append(list(f))
    if len(merged) > 1 and len(merged[-1]) < 2:
        last = merged.pop()
        merged[-1] = merged[-1] + last
    return [sorted(f) for f in merged]


def nmi_fold(data, test):
    """One fold of :func:`nmi_experiment`: ``(idx, tags, tag_names)``, the non-root nodes
    tagged with a test tag, and the training tags (test tags removed, the others renumbered)
    with their names, as the fold's fit sees them."""
    names = list(data.tag_names)
    test_set = np.isin(data.tags, test)
    idx = np.flatnonzero(test_set & (data.parent >= 0))
    train_tags = [t for t in range(len(names)) if t not in test]
    remap = np.full(len(names) + 1, -1, np.int64)
    remap[train_tags] = np.arange(len(train_tags))
    tags = np.where(data.tags >= 0, remap[data.tags], -1)
    tags[test_set] = -1
    return idx, tags, [names[t] for t in train_tags]


def nmi_kmeans(feat, k: int, seed: int) -> np.ndarray:
    """The NMI experiment's clustering of a fold's test parts: k-means with ``k`` clusters
    (the fold's test tags), 10 starts, seeded by ``seed``; one cluster index per row."""
    from sklearn.cluster import KMeans

    return KMeans(n_clusters=k, n_init=10, random_state=seed).fit_predict(np.asarray(feat, np.float64))


def nmi_experiment(data, config=None, seed: int = 0, n_folds: int = 3, rows=ROWS,
                   gt_label=None) -> dict:
    """NMI of k-means on the parts with test tags (Table ``tab:embedeva``), mean over folds.

    Returns ``{row: nmi}`` plus ``"folds"`` (the test tags of every fold). With ``gt_label``
    (beyond the paper, synthetic data: the ground-truth label of every node, -1 where
    undefined), ``"ground_truth"`` holds the NMI of the same k-means clusterings against the
    ground-truth labels of those parts instead of their (noisy) tags."""
    cfg = _config(config)
    names = list(data.tag_names)
    folds = tag_folds(len(names), n_folds, seed)
    scores = {r: [] for r in rows}
    gt_scores = {r: [] for r in rows}
    for fi, test in enumerate(folds):
        idx, tags, tnames = nmi_fold(data, test)
        k = len(np.unique(data.tags[idx]))
        if k < 2:
            continue
        truth = data.tags[idx]

        gt = None if gt_label is None else np.asarray(gt_label)[idx]
        gt_ok = None if gt is None else gt > 0

        def score(row, z, truth=truth, gt=gt, gt_ok=gt_ok):
            scores[row].append(metrics.nmi(z, truth))
            if gt is not None and gt_ok.any():
                gt_scores[row].append(metrics.nmi(z[gt_ok], gt[gt_ok]))

        def km(feat, k=k):
            return nmi_kmeans(feat, k, seed)

        rng = np.random.default_rng(seed + fi)
        if "chance" in scores:
            draws = [rng.integers(0, k, len(idx)) for _ in range(5)]
            scores["chance"].append(float(np.mean([metrics.nmi(z, truth) for z in draws])))
            if gt is not None and gt_ok.any():
                gt_scores["chance"].append(float(np.mean([metrics.nmi(z[gt_ok], gt[gt_ok])
                                                          for z in draws])))
        if "lfd" in scores:
            score("lfd", km(data.features["lfd"][idx]))
        if "x" in scores:
            score("x", km(_x(data)[idx]))
        for row, over in (("no_ec", {"lambda_c": 0.0}), ("no_em", {"lambda_m": 0.0}), ("ours", {})):
            if row in scores:
                m = _fit(data, tags, tnames, cfg, seed, **over)
                score(row, km(m.transform({g: v[idx] for g, v in data.features.items()})))
        logger.info("NMI fold %d (test tags %s): %s", fi, [names[t] for t in test],
                    {r: v[-1] for r, v in scores.items() if v})
    out = {r: (float(np.mean(v)) if v else float("nan")) for r, v in scores.items()}
    out["folds"] = [[names[t] for t in f] for f in folds]
    if gt_label is not None:
        out["ground_truth"] = {r: (float(np.mean(v)) if v else float("nan"))
                               for r, v in gt_scores.items()}
    return out


# ============================================================================ Table tab:labelfrequency
def _check_aligned(data, model) -> None:
    """A model's labels must be those of ``data``'s nodes (the same shapes, and the same
    ``whole_as_root`` choice of :func:`~partminer.analysis.collect_part_data`)."""
    n = len(model.labels_)
    if n != len(data):
        raise ValueError(
            f"the model labels {n} nodes but the data has {len(data)}: collect the data as the "
            "model was fitted (same shapes, same whole_as_root)")


def tag_frequency_table(data, model) -> dict:
    """``{tag: {"init": %, "final": %}}``: shapes with the tag in the input, and after the analysis
    (a node whose label is the tag's matched label)."""
    _check_aligned(data, model)
    names = list(data.tag_names)
    n_shapes = len(data.shape_ids)
    init = metrics.tag_frequency(data.shape_index, data.tags, len(names), n_shapes)
    final = metrics.tag_frequency(data.shape_index, _model_tags(model, names), len(names), n_shapes)
    return {t: {"init": round(float(init[i]), 2), "final": round(float(final[i]), 2)}
            for i, t in enumerate(names)}


# ============================================================================ ground truth (synthetic)
def ground_truth_labels(workspace, data, synth_root=None):
    """``(gt_label, hierarchy)``: the ground-truth label of every node of ``data`` (-1 where a
    node mixes parts; :func:`partminer.synth.ground_truth`) and the ground-truth
    :class:`~partminer.analysis.hierarchy.CanonicalHierarchy`. Raises where a shape has no
    ground-truth sidecar (real data)."""
    from ..synth import ground_truth
    from ..workspace import Workspace

    ws = workspace if isinstance(workspace, Workspace) else Workspace.open(workspace)
    gt_label = np.full(len(data), -1, np.int64)
    gt_h = None
    starts = np.searchsorted(data.shape_index, np.arange(len(data.shape_ids) + 1))
    for i, sid in enumerate(data.shape_ids):
        shape = ws.load_shape(sid)
        root = synth_root if synth_root is not None else Path(shape.source).resolve().parents[1]
        gt = ground_truth(shape, root)
        gt_h = gt.hierarchy if gt_h is None else gt_h
        sl = slice(starts[i], starts[i + 1])
        gt_label[sl] = np.asarray(gt.node_label)[data.node[sl]]
    return gt_label, gt_h


def _word(name: str) -> str:
    return "".join(ch for ch in str(name).lower() if ch.isalnum())


def tag_truth(data, gt_label, gt_hierarchy) -> np.ndarray:
    """True for every tagged node whose tag is true of it by the ground truth: the tag names
    the node's ground-truth label or one of that label's ancestors (``wheel`` on a tire is
    coarse but true; ``door`` on a tire, or ``tire`` on a whole wheel, is not). Tag and label
    names are compared lower-cased without separators (``gastank`` = ``gas_tank``). False for
    untagged nodes and for nodes without a ground-truth label."""
    gt_label = np.asarray(gt_label, np.int64)
    words = {_word(n): i for i, n in enumerate(gt_hierarchy.labels)}
    tag_gt = np.array([words.get(_word(n), -1) for n in data.tag_names] + [-1], np.int64)
    anc = np.asarray(gt_hierarchy.ancestor_matrix, bool)  # anc[b, a]: b is a or an ancestor of a
    t = np.where(data.tags >= 0, data.tags, len(data.tag_names))
    b = tag_gt[t]
    ok = (data.tags >= 0) & (gt_label > 0) & (b >= 0)
    out = np.zeros(len(data), bool)
    out[ok] = anc[b[ok], gt_label[ok]]
    return out


def ground_truth_evaluation(workspace, data, model, synth_root=None, gt=None) -> dict:
    """Node-label accuracy, hierarchy recovery and never-named parts against the synthetic
    ground truth (:func:`partminer.synth.ground_truth`).

    Learned labels are matched one-to-one to ground-truth labels (linear assignment on the
    node co-occurrence counts). Returns a dict with ``node_accuracy`` (non-root nodes whose
    ground-truth label is defined), ``parent_recovery`` (ground-truth labels that occur in the
    data), ``parent_recovery_oracle`` (the tree step fed the ground-truth labels,
    :func:`oracle_parent_recovery`: the paper's tree at root weights ``"0.1"``, ``"1"`` and
    the model's, and ``"conditional"``), ``per_label_parent``, ``wrong_parents`` ({ground-truth label with a wrong parent:
    {matched, learned_parent, true_parent, true_parent_matched}}: the learned label matched to
    it, that label's learned parent, and the label the true parent was matched to), ``never_named`` ({label:
    {found, learned, precision, recall}}), ``never_named_found`` (share), ``input_tag_noise`` (share of the input-tagged nodes whose
    tag is not true of them, :func:`tag_truth`). ``synth_root`` is passed to ``ground_truth``;
    ``gt``, the output of :func:`ground_truth_labels`, skips reading the sidecars again.
    """
    _check_aligned(data, model)
    gt_label, gt_h = gt if gt is not None else ground_truth_labels(workspace, data, synth_root)
    m = (gt_label > 0) & (data.parent >= 0)
    learned = model.labels_
    l2t = metrics.match_labels(learned[m], gt_label[m])
    t2l = {v: k for k, v in l2t.items()}
    mapped = np.array([l2t.get(int(x), -2) for x in learned[m]])
    node_acc = float((mapped == gt_label[m]).mean()) if m.any() else float("nan")
    # purity: every learned label -> the ground-truth label it overlaps most (many-to-one), the
    # standard score of an over-complete clustering; the one-to-one score above caps it
    purity = metrics.purity(learned[m], gt_label[m]) if m.any() else float("nan")
    present = np.unique(gt_label[m])
    lp = model.hierarchy_.parent
    ok, wrong = {}, {}
    lnames = model.hierarchy_.labels
    for g in present.tolist():
        lg, pg = t2l.get(g), int(gt_h.parent[g])
        lpar = 0 if pg == 0 else t2l.get(pg)
        ok[gt_h.labels[g]] = bool(lg is not None and lpar is not None and int(lp[lg]) == lpar)
        if not ok[gt_h.labels[g]]:  # what the learned tree did instead
            wrong[gt_h.labels[g]] = {
                "matched": None if lg is None else lnames[lg],
                "learned_parent": None if lg is None or int(lp[lg]) < 0 else lnames[int(lp[lg])],
                "true_parent": gt_h.labels[pg],
                "true_parent_matched": None if lpar is None else lnames[lpar]}
    oracle = {f"{w:g}": oracle_parent_recovery(gt_label, data.parent, gt_h, w)
              for w in sorted({0.1, 1.0, float(getattr(model, "root_weight", 1.0))})}
    # the conditional tree on the nodes the fit saw (fragments out with fragments="inherit")
    frag = model._fragments(data.parent, data.features) if hasattr(model, "_fragments") else None
    soup = model._tree_excluded(data.parent) if hasattr(model, "_tree_excluded") else None
    if soup is not None:  # and the soups under the root, as the fit's tree does
        frag = soup if frag is None else frag | soup
    oracle["conditional"] = oracle_parent_recovery(
        gt_label, data.parent, gt_h, rule="conditional", shape_index=data.shape_index,
        keep=None if frag is None else ~frag)
    names = set(data.tag_names)
    never = {}
    for g in present.tolist():
        if gt_h.labels[g] in names:
            continue
        lg = t2l.get(g)
        if lg is None:
            never[gt_h.labels[g]] = {"found": False, "learned": None, "precision": 0.0, "recall": 0.0}
            continue
        inl = learned[m] == lg
        ing = gt_label[m] == g
        prec = float((inl & ing).sum() / max(inl.sum(), 1))
        rec = float((inl & ing).sum() / max(ing.sum(), 1))
        lname = model.hierarchy_.labels[lg]
        never[gt_h.labels[g]] = {"found": bool(prec >= 0.5 and rec >= 0.5), "learned": lname,
                                 "precision": round(prec, 3), "recall": round(rec, 3)}
    return {
        "node_accuracy": node_acc,
        "node_purity": purity,
        "parent_recovery": float(np.mean(list(ok.values()))) if ok else float("nan"),
        "parent_recovery_oracle": oracle,
        "per_label_parent": ok,
        "wrong_parents": wrong,
        "never_named": never,
        "never_named_found": (float(np.mean([v["found"] for v in never.values()]))
                              if never else float("nan")),
        "input_tag_noise": (float(1.0 - tag_truth(data, gt_label, gt_h)[data.tags >= 0].mean())
                            if (data.tags >= 0).any() else float("nan")),
        "n_gt_labels": int(len(present)),
        "n_learned_labels": int(model.hierarchy_.n_labels),
    }


def oracle_parent_recovery(gt_label, parent, gt_hierarchy, root_weight: float = 1.0,
                           rule: str = "paper", shape_index=None, keep=None) -> float:
    """Right parents of the hierarchy step alone: M by Eq. ``eqn:optm`` from the *ground-truth*
    node labels (one-hot p; nodes mixing parts get one extra label), then the tree of
    :func:`~partminer.analysis.hierarchy.hierarchy_parent_from_m` (``rule="paper"``) or of
    :func:`~partminer.analysis.hierarchy.hierarchy_parent_conditional` (``"conditional"``,
    which needs ``shape_index``). ``keep`` (N,) bool leaves the other nodes and their edges
    out (the fragments, as the fit does). The share of ground-truth labels present whose
    parent is right: an upper bound for ``parent_recovery`` that a perfect clustering would
    reach."""
    from ..analysis.estep import normc
    from ..analysis.hierarchy import (
        conditional_statistics,
        hierarchy_parent_conditional,
        hierarchy_parent_from_m,
    )
    from ..geometry import count_pairs

    gt_label = np.asarray(gt_label, np.int64)
    parent = np.asarray(parent, np.int64)
    L = gt_hierarchy.n_labels
    nr = parent >= 0
    lab = np.where(nr, np.where(gt_label < 0, L, gt_label), 0)
    if keep is not None:
        lab = np.where(np.asarray(keep, bool) | ~nr, lab, -1)
    if rule == "conditional":
        if shape_index is None:
            raise ValueError('rule="conditional" needs shape_index')
        par = hierarchy_parent_conditional(
            conditional_statistics(lab, parent, shape_index, L + 1), root_weight)
    else:
        # Eq. eqn:optm with one-hot p: M̄ = parent-child label counts over the edges
        e = nr & (lab >= 0) & (lab[np.maximum(parent, 0)] >= 0)
        m_bar = count_pairs(lab[parent[e]], lab[e], L + 1, L + 1).astype(np.float64)
        par = hierarchy_parent_from_m(normc(m_bar), np.arange(L + 1), root_weight)
    present = [g for g in np.unique(gt_label[nr & (gt_label > 0)]).tolist()]
    if not present:
        return float("nan")
    return float(np.mean([int(par[g]) == int(gt_hierarchy.parent[g]) for g in present]))


# ============================================================================ all of it
def evaluate_analysis(workspace, config=None, seed: int = 0, epochs: int | None = None,
                      ground_truth: bool | None = None, synth_root=None,
                      experiments=("tag_accuracy", "nmi", "tag_frequency")) -> dict:
    """Every analysis experiment on one workspace: the dict ``partminer eval analysis --json``
    prints (``category``, ``tag_accuracy``, ``nmi``, ``tag_frequency``, and ``ground_truth`` on
    synthetic workspaces). ``ground_truth=None`` runs the ground-truth checks when
    :mod:`partminer.synth` can find the shapes' sidecars."""
    import time

    from ..analysis import collect_part_data
    from ..workspace import Workspace

    ws = workspace if isinstance(workspace, Workspace) else Workspace.open(workspace)
    cfg = _config(config)
    if epochs is not None:
        cfg = cfg.replace(n_epochs=int(epochs))
    data = collect_part_data(ws)
    out: dict = {"category": ws.category, "n_shapes": len(data.shape_ids), "n_nodes": len(data),
                 "n_tagged": int((data.tags >= 0).sum()), "tags": list(data.tag_names)}
    t0 = time.perf_counter()
    gt = None
    if ground_truth is not False:
        try:
            gt = ground_truth_labels(ws, data, synth_root)
        except Exception as e:  # real data: no sidecars
            if ground_truth:
                raise
            logger.info("no ground truth for %s (%s)", ws.path, e)
    if "tag_accuracy" in experiments:
        out["tag_accuracy"] = tag_accuracy_experiment(
            data, cfg, seed, tag_right=None if gt is None else tag_truth(data, *gt))
    if "nmi" in experiments:
        out["nmi"] = nmi_experiment(data, cfg, seed, gt_label=None if gt is None else gt[0])
    model = None
    if "tag_frequency" in experiments or ground_truth is not False:
        model = _fit(data, data.tags, list(data.tag_names), cfg, seed)
        out["tag_frequency"] = tag_frequency_table(data, model)
        out["n_labels"] = model.hierarchy_.n_labels
    if gt is not None and model is not None:
        out["ground_truth"] = ground_truth_evaluation(ws, data, model, synth_root, gt=gt)
    out["seconds"] = time.perf_counter() - t0
    return out


__all__ = ["ROWS", "tag_accuracy_experiment", "nmi_experiment", "tag_folds",
           "tag_frequency_table", "ground_truth_labels", "tag_truth", "ground_truth_evaluation",
           "oracle_parent_recovery", "evaluate_analysis", "supervised_rf_accuracy",
           "supervised_rf_predict", "holdout_split"]
