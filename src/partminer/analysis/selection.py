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


def select_n_clusters(model, features, shape_index, parent, tags, tag_names,
                      candidates: Sequence[int] | None = None, n_epochs: int = 8,
                      holdout: float = 0.3) -> dict:
    """:meth:`~partminer.analysis.em.PartAnalyzer.select_n_clusters` for ``model``'s
    hyperparameters (each candidate is a fresh fit with them)."""
    feats, si, par, tg, _ = check_part_inputs(features, shape_index, parent, tags)
    T = len(tag_names)
    if candidates is None:
        base = max(T, 2)
        candidates = sorted({max(1, T), base + 1, base + 2, int(1.5 * base) + 2, 2 * base + 5,
                             3 * base + 5})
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

