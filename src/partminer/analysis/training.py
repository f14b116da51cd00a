"""The training loop of :class:`~partminer.analysis.em.PartAnalyzer` (Sec. 4.2, App. C).

:func:`fit_em` runs the initialisation of Sec. 4.2 (after the optional warm-up,
:func:`warmup`), then ``n_epochs`` passes over mini-batches of whole shapes. Each batch has
an E-step (coordinate descent of App. C, :func:`~.estep.e_step`), its S and D pairs
(``PartAnalyzer._batch_pairs``), ``m_steps`` Adam steps on θ and the centres (Eq.
``eqn:embedding``) and the stochastic update of M (Eqs. ``eqn:updateM-minibatch``,
``eqn:updatecm_minibatch``). The estimator keeps the hyperparameters, the input scaling and
the inference; this module only fits.
"""

from __future__ import annotations

import logging
import time
import warnings

import numpy as np
import torch

from ..errors import ConvergenceWarning
from .alike import merge_alike
from .embedding import PART_TOWERS, part_embedding
from .estep import e_step, edge_weight_arg, m_statistics, median_centers, normc, tree_levels
from .heights import node_heights, split_heights
from .hierarchy import build_hierarchy
from .nesting import label_tags, nest_hierarchy, nest_pairs, node_labels
from .pairs import NearRelation, _unique_pairs, projection_basis
from .placement import split_hierarchy, tagged_nodes
from .siblings import feature_sizes, split_siblings

logger = logging.getLogger("partminer.analysis.em")

#: the δ-rule near pairs are cached for the whole fit (:class:`~.pairs.NearRelation`) when its
#: estimated k-d tree candidates are at most this many (16 bytes each while it is built; 2,000
#: cars: 12 M); beyond, each batch finds its own (the same pairs, slower)
NEAR_CACHE_MAX_CANDIDATES = 40_000_000
#: nodes sampled for that estimate; a fit with no more non-root nodes than this skips it (the
#: estimate would be the relation's own k-d tree search, done twice)
NEAR_ESTIMATE_SAMPLE = 20_000
#: random node pairs whose median L1 distance calibrates ``linear_skip`` (:func:`init_linear_skip`)
SKIP_CALIBRATION_PAIRS = 4000
#: non-root nodes whose principal directions start the skip map (``skip_init="pca"``)
SKIP_PCA_SAMPLE = 20_000
#: the most Lloyd iterations that refine the seeded centres (``init_centers="kmeans"``)
LLOYD_MAX_ITER = 100


def local_parent(parent, idx, n):
    """Parents of the rows ``idx`` as positions within ``idx`` (-1: a root)."""
    pos = np.full(n, -1, np.int64)
    pos[idx] = np.arange(len(idx))
    return np.where(parent[idx] >= 0, pos[np.maximum(parent[idx], 0)], -1)


