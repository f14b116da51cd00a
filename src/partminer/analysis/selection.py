"""Choosing the number of clusters D from the data (``PartAnalyzer(n_clusters="auto")``;
beyond the paper, whose Sec. 7 leaves it open)."""

from __future__ import annotations

import logging
import math
import warnings
from collections.abc import Sequence

import numpy as np
import torch

from ..errors import ConvergenceWarning
from .estep import e_objective, edge_weight_arg
from .inputs import check_part_inputs
from .inputs import subset_shapes as _subset

logger = logging.getLogger(__name__)

#: the default candidates of ``n_clusters="auto"``: these multiples of the default rule
AUTO_SCALES = (0.5, 0.75, 1.0, 1.5, 2.0)


def default_candidates(n_tags: int, floor: int) -> list[int]:
    """The candidate D of ``n_clusters="auto"``: :data:`AUTO_SCALES` times the default rule
    ``max(2·|T| + 5, floor)`` (:func:`~.em.default_n_clusters`), rounded, each at least
    ``|T| + 1`` (a cluster per tag and one more), without repeats, ascending."""
    from .em import default_n_clusters

    d0 = default_n_clusters(n_tags, floor)
    return sorted({max(n_tags + 1, 2, round(s * d0)) for s in AUTO_SCALES})


def select_n_clusters(model, features, shape_index, parent, tags, tag_names,
                      candidates: Sequence[int] | None = None, n_epochs: int = 8,
                      holdout: float = 0.3) -> dict:
    """:meth:`~partminer.analysis.em.PartAnalyzer.select_n_clusters` for ``model``'s
    hyperparameters (each candidate is a fresh fit with them)."""
    feats, si, par, tg, _ = check_part_inputs(features, shape_index, parent, tags)
    if candidates is None:
        candidates = default_candidates(len(tag_names), model.min_clusters)
    rng = np.random.default_rng(model.random_state)
    us = np.unique(si)
    test_shapes = rng.choice(us, max(1, int(round(holdout * len(us)))), replace=False)
    test = np.isin(si, test_shapes)
    tr_idx, te_idx = np.flatnonzero(~test), np.flatnonzero(test)
    scores = {}
    for d in candidates:
        sub = type(model)(**{**model.get_params(), "n_clusters": int(d), "n_epochs": n_epochs})
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            sub.fit(*_subset(feats, si, par, tg, tr_idx), tag_names=tag_names)
        f2, s2, p2, t2 = _subset(feats, si, par, tg, te_idx)
        fe, se, pe, _, de = check_part_inputs(f2, s2, p2, t2)
        P = sub._predict_proba_arrays(fe, se, pe, de)
        fx = sub._embed(fe)
        dist = sub._dist(fx, torch.from_numpy(sub.cluster_centers_))
        n = int((pe >= 0).sum())
        free = e_objective(P, dist, pe, np.log(sub.M_), model.lambda_c, model.lambda_m,
                           edge_weight_arg(pe, model.edge_weight)) / max(n, 1)
        F = sub.cluster_centers_.shape[1]
        pen = model.lambda_c * (F * d + d * d) * math.log(max(n, 2)) / (2 * max(n, 1))
        scores[int(d)] = float(free + pen)
        logger.info("select_n_clusters: D=%d held-out score %.4f", d, scores[int(d)])
    best = min(scores, key=scores.get)
    model.n_clusters_scores_ = scores
    return {"n_clusters": int(best), "scores": scores}

