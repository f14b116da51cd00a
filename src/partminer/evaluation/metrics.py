"""Evaluation metrics: pure functions of label arrays (no I/O, no models).

Used by :mod:`partminer.evaluation.protocols` for the paper's tables (Sec. 6) and the
synthetic-ground-truth checks.
"""

from __future__ import annotations

import numpy as np

from ..geometry import count_pairs


def accuracy(pred, true, ignore: int | None = None) -> float:
    """Share of entries where ``pred == true`` (entries with ``true == ignore`` are skipped).

    Returns ``nan`` for an empty set."""
    pred = np.asarray(pred)
    true = np.asarray(true)
    if pred.shape != true.shape:
        raise ValueError(f"pred has shape {pred.shape}, true {true.shape}")
    m = np.ones(true.shape, bool) if ignore is None else true != ignore
    return float((pred[m] == true[m]).mean()) if m.any() else float("nan")


def contingency(a, b) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Counts ``C[i, j]`` of items with ``a == ua[i]`` and ``b == ub[j]``; returns (C, ua, ub)."""
    a = np.asarray(a).reshape(-1)
    b = np.asarray(b).reshape(-1)
    ua, ia = np.unique(a, return_inverse=True)
    ub, ib = np.unique(b, return_inverse=True)
    c = count_pairs(ia, ib, len(ua), len(ub))
    return c, ua, ub


def entropy(labels) -> float:
    """Shannon entropy (nats) of the empirical distribution of ``labels``."""
    _, cnt = np.unique(np.asarray(labels), return_counts=True)
    p = cnt / cnt.sum()
    return float(-(p * np.log(p)).sum())


def mutual_information(a, b) -> float:
    """Mutual information (nats) of two labelings."""
    c, _, _ = contingency(a, b)
    n = c.sum()
    if n == 0:
        return 0.0
    pij = c / n
    pi = pij.sum(1, keepdims=True)
    pj = pij.sum(0, keepdims=True)
    nz = pij > 0
    return float((pij[nz] * np.log(pij[nz] / (pi @ pj)[nz])).sum())


def nmi(a, b) -> float:
    """Normalised mutual information ``I(a; b) / sqrt(H(a) H(b))`` (Table ``tab:embedeva``).

    1 for identical partitions (up to renaming); 0 when either labeling is constant, or for
    independent labelings. Same value as scikit-learn's ``normalized_mutual_info_score`` with
    ``average_method="geometric"``."""
    ha, hb = entropy(a), entropy(b)
    if ha == 0 or hb == 0:
        return 1.0 if ha == hb == 0 else 0.0
    return float(mutual_information(a, b) / np.sqrt(ha * hb))


def match_labels(pred, true) -> dict:
    """One-to-one map pred label -> true label maximising agreement (linear assignment).

    Pairs with zero co-occurrence are left out."""
    from scipy.optimize import linear_sum_assignment

    c, up, ut = contingency(pred, true)
    if c.size == 0:
        return {}
    r, k = linear_sum_assignment(c, maximize=True)
    return {up[i].item(): ut[j].item() for i, j in zip(r, k) if c[i, j] > 0}


def matched_accuracy(pred, true, ignore: int | None = -1) -> float:
    """Accuracy after the one-to-one relabeling of :func:`match_labels` (unmatched = wrong)."""
    pred = np.asarray(pred)
    true = np.asarray(true)
    m = np.ones(true.shape, bool) if ignore is None else true != ignore
    if not m.any():
        return float("nan")
    mp = match_labels(pred[m], true[m])
    mapped = np.array([mp.get(x.item(), None) for x in pred[m]], dtype=object)
    return float(np.mean(mapped == true[m].astype(object)))


def parent_recovery(true_parent, learned_parent, true_to_learned: dict) -> tuple[float, dict]:
    """Share of ground-truth parts whose learned label's parent is the learned label of their
    true parent (the root maps to the root, label 0).

    Parameters
    ----------
    true_parent : (G,) int
        Ground-truth hierarchy parents (label 0 = root, parent -1).
    learned_parent : (L,) int
        Learned hierarchy parents.
    true_to_learned : dict
        Ground-truth label -> learned label (unmatched ground-truth labels count as wrong).

    Returns
    -------
    share : float
        Over ground-truth labels 1..G-1.
    per_label : dict label -> bool
    """
    true_parent = np.asarray(true_parent)
    learned_parent = np.asarray(learned_parent)
    t2l = dict(true_to_learned)
    t2l[0] = 0
    ok = {}
    for g in range(1, len(true_parent)):
        lg = t2l.get(g)
        lp = t2l.get(int(true_parent[g]))
        ok[g] = bool(lg is not None and lp is not None and int(learned_parent[lg]) == lp)
    return (float(np.mean(list(ok.values()))) if ok else float("nan")), ok


def tag_frequency(shape_index, tags, n_tags: int, n_shapes: int | None = None) -> np.ndarray:
    """(T,) percentage of shapes with at least one node carrying each tag (Table
    ``tab:labelfrequency``)."""
    si = np.asarray(shape_index)
    tg = np.asarray(tags)
    n_shapes = int(len(np.unique(si))) if n_shapes is None else int(n_shapes)
    m = tg >= 0
    has = np.zeros((max(n_tags, 1), int(si.max()) + 1 if len(si) else 1), bool)
    has[tg[m], si[m]] = True
    return 100.0 * has[:n_tags].sum(1) / max(n_shapes, 1)


__all__ = ["accuracy", "contingency", "entropy", "mutual_information", "nmi", "match_labels",
           "matched_accuracy", "parent_recovery", "tag_frequency"]


def purity(pred, true) -> float:
    """Share of items whose predicted cluster's majority true label is their own.

    Every predicted cluster is mapped to the true label it overlaps most (many-to-one), the
    standard score of an over-complete clustering (a one-to-one matching such as
    :func:`match_labels` caps it when there are more clusters than true labels).

    Parameters
    ----------
    pred, true : (n,) int, non-negative
    """
    pred, true = np.asarray(pred, np.int64), np.asarray(true, np.int64)
    if len(pred) == 0:
        return float("nan")
    nt = int(true.max()) + 1
    counts = count_pairs(pred, true, int(pred.max()) + 1, nt)
    return float(counts.max(1).sum() / len(pred))