def initial_centers(fx, nonroot, tg, n_tags, D, how, rng, inner=None, inner_share=0.0,
                    power=1.0):
    """(D, F) centres of Sec. 4.2: the mean embedding of each tag's parts for the first
    ``min(n_tags, D)`` clusters; the others (and tags without parts) normal samples with the
    embeddings' mean and spread (``how="normal"``, the paper) or, beyond the paper, k-means++
    seeding on the non-root embeddings (``"kmeans++"``: sampling weighted by the L1 distance
    to the nearest centre to the power ``power``, so that no centre starts far from every
    part). With ``inner`` ((N,) bool: nodes with children) and ``inner_share > 0``, the first
    ``round(inner_share · untagged)`` of the k-means++ centres are drawn among inner nodes
    only (group parts are few, and the parents of the canonical tree).

    ``how="kmeans"`` (beyond the paper) seeds as ``"kmeans++"`` does, then refines every
    centre, the tag means included, by Lloyd's iterations on the non-root embeddings
    (:class:`sklearn.cluster.KMeans` started from the seeds, at most ``LLOYD_MAX_ITER``
    iterations): the seeds alone leave parts of one kind split over two centres and
    parts of several kinds on one, and the nearest-centre assignment of Sec. 4.2 starts the
    EM from that (docs/analysis.md, "Centres refined by k-means")."""
    centers = torch.empty((D, fx.shape[1]))
    pts = fx[nonroot]  # the non-root embeddings: one copy for the spread, the seeds and Lloyd
    mu, sd = pts.mean(0), pts.std(0) + 1e-6
    gen = torch.Generator().manual_seed(int(rng.integers(2**31)))
    centers.copy_(mu + sd * torch.randn((D, fx.shape[1]), generator=gen))
    have = []
    for t in range(min(n_tags, D)):
        m = tg == t
        if m.any():
            centers[t] = fx[m].mean(0)
            have.append(t)
    if how in ("kmeans++", "kmeans") and len(have) < D:
        chosen = centers[have] if have else pts[:1]
        rest = [k for k in range(D) if k not in have]
        in_pts = None if inner is None else np.asarray(inner, bool)[np.asarray(nonroot, bool)]
        n_inner = 0 if in_pts is None or not in_pts.any() else round(inner_share * len(rest))
        for i, k in enumerate(rest):
            dmin = torch.cdist(pts, chosen, p=1).min(1).values.double().numpy() ** power
            if i < n_inner:
                dmin = dmin * in_pts
            pr = dmin / dmin.sum() if dmin.sum() > 0 else None
            j = int(rng.choice(len(pts), p=pr))
            centers[k] = pts[j]
            chosen = torch.cat([chosen, pts[j:j + 1]])
    if how == "kmeans":
        centers = lloyd_refine(pts, centers)
    return centers


def lloyd_refine(pts, centers):
    """``centers`` refined by Lloyd's iterations (squared Euclidean k-means) on ``pts``,
    started from them (an emptied centre is moved, as KMeans does, to a point far from its
    own). In one thread: KMeans' OpenMP threads spin on a busy machine (as in
    :mod:`.placement`)."""
    from sklearn.cluster import KMeans
    from threadpoolctl import threadpool_limits

    X = np.asarray(pts, np.float64)
    if len(X) < len(centers):  # fewer points than centres: KMeans refuses
        return centers
    with threadpool_limits(1), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # sklearn's duplicate-point ConvergenceWarning
        km = KMeans(len(centers), init=np.asarray(centers, np.float64), n_init=1,
                    max_iter=LLOYD_MAX_ITER).fit(X)
    return torch.from_numpy(km.cluster_centers_.astype(np.float32))


def new_embedding(model):
    """The (Glorot-initialised) network f of ``model``'s configuration on its fitted
    ``feature_dims_``: the one place that maps the settings to :func:`part_embedding`, for a
    fit and for loading a saved model."""
    return part_embedding(model.feature_dims_, model.embedding_norm,
                          linear_skip=model.linear_skip is not None,
                          skip_trainable=model.skip_trainable)


def init_linear_skip(model, feats, nonroot_rows, rng):
    """Set the start of the skip map of ``model.embedding_`` (``linear_skip``, beyond the
    paper; trained from there with the network when ``skip_trainable``).

    The map starts as a linear map W of the *raw* x, the metric of the paper's x row, to f's
    64 dimensions: by ``skip_init``, x's top principal directions on ``SKIP_PCA_SAMPLE``
    non-root nodes (``"pca"``, the linear map to 64 dimensions that keeps the most of x's
    Euclidean distances, times sqrt(S) so that its entries have a standard normal's size, as
    the Gaussian start's do: Adam's steps are of a fixed size per entry) or a Gaussian random
    projection (``"gaussian"``). The network sees standardised x, so the map of a
    standardised row is stored as ``diag(input_scale) W``. Its scale makes the median L1
    distance between ``SKIP_CALIBRATION_PAIRS`` random pairs of non-root nodes equal to
    ``linear_skip · σd``; so at the start f(x) is, up to the towers' small Glorot output, a
    distance-keeping projection of x at the margin's scale. Returns that scale (0 when every
    sampled pair projects to one point, leaving the plain network)."""
    net = model.embedding_
    seed = int(rng.integers(2**31))
    n_in = sum(model.feature_dims_[k] for k in net.keys)
    if model.skip_init == "pca":  # x's top principal directions (orthonormal columns)
        pick = np.sort(np.random.default_rng(seed).choice(
            nonroot_rows, min(SKIP_PCA_SAMPLE, len(nonroot_rows)), replace=False))
        sample = np.concatenate([np.asarray(feats[k][pick], np.float32) for k in net.keys], 1)
        basis = projection_basis(sample, rank=net.out_dim, sample=len(pick), seed=seed)
        # S <= 64 inputs: the identity, padded with zero columns, keeps every distance
        # (times sqrt(S): entries of the Gaussian start's size, for Adam's fixed step size)
        g = torch.eye(n_in, net.out_dim) if basis is None else \
            torch.from_numpy(basis.astype(np.float32)) * float(np.sqrt(n_in))
    else:  # "gaussian": a random projection
        g = torch.randn((n_in, net.out_dim), generator=torch.Generator().manual_seed(seed))
    if model.input_scale_:
        sc = torch.from_numpy(np.concatenate([model.input_scale_[k] for k in net.keys]))
        g = sc[:, None] * g
    net.set_linear_skip(g, 1.0)
    a = rng.choice(nonroot_rows, SKIP_CALIBRATION_PAIRS)
    b = rng.choice(nonroot_rows, SKIP_CALIBRATION_PAIRS)
    rows, inv = np.unique(np.concatenate([a, b]), return_inverse=True)
    with torch.no_grad():
        z = net.skip(model._tensors(feats, rows))
    ia, ib = torch.from_numpy(inv[:len(a)]), torch.from_numpy(inv[len(a):])
    med = float((z[ia] - z[ib]).abs().sum(1).median())
    scale = model.linear_skip * model.margin / med if med > 0 else 0.0
    net.set_linear_skip(g, scale)
    logger.info("linear skip (%s): median random-pair L1 %.4g -> scale %.4g",
                model.skip_init, med, scale)
    return scale


def fit_em(model, feats, si, par, tg, depth, tag_names, D, category):
    """The generalized EM of :meth:`PartAnalyzer.fit` on checked arrays (D clusters); sets
    the fitted attributes of ``model``."""
    t0 = time.perf_counter()
    seed = model.random_state
    rng = np.random.default_rng(seed)
    torch.manual_seed(int(rng.integers(2**31)) if seed is not None else torch.seed() % 2**31)
    model.feature_groups_ = [k for k in PART_TOWERS if k in feats]
    model.feature_dims_ = {k: int(feats[k].shape[1]) for k in model.feature_groups_}
    model._fit_input_scaling(feats)
    model.tag_names_ = list(tag_names)
    model.category_ = category
    model.n_clusters_ = D
    N = len(si)
    L = D + 1
    nonroot = par >= 0
    seed_b = int(rng.integers(2**31))
    rows = np.random.default_rng(seed_b).choice(N, min(5000, N), replace=False)
    model._basis = projection_basis(model._near_x(feats, np.sort(rows)), seed=seed_b)

    shape_local, shape_nodes = shape_node_lists(si)
    model._near = near_cache(model, feats, nonroot, shape_local, seed_b)

    # ---- initialisation (Sec. 4.2)
    model.embedding_ = new_embedding(model)  # Glorot
    if model.linear_skip is not None and nonroot.any():
        init_linear_skip(model, feats, np.flatnonzero(nonroot), rng)
    if model.warmup_steps:
        warmup(model, feats, tg, par, shape_local, shape_nodes, N, rng)
    fx = model._embed(feats)
    inner = np.bincount(par[nonroot], minlength=N) > 0
    centers = initial_centers(fx, nonroot, tg, len(tag_names), D, model.init_centers, rng,
                              inner, model.seed_inner_share, model.seed_power)
    dist = model._dist(fx, centers)
    P = np.zeros((N, L))
    P[~nonroot, 0] = 1.0
    near = np.argmin(dist[nonroot][:, 1:], axis=1) + 1
    P[np.flatnonzero(nonroot), near] = 1.0
    fixed = model._fixed_labels(tg, par, D)
    if fixed is not None:
        rows = np.flatnonzero(fixed >= 1)
        P[rows] = 0.0
        P[rows, fixed[rows]] = 1.0
    # whole shapes per batch, so the batch's children counts are the global ones
    ew = edge_weight_arg(par, model.edge_weight)
    m_bar = m_statistics(P, par, ew)
    M = normc(m_bar, model.eps)
    model.init_proba_ = P[:, 1:].copy()

    model.centers_param_ = torch.nn.Parameter(centers.clone())
    opt = torch.optim.Adam([
        {"params": list(model.embedding_.parameters()), "lr": model.learning_rate},
        {"params": [model.centers_param_], "lr": model.center_learning_rate},
    ])
    lam_c, lam_s, lam_d, lam_m = model.lambda_c, model.lambda_s, model.lambda_d, model.lambda_m
    ec_scale = float(model.ec_scale)
    cluster_w = None  # Ec's factor at the clusters no tag started (ec_free_scale)
    if model.ec_free_scale is not None and float(model.ec_free_scale) != 1.0:
        cluster_w = torch.ones(D)
        cluster_w[min(len(tag_names), D):] = float(model.ec_free_scale)
    model.history_: list[dict] = []
    converged = False
    prev = None
    for epoch in range(model.n_epochs):
        te = time.perf_counter()
        perm = rng.permutation(len(shape_nodes))
        acc = dict(Ec=0.0, Es=0.0, Ed=0.0, Em=0.0, H=0.0, n_s_pairs=0, n_d_pairs=0)
        for b0 in range(0, len(perm), model.batch_shapes):
            idx = np.concatenate([shape_nodes[s] for s in perm[b0:b0 + model.batch_shapes]])
            lpar = local_parent(par, idx, N)
            ldepth = depth[idx]
            levels = tree_levels(lpar, ldepth)
            raw = model._rows(feats, idx)
            nx = model._near_x(raw) if model.d_margin == "scaled" or model._near is None else None
            near_b = model._batch_near(perm[b0:b0 + model.batch_shapes], idx)
            xb = model._tensors(raw, inplace=True)  # raw is standardised in place
            # ---- E-step (Eq. eqn:clustering). f is computed once with its graph: the
            # parameters do not change before the first M-step, which reuses it
            f_first = model.embedding_(xb)
            with torch.no_grad():
                distb = model._dist(f_first.detach(), model.centers_param_.detach())
            log_m = np.log(M)
            pb = e_step(distb, lpar, levels, log_m, lam_c, lam_m, P[idx], model.n_sweeps,
                        None if fixed is None else fixed[idx], None if ew is None else ew[idx])
            P[idx] = pb
            nr = lpar >= 0
            acc["Em"] += -float(np.einsum("nu,uv,nv->", pb[lpar[nr]], log_m,
                                          pb[nr] if ew is None else ew[idx][nr, None] * pb[nr]))
            q = pb[nr]
            acc["H"] += -float(np.where(q > 0, q * np.log(np.where(q > 0, q, 1)), 0).sum())
            # ---- pairs
            s_pairs, dp = model._batch_pairs(tg[idx], nx, near_b, lpar, shape_local[idx], rng)
            acc["n_s_pairs"] += len(s_pairs)
            acc["n_d_pairs"] += len(dp)
            # ---- M-step: Adam on θ and c (Eq. eqn:embedding), p and M fixed
            pt = torch.from_numpy(pb[nr][:, 1:].astype(np.float32))
            nr_idx = torch.from_numpy(np.flatnonzero(nr))
            sp, sw = _unique_pairs(s_pairs)
            dpt = torch.from_numpy(dp)
            margin = model.margin
            if model.d_margin == "scaled" and len(dp):
                dx = np.sqrt(((nx[dp[:, 0]].astype(np.float64) - nx[dp[:, 1]]) ** 2).sum(1))
                tau = max(float(np.median(dx)), 1e-12)
                margin = torch.from_numpy((model.margin * np.minimum(1.0, dx / tau)).astype(np.float32))
            dw = d_pair_weights(model.d_weight, pb, dp, tg[idx])
            weights = m_loss_weights(model.m_loss, (lam_c * ec_scale, lam_s, lam_d),
                                     len(nr_idx), float(sw.sum()), len(dpt))
            for step in range(model.m_steps):
                opt.zero_grad()
                f = f_first if step == 0 else model.embedding_(xb)
                f_first = None
                loss, ec, es, ed = m_step_loss(f, model.centers_param_, pt, nr_idx, sp, sw, dpt,
                                               margin, dw, weights, cluster_w)
                if step == 0:
                    acc["Ec"] += float(ec.detach())
                    acc["Es"] += float(es.detach())
                    acc["Ed"] += float(ed.detach())
                if loss.requires_grad:
                    loss.backward()
                    opt.step()
            if model.center_update == "median_batch":
                with torch.no_grad():
                    fbn = model.embedding_(xb).numpy()
                    lab = np.where(nr, pb[:, 1:].argmax(1), -1)
                    model.centers_param_.copy_(torch.from_numpy(median_centers(
                        fbn, lab, model.centers_param_.detach().numpy())))
            # ---- M by stochastic EM (Eqs. eqn:updateM-minibatch, eqn:updatecm_minibatch)
            stats_b = m_statistics(pb, lpar, None if ew is None else ew[idx])
            m_bar = (1 - model.eta) * m_bar + model.eta * stats_b
            M = normc(m_bar, model.eps)
        if model.center_update == "median":
            lab = np.where(nonroot, P[:, 1:].argmax(1), -1)
            with torch.no_grad():
                model.centers_param_.copy_(torch.from_numpy(median_centers(
                    model._embed(feats).numpy(), lab, model.centers_param_.detach().numpy())))
        total = (lam_c * acc["Ec"] + lam_s * acc["Es"] + lam_d * acc["Ed"] + lam_m * acc["Em"]
                 - acc["H"])
        rec = {"epoch": epoch + 1, **acc, "total": total, "seconds": time.perf_counter() - te}
        model.history_.append(rec)
        logger.info("epoch %d: E=%.4g Ec=%.4g Es=%.4g Ed=%.4g Em=%.4g H=%.4g (%.1fs)",
                    epoch + 1, total, acc["Ec"], acc["Es"], acc["Ed"], acc["Em"], acc["H"],
                    rec["seconds"])
        if model.callback is not None:
            model.callback(epoch + 1, rec)
        if prev is not None and abs(total - prev) <= model.tol * max(abs(prev), 1e-12):
            converged = True
        else:
            converged = False
        prev = total

    model._basis = model._near = None
    model.cluster_centers_ = model.centers_param_.detach().clone().numpy()
    del model.centers_param_
    model.M_ = M
    model.m_bar_ = m_bar
    # final E-step over all shapes with the final parameters
    model.proba_ = model._predict_proba_arrays(feats, si, par, depth, P, fixed)[:, 1:]
    model.labels_cluster_ = np.where(nonroot, model.proba_.argmax(1), -1)
    take_hierarchy(model, tg, par, si, feats.get("com"), feature_sizes(feats))
    model.converged_ = converged
    model.fit_seconds_ = time.perf_counter() - t0
    if not converged:
        warnings.warn(
            f"PartAnalyzer did not converge in {model.n_epochs} epochs (relative change of the "
            f"objective above tol={model.tol}); increase n_epochs", ConvergenceWarning, stacklevel=3)


def shape_node_lists(si):
    """``(shape_local, shape_nodes)``: every node's shape numbered 0 .. S − 1, and the node
    rows of each shape (a batch is a set of whole shapes, so its children counts are the
    global ones)."""
    uniq, shape_local = np.unique(si, return_inverse=True)
    order = np.argsort(shape_local, kind="stable")
    starts = np.searchsorted(shape_local[order], np.arange(len(uniq) + 1))
    return shape_local, [order[starts[i]:starts[i + 1]] for i in range(len(uniq))]


def near_cache(model, feats, nonroot, shape_local, seed):
    """The δ-rule near pairs of all nodes, found once for a fit (:class:`~.pairs.NearRelation`
    on ``model._basis``; each batch takes its own from them), or None where the estimated k-d
    tree candidates exceed :data:`NEAR_CACHE_MAX_CANDIDATES` (each batch then finds its own)."""
    tn = time.perf_counter()
    groups = [feats[k] for k in model._near_group_names()]
    est = 0.0 if int(nonroot.sum()) <= NEAR_ESTIMATE_SAMPLE else \
        NearRelation.estimate_candidates(groups, model.delta, ~nonroot, model._basis,
                                         sample=NEAR_ESTIMATE_SAMPLE, seed=seed)
    if est > NEAR_CACHE_MAX_CANDIDATES:
        logger.info("near pairs: about %.3g candidates, above NEAR_CACHE_MAX_CANDIDATES; "
                    "found batch by batch", est)
        return None
    near = NearRelation(groups, model.delta, ~nonroot, shape_local, model._basis)
    logger.info("near pairs (delta=%g): %d in %.1fs", model.delta, len(near), time.perf_counter() - tn)
    return near


def d_pair_weights(d_weight, pb, dp, tb):
    """Ed's pair weights ω of the D pairs ``dp`` (batch rows) for ``PartAnalyzer.d_weight``,
    or None (all 1): ``"label"``, 1 − p_a·p_b (the batch's probabilities ``pb``, root column
    included); ``"tagged"``, 1 where both nodes carry a tag (``tb``); ``"all"``, None."""
    if not len(dp) or d_weight == "all":
        return None
    a, b = dp[:, 0], dp[:, 1]
    if d_weight == "label":
        return torch.from_numpy((1.0 - (pb[a] * pb[b]).sum(1)).astype(np.float32))
    return torch.from_numpy(((tb[a] >= 0) & (tb[b] >= 0)).astype(np.float32))


def take_hierarchy(model, tg, par, si, com=None, size=None) -> None:
    """The outputs of Sec. 4.3 from a fitted model's ``M_``, ``m_bar_`` and final cluster
    labels ``labels_cluster_``: the canonical hierarchy, the naming, then the rules after the
    fit (the nest split, the fold of group labels of one role, the position split, the sibling
    split, the height split), and ``labels_`` of every node. ``tg``: the input tags the fit
    saw; ``par``, ``si``: parents and shape indices; ``com``: the nodes' centres of mass (None:
    no position or height split); ``size``: their log diameters (None: no sibling or height
    split).

    Only the hard labels, M, the scene graphs, the centres of mass and the sizes are used, so the outputs
    can be taken again with other post-fit settings without fitting again
    (``benchmarks/bench_retake.py``).
    """
    m_bar = model.m_bar_
    # the soups under the root are left out of the tree's counts (root_soup="tree")
    soup = model._tree_excluded(par)
    model.hierarchy_, model.cluster_to_label_, model.tag_map_ = build_hierarchy(
        model.M_, model.labels_cluster_, tg, model.tag_names_, root_weight=model.root_weight,
        merge_tagged=model.merge_tagged, m_bar=m_bar, rule=model.hierarchy_rule,
        merge_min_rate=getattr(model, "merge_min_rate", None),  # absent from models pickled before session 18
        match_min_share=getattr(model, "match_min_share", None),  # and before session 23
        node_parent=par, node_shape=si, tree_exclude=soup)
    model.nest_outer_ = None
    model.folded_labels_ = {}
    if model.nest_share and model.hierarchy_rule == "conditional":
        lab = node_labels(model.labels_cluster_, par, model.cluster_to_label_)
        model.hierarchy_, model.nest_outer_ = nest_hierarchy(
            model.hierarchy_, lab if soup is None else np.where(soup, -1, lab),
            par, si, float(model.nest_share), root_weight=model.root_weight,
            tag_names=model.tag_names_)
    if model.alike_overlap and model.hierarchy_rule == "conditional":
        h, c2l, outer, folded = merge_alike(
            model.hierarchy_, model.labels_cluster_, par, si, model.cluster_to_label_,
            model.tag_names_, model.nest_outer_, overlap=float(model.alike_overlap),
            root_weight=model.root_weight, exclude=soup)
        model.hierarchy_, model.cluster_to_label_, model.nest_outer_ = h, c2l, outer
        model.folded_labels_ = folded
    model.position_splits_ = model.sibling_splits_ = model.height_splits_ = None
    lab = model._node_labels(model.labels_cluster_, par)
    if model.position_split and model.hierarchy_rule == "conditional" and com is not None:
        split_by_position(model, lab, tg, par, si, com, exclude=soup)
    lab = model._with_twins(lab, com)
    if (getattr(model, "sibling_split", None) and model.hierarchy_rule == "conditional"
            and size is not None):
        split_by_size(model, lab, tg, par, si, size, exclude=soup)
    lab = model._with_siblings(lab, size, par)
    if (getattr(model, "height_split", None) and model.hierarchy_rule == "conditional"
            and size is not None and com is not None):
        split_by_height(model, lab, tg, par, si, com, size, exclude=soup)
    model.labels_ = model._with_heights(lab, com, size, par)


def _tagged(model, lab, tg) -> np.ndarray:
    """(N,) bool: the nodes whose input tag ``tg`` is the tag their hard label ``lab`` stands
    for in the model's current hierarchy (what the post-fit splits weigh)."""
    return tagged_nodes(lab, tg, model.tag_names_, label_tags(
        model.hierarchy_.labels, model.tag_names_, model.nest_outer_))


def split_by_position(model, lab, tg, par, si, com, exclude=None) -> None:
    """The position split (:mod:`~.placement`, ``model.position_split`` the ratio) of a model
    whose hierarchy, nest split and fold are taken: judged on the hard labels ``lab`` (``-1``:
    left out) with the input tags ``tg``; sets ``hierarchy_`` and ``position_splits_``.
    ``exclude``: nodes left out of the decision and the tree's counts (the soups)."""
    tagged = _tagged(model, lab, tg)
    h, split, centres, stats = split_hierarchy(
        model.hierarchy_, lab, com, tagged, par, si, root_weight=model.root_weight,
        exclude=exclude, ratio=float(model.position_split), families=nest_pairs(model.nest_outer_))
    model.hierarchy_ = h
    model.position_splits_ = {"split": split, "centres": centres, "stats": stats}


def split_by_size(model, lab, tg, par, si, size, exclude=None) -> None:
    """The sibling split (:mod:`~.siblings`, ``model.sibling_split`` the least share of sibling
    pairs split) of a model whose hierarchy and position split are taken: judged on the hard
    labels ``lab`` (twins applied; ``-1``: left out) with the input tags ``tg`` and the log
    diameters ``size``; sets ``hierarchy_`` and ``sibling_splits_``. ``exclude``: nodes left
    out of the decision and the tree's counts (the soups)."""
    tagged = _tagged(model, lab, tg)
    model.hierarchy_, model.sibling_splits_ = split_siblings(
        model.hierarchy_, lab, size, tagged, par, si, root_weight=model.root_weight,
        exclude=exclude, rate=float(model.sibling_split))


def split_by_height(model, lab, tg, par, si, com, size, exclude=None) -> None:
    """The height split (:mod:`~.heights`, ``model.height_split`` the least height between
    two siblings) of a model whose hierarchy and sibling split are taken: judged on the hard
    labels ``lab`` (twins and sibling labels applied; ``-1``: left out) with the input tags
    ``tg``, the centres of mass ``com`` and the log diameters ``size``; sets ``hierarchy_``
    and ``height_splits_``. ``exclude``: nodes left out of the decision and the tree's counts
    (the soups)."""
    tagged = _tagged(model, lab, tg)
    model.hierarchy_, model.height_splits_ = split_heights(
        model.hierarchy_, lab, node_heights(com), size, tagged, par, si, root_weight=model.root_weight,
        exclude=exclude, tau=float(model.height_split))


def m_step_loss(f, centers, pt, nr_idx, sp, sw, dp, margin, dw, weights, cluster_w=None):
    """The M-step's loss (Eq. ``eqn:embedding``) on one batch: ``(loss, Ec, Es, Ed)`` with
    ``loss = wc·Ec + ws·Es + wd·Ed`` for ``weights = (wc, ws, wd)``.

    * Ec = Σ_i Σ_k p_ik ‖f_i − c_k‖₁ over the non-root rows ``nr_idx`` of ``f``, whose
      probabilities (root column dropped) are the rows of ``pt``; with ``cluster_w`` (one
      factor per cluster) the loss takes Σ_i Σ_k w_k p_ik ‖f_i − c_k‖₁ instead (the Ec
      returned stays unweighted);
    * Es = Σ w_ab ‖f_a − f_b‖₁ over the unique S pairs ``sp`` with multiplicities ``sw``;
    * Ed = Σ ω_ab max(0, σ_ab − ‖f_a − f_b‖₁) over the D pairs ``dp``, ``margin`` a number
      or one σ per pair, ``dw`` the pair weights ω (None: 1).

    Sums, as the paper writes them, not means: so at a node Ed's hinges (tens of D pairs)
    outweigh Ec's ``wc`` pull (session 27's ``ec_scale``)."""
    wc, ws, wd = weights
    dist = torch.cdist(f[nr_idx], centers, p=1)
    ec = (pt * dist).sum()
    ec_w = ec if cluster_w is None else (pt * cluster_w * dist).sum()
    es = ((f[sp[:, 0]] - f[sp[:, 1]]).abs().sum(1) * sw).sum() if len(sp) else f.sum() * 0
    if len(dp):
        dd = (f[dp[:, 0]] - f[dp[:, 1]]).abs().sum(1)
        hinge = torch.relu(margin - dd)
        ed = (hinge * dw).sum() if dw is not None else hinge.sum()
    else:
        ed = f.sum() * 0
    return wc * ec_w + ws * es + wd * ed, ec, es, ed


def m_loss_weights(how, weights, n_nodes, n_s, n_d):
    """The weights ``(wc, ws, wd)`` of :func:`m_step_loss` for ``PartAnalyzer.m_loss``:
    ``weights`` as they are (``"sum"``), or each divided by its term's count (``"mean"``:
    non-root nodes, sampled S pairs with their multiplicities, D pairs; a count of 0 as 1)."""
    if how == "sum":
        return tuple(weights)
    wc, ws, wd = weights
    return wc / max(n_nodes, 1), ws / max(n_s, 1), wd / max(n_d, 1)


def warmup(model, feats, tg, par, shape_local, shape_nodes, N, rng):
    """Beyond the paper: ``warmup_steps`` Adam steps on ``λs Es + λd Ed`` alone (cycling
    over shuffled mini-batches, ``m_steps`` steps per batch), before the initialisation.


    The E-step's temperature is fixed by λc in the embedding's L1 units, while a Glorot
    network's embeddings start a few units apart: the first E-steps would see all centres
    at nearly the same distance, p would be almost uniform, and the centres would drift to
    the weighted median of the largest clusters. Letting Ed first spread the embedding to
    its margin σd makes the tag-mean centres of Sec. 4.2 separate by about σd.
    """
    opt = torch.optim.Adam(model.embedding_.parameters(), lr=model.learning_rate)
    done, reached = 0, None  # Adam steps taken; the share of D within σd that stopped it
    while done < model.warmup_steps and reached is None:
        perm = rng.permutation(len(shape_nodes))
        for b0 in range(0, len(perm), model.batch_shapes):
            if done >= model.warmup_steps or reached is not None:
                break
            idx = np.concatenate([shape_nodes[s] for s in perm[b0:b0 + model.batch_shapes]])
            raw = model._rows(feats, idx)
            near_b = model._batch_near(perm[b0:b0 + model.batch_shapes], idx)
            sp, dp = model._batch_pairs(tg[idx], model._near_x(raw) if near_b is None else None,
                                       near_b, local_parent(par, idx, N), shape_local[idx], rng)
            xb = model._tensors(raw, inplace=True)
            (sp, sw), dp = _unique_pairs(sp), torch.from_numpy(dp)
            for _s in range(model.m_steps):
                if done >= model.warmup_steps:
                    break
                opt.zero_grad()
                f = model.embedding_(xb)
                loss = f.sum() * 0
                if len(sp):
                    loss = loss + model.lambda_s * ((f[sp[:, 0]] - f[sp[:, 1]]).abs().sum(1) * sw).sum()
                if len(dp):
                    dd = (f[dp[:, 0]] - f[dp[:, 1]]).abs().sum(1)
                    loss = loss + model.lambda_d * torch.relu(model.margin - dd).sum()
                    active = float((dd < model.margin).float().mean())
                    if active <= 0.05:  # the embedding has reached the margin's scale
                        reached = active
                        break
                loss.backward()
                opt.step()
                done += 1
    logger.info("warm-up: %d Adam steps%s", done, "" if reached is None else
                f" (stopped: {100 * reached:.1f}% of a batch's D pairs within σd)")
