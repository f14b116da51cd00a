"""Part-based analysis by generalized EM (Sec. 4, App. C): :class:`PartAnalyzer`.

The model jointly learns

* an embedding ``f`` of part features ``x`` (the tower network of App. A,
  :func:`partminer.analysis.embedding.part_embedding`),
* ``D`` cluster centres ``c_k`` in the embedding space,
* soft labels ``p_ijk`` of every scene-graph node,
* the parent-child matrix ``M`` (``M[u, v]``: for a part in cluster ``v``, the probability that
  its parent has label ``u``),

by minimising Eq. ``eq:EMobj``::

    E = λc Ec + λs Es + λd Ed + λm Em − H

with Ec (``eq:Ec``), Es (``eq:Es``), Ed (``eq:Ed``), Em (``eq:Em``) and the entropy ``H`` of p.

Label space. Every scene graph's root carries the special ``root`` label, fixed, never a cluster.
Internally labels are ``0 = root`` and ``k + 1 = cluster k`` (``L = D + 1``), so that ``M`` is an
``(L, L)`` matrix whose row 0 holds "parent is the whole object" and whose column 0 is unused
(the root has no parent).

E-step (Eq. ``eqn:clustering``, App. ``app:pupdate``). For one node with parent ``b`` and children
``C``, the part of the E-step objective ``λc Ec + λm Em − H`` that depends on its ``p`` is
``Σ_k p_k (λc d_k − λm Σ_{a∈C} Σ_l p_al ln M_kl − λm Σ_l p_bl ln M_lk) + Σ_k p_k ln p_k``, whose exact
minimiser over the simplex is the softmax of App. C. A node's update reads only its parent and
its children, so all nodes of one tree depth can be updated at once: updating depth 1, then 2,
... is *exactly* sequential coordinate descent in node (topological) order, vectorised
(``tests/test_em.py`` checks it against a per-node loop and a brute-force minimisation).

M-step (Eq. ``eqn:embedding``). Adam on θ and c with p, M fixed; M by the stochastic EM
update of the sufficient statistics (Eqs. ``eqn:updateM-minibatch``, ``eqn:updatecm_minibatch``,
η = 0.5) and ``M = normc(M̄) + ε``; the closed form ``eqn:optm`` at initialisation.

Mini-batches of 50 shapes; 20,000 S pairs per batch (same tag, or ``||x − x'||² ≤ δ``); D pairs
are all pairs of non-root nodes of one shape that are not in S. 30 epochs.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..config import INIT_CENTERS
from ..errors import ConfigError, NotFittedError, ValidationError
from .embedding import PART_TOWERS
from .alike import ALIKE_OVERLAP
from .estep import (  # noqa: F401  (re-exported: public kernels of this module)
    _depth_of, e_objective, e_step, e_step_naive, e_terms, edge_weight_arg, edge_weights,
    m_statistics, median_centers, normc, optimal_m, tree_levels,
)
from .fragments import (
    FRAGMENT_MIN_CHILDREN, FRAGMENT_MIN_OVERLAP, ROOT_SOUP_MIN_CHILDREN, fragment_nodes, fragment_proba,
    root_soup_leaves,
)
from .heights import HEIGHT_MIN_GAP, apply_height_splits, node_heights
from .hierarchy import MATCH_MIN_SHARE, MERGE_MIN_RATE, ROOT
from .inputs import check_part_inputs  # noqa: F401  (re-exported)
from .inputs import column_mean_std as _column_mean_std  # noqa: F401
from .inputs import subset_shapes as _subset
from .nesting import NEST_SHARE, label_tags, node_labels
from .pairs import (  # noqa: F401  (re-exported)
    NearRelation, _unique_pairs, d_pairs, lineage_pairs, near_pairs, projection_basis,
    sample_s_pairs, sibling_leaf_pairs,
)
from .persist import load_analyzer, save_analyzer
from .placement import TWIN_RATIO, apply_position_splits
from .siblings import SIBLING_MIN_RATE, apply_sibling_splits
from .siblings import feature_sizes as _size
from .training import fit_em, local_parent

logger = logging.getLogger(__name__)

FEATURE_GROUPS: tuple[str, ...] = tuple(PART_TOWERS)


def _com(features):
    """The centres of mass (App. A's ``com`` group) of a feature mapping, None without one."""
    return None if "com" not in features else np.asarray(features["com"])


# ============================================================================ the estimator
#: the least D of :func:`default_n_clusters` (session 9)
MIN_DEFAULT_CLUSTERS = 16


def default_n_clusters(n_tags: int, floor: int = MIN_DEFAULT_CLUSTERS) -> int:
    """Default D: ``max(2·|T| + 5, floor)`` (``floor`` 16 by default; ``PartAnalyzer``'s
    ``min_clusters``).

    Every tag needs a cluster; the rest are for parts artists never name and for parts that
    several tags share in part (the paper's "null clusters for outliers", Sec. 6). Empty clusters
    are pruned from the canonical hierarchy, so a generous D costs little. The floor is for
    categories with few tags but many parts: 2 tags give 9 clusters, fewer than the 13 parts of
    a synthetic guitar. Nine synthetic categories, three seeds: right parents 0.387 -> 0.479,
    node accuracy 0.420 -> 0.405, purity 0.555 -> 0.583 (docs/analysis.md).
    """
    return max(2 * int(n_tags) + 5, int(floor))


class PartAnalyzer:
    """Generalized EM for part labels, embedding, clusters and hierarchy (Sec. 4).

    Parameters
    ----------
    n_clusters : int, "auto" or None
        D. ``None``: :func:`default_n_clusters` (``max(2·|T| + 5, min_clusters)``). ``"auto"``:
        chosen by the held-out-objective criterion of :meth:`select_n_clusters` (beyond the
        paper, Sec. 7).
    min_clusters : int
        The floor of the default D rule (16).
    lambda_c, lambda_s, lambda_d, lambda_m : float
        Weights of Ec, Es, Ed, Em (Eq. ``eq:EMobj``): 0.1, 1, 1, 0.05.
    delta : float
        S contains pairs with ``||x − x'||² ≤ δ`` (0.1, the paper's "near-perfect repetitions":
        5% of a held-out tag's same-part pairs). 2.0 (19%) raised the NMI 0.391 -> 0.428 and
        lowered tag accuracy, labeling and right parents by about 0.02 each (session 26,
        docs/analysis.md); it also multiplies the near pairs (memory).
    margin : float
        σd, the L1 margin of Ed. The paper leaves it open. It sets the embedding's scale and so,
        against the fixed E-step temperature 1/λc, how sharp p is: 200 (``λc·σd = 20``) was the
        best of 40 / 200 / 400 on a synthetic car repository (docs/analysis.md).
    n_sweeps : int
        Coordinate-descent sweeps per E-step (5).
    eta : float
        Stochastic-EM step for M (0.5). ``eps``: ε added to M (1e-6).
    batch_shapes : int
        Shapes per mini-batch (50). ``n_pairs``: S pairs per batch (20,000).
    max_d_pairs : int
        Cap on the D pairs of a batch (subsampled uniformly beyond it; 0 = no cap).
    n_epochs : int
        Passes over the data (30).
    learning_rate : float
        Adam step for θ and c. ``m_steps``: Adam steps per mini-batch (the paper does not say;
        3: on 150 synthetic cars, 8 epochs, tag accuracy 1 step 0.589 / 0.540 (seeds 0 / 1),
        2: 0.548 / 0.516, 3: 0.613 / 0.645, 5: 0.621 / 0.565, 20: 0.476 at seed 0 — within
        noise from 1 to 5, worse at 20 (over-fitting), and 3 costs 40% less than 5).
    near_groups : tuple of str or None
        Feature groups compared by the ``||x − x'||² ≤ δ`` rule of S. Default: every group but
        the centre of mass, so that the "near-perfect repetitions" the rule is meant for (four
        copies of a wheel at four positions) are near; with the centre of mass included no two
        repeated parts of one shape are ever near, and Ed would push them apart. ``None``: all.
    tol : float
        Converged when the relative change of the per-epoch objective is below ``tol``;
        otherwise a :class:`~partminer.errors.ConvergenceWarning` at the end of ``fit``.
    center_learning_rate : float
        Adam step for the centres c (their own parameter group: the centres must follow the
        embedding as Ed spreads it; at the network's 1e-3 they lag and collapse together).
    warmup_steps : int
        Beyond the paper: at most this many Adam steps on ``λs Es + λd Ed`` alone before the
        initialisation of Sec. 4.2, stopping early once at most 5% of a batch's D pairs are
        closer than σd, so that the tag-mean centres start about σd apart (0 = the paper's
        init). 100 since session 8 (1500 before): with ``linear_skip`` f starts at σd's scale
        and the warm-up stops within 100 steps in 8 of 9 synthetic categories; in motorbike,
        where it ran on, it collapsed the tagged parts (docs/analysis.md, "The warm-up with the
        skip").
    init_centers : "kmeans", "kmeans++" or "normal"
        Untagged centres: k-means++ seeding on the parts' embeddings (``"kmeans++"``, beyond
        the paper), or normal samples with the embeddings' mean and spread (``"normal"``, Sec.
        4.2). Once the embedding has its margin's scale, a normal sample in 64 dimensions lies
        far from every part, no part picks it, and never-named parts stay in a tagged cluster
        (measured on the toy repositories of the tests: "normal" merges the spoiler into body,
        "kmeans++" finds it for every seed tried). ``"kmeans"`` (the default since session 17)
        refines the k-means++ seeds and the tag means by Lloyd's iterations before the
        nearest-centre assignment (:func:`~.training.lloyd_refine`). The EM keeps most of the
        partition it starts from, so a better start carries through: 27 fits (nine synthetic
        categories, seeds 0–2), node accuracy 0.601 -> 0.616, right parents 0.831 -> 0.840,
        tag accuracy 0.850 -> 0.844; car's right parents fall on few shapes (docs/analysis.md,
        "Centres refined by k-means").
    seed_power : float
        With ``"kmeans++"`` or ``"kmeans"``: a node is drawn as a centre with probability
        proportional to its L1 distance to the nearest centre to this power (1, the default; 2
        is the classic k-means++).
    seed_inner_share : float
        With ``"kmeans++"`` or ``"kmeans"``, beyond the paper: the share of the untagged centres
        drawn among the inner nodes (nodes with children) only (0, the default: among all
        nodes). Nine categories, three seeds (session 11): 0.3 gives node accuracy 0.580 ->
        0.594 but right parents 0.685 -> 0.673; with ``seed_power=2`` too, right parents 0.625
        (docs/analysis.md, "The conditional tree").
    tag_clamp : bool
        Beyond the paper (default False = the paper, whose clusters have "no explicit
        association with tags"): every tagged part's p is fixed to one-hot at its tag's cluster
        (tag t -> cluster t, the cluster its tag mean initialises) in every E-step, so the
        tagged parts anchor their clusters and Ec pulls them to their own centre. Measured on
        150 synthetic cars (docs/analysis.md).
    d_weight : "label", "all" or "tagged"
        Which D pairs Ed pushes apart in the M-step. ``"all"`` (the paper): every
        same-shape pair not in S, weight 1. ``"label"`` (default since session 4, beyond the
        paper): pair (a, b) weighted by ``1 − p_a · p_b``, the probability (under the current,
        fixed p) that the two nodes carry different labels, so Ed no longer pushes apart
        fragments or untagged copies of one part that Ec pulls together (on synthetic cars
        16–42% of the D pairs join two nodes of the same ground-truth part).
    s_balance : "pairs" or "tag"
        Same-tag S pairs drawn uniformly over pairs (``"pairs"``, default, the paper) or tag by
        tag (``"tag"``, beyond the paper; :func:`sample_s_pairs`).
    center_update : "adam", "median" or "median_batch"
        ``"adam"`` (the paper): the centres are Adam parameters of the M-step only.
        ``"median"`` (default, beyond the paper): in addition, after every epoch every centre is set to
        the per-dimension median of the embeddings of the nodes whose argmax label it is (the
        exact minimiser of Ec for hard p), so the centres cannot lag behind the embedding
        (tag accuracy on 150 synthetic cars, 8 epochs: 0.371 -> 0.556 at seed 0, 0.274 -> 0.411
        at seed 1; docs/analysis.md).
        ``"median_batch"``: the same after every mini-batch, on the batch's nodes.
    s_mix : "union" or "tagged"
        How the ``n_pairs`` S pairs are drawn (:func:`sample_s_pairs`): from the union of the
        same-tag and the near pairs (``"union"``, default), or ``n_pairs`` same-tag pairs plus
        at most ``n_pairs`` near pairs. Measured not better (docs/analysis.md).
    d_lineage : bool
        Beyond the paper (default False): (ancestor, descendant) pairs, which share geometry,
        are kept out of D. Measured not better.
    d_sibling_leaves : bool
        Whether D keeps pairs of two leaves with the same parent (True = the paper). Beyond
        the paper, False (default since session 6) keeps them out: most sibling leaves are
        fragments of one part (an exploded export: on the nine synthetic categories 54–91% of
        the sibling-leaf pairs share their ground-truth label, against 27–56% of all
        same-shape pairs; ``benchmarks/bench_d_pairs.py``), which Ed would push apart.
        Measured better on the nine categories at three seeds (docs/analysis.md).
    d_sampling : "nodes" or "pairs"
        How D is subsampled to ``max_d_pairs`` (:func:`d_pairs`): every same-shape pair
        equally likely (``"pairs"``, the paper's sum over D, so a shape weighs with the square
        of its node count: the largest shape of a 50-car batch takes half of D), or shapes in
        proportion to their node count (``"nodes"``, default since session 4: every node in as
        many pairs, whatever the size of its shape).
    d_margin : "fixed" or "scaled"
        Ed's margin: σd for every pair (``"fixed"``, the paper), or σd·min(1, ||x−x'|| / the
        median of the batch's D pairs) so that similar parts are pushed apart less. Measured
        not better.
    merge_tagged : bool
        Beyond the paper (default True; False = the paper's one-to-one naming): after the linear
        assignment of tags to clusters, an unmatched cluster with ≥ 2 input-tagged parts, at
        least half of them one matched tag, joins that tag's label
        (:func:`~partminer.analysis.hierarchy.build_hierarchy`). A part the clustering split
        in two (front and rear wheels) is then labeled as one. Node accuracy over the nine
        synthetic categories: 0.270 -> 0.324 (docs/analysis.md).
    merge_min_rate : float or None
        Beyond the paper (default 0.2 since session 18; None = no check): a cluster joins tag
        t's label only if its share of t-tagged nodes is at least this times the share in the
        cluster matched to t. A cluster of another part with a few wrong names (bus body groups
        and panels named ``wheel``) stays a label of its own. Taken again on the same fits,
        45 fits (nine categories, five restarts): right parents 0.803 -> 0.829, purity 0.720
        -> 0.743, labeling 0.840 -> 0.824; the 27 cells of the sweeps: right parents 0.848 ->
        0.857, labeling 0.809 -> 0.786 (docs/analysis.md, "A tag's rare strays kept apart").
    match_min_share : float or None
        Beyond the paper (default 0.25 since session 23; None = the paper): a tag is not
        matched to a cluster whose input tags show (95% upper bound) that it is less than this
        share of them, so that a tag whose own clusters went to other tags does not name a
        free cluster of another part that holds one or two of its wrong tags (a cluster of
        3,261 motorbike wheels was named ``seat`` for 3 of its 104 tags;
        :func:`~partminer.analysis.hierarchy.assign_tags`). Such a cluster then joins its own
        tag's label under ``merge_tagged``. Taken again on 90 fits (nine categories): right
        parents level in every fit, node accuracy 0.609 -> 0.616 on the 36 restarts (docs/
        analysis.md, "What session 23 measured").
    embedding_norm : float or None
        Beyond the paper (default None = the paper's plain last layer): every f(x) is scaled to
        this Euclidean norm, so Ed can no longer satisfy its margin by inflating the embedding.
        On synthetic cars 50 lifts the labeling; over the nine categories the NN tag accuracy
        gains a little and the node accuracy does not (docs/analysis.md), so it stays off.
    linear_skip : float or None
        Beyond the paper (default 1.0 since session 7; None = the paper's network): f(x) is
        the network's output plus a linear map of x that starts as a random projection of the
        raw x, scaled so that the median L1 distance between random nodes is
        ``linear_skip``·σd (:func:`~partminer.analysis.training.init_linear_skip`). The
        towers then learn a correction of x's own metric instead of a metric from scratch,
        which Ed otherwise spreads evenly at the margin. Nine categories, three seeds: f(x)
        1-NN 0.798 -> 0.823, labeling 0.712 -> 0.753, right parents 0.240 -> 0.287
        (docs/analysis.md, "A linear skip").
    skip_trainable : bool
        With ``linear_skip``: the projection is trained with the network from that start
        (True, the default) or stays fixed (False; measured worse on the parents).
    skip_init : str
        With ``linear_skip``: the start of that map, ``"gaussian"`` (a random projection,
        the default) or ``"pca"`` (x's 64 top principal directions, the linear map that keeps
        the most of x's distances, stored times sqrt(S)); measured not better over nine
        categories (docs/analysis.md, "The start of the skip").
    standardize : bool
        Beyond the paper (default True): the network sees every input feature standardised
        (per dimension, by the mean and standard deviation of the training nodes, stored with
        the model); the δ rule of S still compares the raw x. The groups of App. A have very
        different scales (HOG cells ~0.1, the voxel area ~1e-3), and unscaled the towers of the
        small ones barely move. Tag accuracy on 150 synthetic cars, 8 epochs: 0.556 -> 0.621
        (seed 0), 0.411 -> 0.565 (seed 1) (docs/analysis.md).
    input_clip : float or None
        Beyond the paper (session 22, default None = off): with ``standardize``, clip every
        standardised input to [-input_clip, input_clip], so that a few far-out parts (wheels
        3.5 standard deviations wide) do not get embeddings far from the rest of their part
        (docs/analysis.md, "What session 22 measured").
    ec_scale : float
        Beyond the paper (session 27, default 1 = the paper): Ec enters the M-step's loss with
        weight ``ec_scale·λc``; the E-step keeps λc as its temperature. The losses are sums,
        so at a node Ec's pull (at most λc per dimension) is 7–70 times weaker than Ed's
        hinges and 20–1,350 times weaker than Es (``benchmarks/bench_term_balance.py``). 10
        raised the NMI 0.391 -> 0.425 (three seeds) and lowered right parents 0.921 -> 0.901
        and labeling 0.789 -> 0.777 on the 27 cells; not the default (docs/analysis.md,
        "What session 27 measured").
    ec_free_scale : float or None
        Beyond the paper (session 27, default None = 1): Ec's M-step weight at the clusters
        that no tag started (the (T+1)-th onward; Sec. 4.2) is multiplied by this, on top of
        ``ec_scale``, so that the untagged parts are pulled to the discovered clusters while
        the tags' clusters are weighed as before. 10 lowered right parents 0.921 -> 0.898
        and labeling 0.789 -> 0.769 on the 27 cells (the NMI at seed 0: 0.384 -> 0.404);
        not the default (docs/analysis.md, "What session 27 measured").
    m_loss : "sum" or "mean"
        Beyond the paper (session 27): the M-step's Ec, Es and Ed as the sums of Eq.
        ``eqn:embedding`` (``"sum"``, default) or each divided by its count (non-root nodes,
        sampled S pairs, D pairs; ``"mean"``), so that λc, λs, λd weigh the terms' averages,
        as a framework's mean-reduced losses would. Adam is blind to a common factor, so only
        the ratios matter: at 50 shapes "mean" weighs Ec about 10 times more against Es
        than "sum" does.
    root_weight : float
        The weight of "parent = whole object" evidence when the canonical hierarchy is taken
        from M (:func:`~partminer.analysis.hierarchy.hierarchy_parent_from_m`; default 1 = the
        paper): flat exports put parts directly under the root, which every hierarchy
        explains. With the ground-truth labels of 150 synthetic cars, 0.1 raises right parents
        from 0.708 to 0.958, but with learned labels it lets clusters of group nodes take the
        root's place: on 500 cars / chairs / tables / airplanes (session 4) right parents at
        1.0 vs 0.1 are 0.417 / 0.182 / 0.143 / 0.100 vs 0.375 / 0.000 / 0.143 / 0.100, so the
        default went back to the paper's 1 (docs/analysis.md).
    hierarchy_rule : "conditional" or "paper"
        How the canonical tree is taken after the fit. ``"paper"``: the directed MST of
        ``−ln M`` (Sec. 4.3). ``"conditional"`` (beyond the paper; default since session 11):
        from the final hard labels, an edge ``u -> v`` weighs the share of ``v`` parts hanging
        from a ``u`` among the shapes that have a ``u``, so flat exports no longer count
        against a part's true parent; a label whose children are mostly one label is not that
        label's parent (:func:`~partminer.analysis.hierarchy.hierarchy_parent_conditional`).
        Nine synthetic categories, 500 shapes: right parents with the ground-truth labels
        0.80 -> 0.98; with the learned labels (three seeds) 0.653 -> 0.673 (docs/analysis.md,
        "The conditional tree").
    nest_share : float or None
        Beyond the paper (default 0.25 since session 12; with ``hierarchy_rule="conditional"``
        only: the paper's tree comes from M, which has no row for a split label, so there it
        has no effect): a label whose nodes hold a node of the same label in at least this
        share of the shapes that have it (and in at least 3 shapes) gets an outer label,
        taken by every node of the label that holds one of its own; the tree is then taken
        over both (:mod:`~partminer.analysis.nesting`). A tag's name goes to the outer label,
        the whole part, and the inner one becomes ``<tag>_part`` (an untagged ``cluster_N``
        gets ``cluster_N_group``); both stand for the tag (:meth:`label_tags`). A chair's seat
        groups and seat surfaces, both tagged `seat` and near in f, become ``seat`` ->
        ``seat_part``. Nine categories, three seeds: right parents 0.685 ->
        0.788, node accuracy 0.580 -> 0.587 (docs/analysis.md, "Labels nested in
        themselves"). None or 0: off (the paper).
    alike_overlap : float or None
        Beyond the paper (with ``hierarchy_rule="conditional"`` only): after the nest split,
        two *group* labels (at least one child per node) whose children's labels overlap at
        least this much (``sum_v min(P(v | u), P(v | w))``) and that share a shape in at most
        5% of the shapes of the rarer one are one part: the one not named after a tag is
        folded into the other and the tree is taken again
        (:mod:`~partminer.analysis.alike`). A guitar's body groups, split between `body` and
        the outer label of a body-shell cluster, become one `body` (docs/analysis.md,
        "Group labels of one role"). ``folded_labels_`` records what was folded. None or 0:
        off.
    position_split : float or None
        Beyond the paper (default 0.25 since session 16; with ``hierarchy_rule=
        "conditional"`` and a ``com`` feature group only): after the fold, a label that stands
        for a tag is split in two by its nodes' centres of mass (2-means) when one group holds
        its tags and the other, at least a tenth of its nodes, has at most this times the
        first group's tag rate (and a binomial probability of so few tags below 1e-3). The
        other group becomes ``<name>_twin`` and the tree is taken again
        (:mod:`~partminer.analysis.placement`). A car's headlights and the taillights that
        look like them, which no one tags, become ``headlight`` and ``headlight_twin``.
        ``position_splits_`` records the splits; a node takes a twin by the nearer of the two
        groups' centres. None or 0: off.
    sibling_split : float or None
        Beyond the paper (default 0.9 since session 24; with ``hierarchy_rule="conditional"``
        and a ``diameter`` feature group only): after the position split, a label is split in
        two by its nodes' log diameters (2-means) when at least this share of its sibling pairs
        (two nodes of the label with one parent; at least 20 pairs) have one node on each side
        and each side holds at least a tenth of its nodes. The side with the lower tag rate
        becomes ``<name>_large`` or ``<name>_small`` and the tree is taken again
        (:mod:`~partminer.analysis.siblings`): a guitar's headstock and neck shaft, one
        cluster, become ``neck_part`` and ``neck_part_large``. ``sibling_splits_`` records the
        splits; a node takes a side by its diameter, a fragment its container's. None or 0: off.
    height_split : float or None
        Beyond the paper (default 0.02 since session 25; with ``hierarchy_rule="conditional"``
        and ``com`` and ``diameter`` feature groups only): after the sibling split, a label is
        split by which of two siblings sits lower. Every parent with exactly two children of
        the label gives a pair; they are apart when the higher sits more than this above the
        lower (the whole shape's frame, diameter 1) and their diameters differ (copies of one
        part are the same size). When at least 0.9 of at least 20 such
        parents are apart, the lower (or the higher) children of those parents become
        ``<name>_lower`` (``<name>_upper``) and the tree is taken again
        (:mod:`~partminer.analysis.heights`): a chair's seat surface and the frame under it,
        one cluster, become ``seat_part`` and ``seat_part_lower``. ``height_splits_`` records
        the splits. None or 0: off.
    edge_weight : str
        Beyond the paper: the weight of a parent-child edge in Em and in M's statistics
        (:func:`~partminer.analysis.estep.edge_weights`). ``"one"`` (default) is the paper;
        ``"inverse_children"`` counts an edge ``1 / (children of the parent)``, so that an
        exploded part is one inner node's evidence, not hundreds of edges. Nine categories,
        three seeds (session 10, before ``fragments``): right parents 0.479 -> 0.478, node
        accuracy 0.405 -> 0.402, so the paper's weights stay (docs/analysis.md).
    fragments : str
        Beyond the paper (default ``"inherit"`` since session 10): the leaf children of an
        exploded part (a non-root node with ``fragment_min_children`` or more children, all
        leaves; :mod:`~partminer.analysis.fragments`) are left out of the EM and each takes,
        after the fit, its container's label or, when that label has children in the canonical
        hierarchy, the nearest centre among the label and its children. These fragments are
        45-76% of the nodes of the synthetic repositories. Nine categories, three seeds (with
        the merge guard in both rows): right parents 0.497 -> 0.653, node accuracy 0.398 ->
        0.577, labeling 0.777 -> 0.810 (docs/analysis.md, "Exploded parts"). ``"fit"`` puts
        every node in the EM (the paper).
    fragment_min_children : int
        The smallest number of leaf children that makes a node an exploded part (default 8).
    fragment_min_overlap : float or None
        Beyond the paper: a node with enough leaf children is an exploded part only if its
        children's occupied voxels overlap, the sum of their ``area`` features being at least
        this many times its own (:func:`~partminer.analysis.fragments.voxel_overlap`); a bus
        body holding its shell, windows and doors side by side sums to about 1.3 and stays a
        group of parts. Default 1.5 (1.35 in session 19). None: the count alone decides (until
        session 19).
    root_soup : "tree", "keep" or "inherit"
        Beyond the paper: what becomes of the leaves of a *soup under the root* (a root with
        at least ``root_soup_min_children`` leaf children: a polygon soup exported flat, one
        node per patch; 2-4% of the synthetic shapes, 10-25% of their nodes). ``"tree"``
        (default since session 13): fitted and labeled like any node, but left out of the
        counts of the conditional tree, the nest split and the fold, where a rim's patches
        under the root would count as rims without a wheel. ``"keep"``: counted (until
        session 13). ``"inherit"``: also left out of the EM, as fragments that take the
        nearest centre among all labeled clusters (with ``fragments="inherit"``; measured
        worse: docs/analysis.md, "Soups under the root").
    root_soup_min_children : int
        The smallest number of leaf children that makes a root hold a soup (default 100).
    n_threads : int or None
        ``torch.set_num_threads`` and numpy's BLAS threads (threadpoolctl) during fit (default 1: fastest on a shared 2-core machine;
        None: leave torch's setting).
    random_state : int or None
    callback : callable(epoch, record) or None
        Called after every epoch with the ``history_`` record (the CLI prints losses with it).
    """

    def __init__(
        self,
        n_clusters: int | str | None = None,
        *,
        min_clusters: int = MIN_DEFAULT_CLUSTERS,
        lambda_c: float = 0.1,
        lambda_s: float = 1.0,
        lambda_d: float = 1.0,
        lambda_m: float = 0.05,
        delta: float = 0.1,
        margin: float = 200.0,
        n_sweeps: int = 5,
        eta: float = 0.5,
        eps: float = 1e-6,
        batch_shapes: int = 50,
        n_pairs: int = 20_000,
        max_d_pairs: int = 50_000,
        n_epochs: int = 30,
        learning_rate: float = 1e-3,
        center_learning_rate: float = 0.2,
        m_steps: int = 3,
        warmup_steps: int = 100,
        init_centers: str = "kmeans",
        seed_power: float = 1.0,
        seed_inner_share: float = 0.0,
        near_groups: Sequence[str] | None = ("lfd", "pca", "diameter", "area"),
        tag_clamp: bool = False,
        d_weight: str = "label",
        center_update: str = "median",
        s_balance: str = "pairs",
        s_mix: str = "union",
        d_lineage: bool = False,
        d_sibling_leaves: bool = False,
        d_sampling: str = "nodes",
        d_margin: str = "fixed",
        merge_tagged: bool = True,
        merge_min_rate: float | None = MERGE_MIN_RATE,
        match_min_share: float | None = MATCH_MIN_SHARE,
        embedding_norm: float | None = None,
        linear_skip: float | None = 1.0,
        skip_trainable: bool = True,
        skip_init: str = "gaussian",
        standardize: bool = True,
        input_clip: float | None = None,
        ec_scale: float = 1.0,
        m_loss: str = "sum",
        ec_free_scale: float | None = None,
        root_weight: float = 1.0,
        hierarchy_rule: str = "conditional",
        nest_share: float | None = NEST_SHARE,
        alike_overlap: float | None = ALIKE_OVERLAP,
        position_split: float | None = TWIN_RATIO,
        sibling_split: float | None = SIBLING_MIN_RATE,
        height_split: float | None = HEIGHT_MIN_GAP,
        edge_weight: str = "one",
        fragments: str = "inherit",
        fragment_min_children: int = FRAGMENT_MIN_CHILDREN,
        fragment_min_overlap: float | None = FRAGMENT_MIN_OVERLAP,
        root_soup: str = "tree",
        root_soup_min_children: int = ROOT_SOUP_MIN_CHILDREN,
        tol: float = 1e-2,
        n_threads: int | None = 1,
        random_state: int | None = 0,
        callback: Callable[[int, dict], None] | None = None,
    ):
        self.n_clusters = n_clusters
        self.min_clusters = min_clusters
        self.lambda_c = lambda_c
        self.lambda_s = lambda_s
        self.lambda_d = lambda_d
        self.lambda_m = lambda_m
        self.delta = delta
        self.margin = margin
        self.n_sweeps = n_sweeps
        self.eta = eta
        self.eps = eps
        self.batch_shapes = batch_shapes
        self.n_pairs = n_pairs
        self.max_d_pairs = max_d_pairs
        self.n_epochs = n_epochs
        self.learning_rate = learning_rate
        self.m_steps = m_steps
        self.center_learning_rate = center_learning_rate
        self.warmup_steps = warmup_steps
        self.init_centers = init_centers
        self.seed_power = seed_power
        self.seed_inner_share = seed_inner_share
        self.near_groups = None if near_groups is None else tuple(near_groups)
        self.tag_clamp = tag_clamp
        self.d_weight = d_weight
        self.center_update = center_update
        self.s_balance = s_balance
        self.s_mix = s_mix
        self.d_lineage = d_lineage
        self.d_sibling_leaves = d_sibling_leaves
        self.d_sampling = d_sampling
        self.d_margin = d_margin
        self.merge_tagged = merge_tagged
        self.merge_min_rate = merge_min_rate
        self.match_min_share = match_min_share
        self.embedding_norm = embedding_norm
        self.linear_skip = linear_skip
        self.skip_trainable = skip_trainable
        self.skip_init = skip_init
        self.standardize = standardize
        self.input_clip = input_clip
        self.ec_scale = ec_scale
        self.m_loss = m_loss
        self.ec_free_scale = ec_free_scale
        self.root_weight = root_weight
        self.edge_weight = edge_weight
        self.hierarchy_rule = hierarchy_rule
        self.nest_share = nest_share
        self.alike_overlap = alike_overlap
        self.position_split = position_split
        self.sibling_split = sibling_split
        self.height_split = height_split
        self.fragments = fragments
        self.fragment_min_children = fragment_min_children
        self.fragment_min_overlap = fragment_min_overlap
        self.root_soup = root_soup
        self.root_soup_min_children = root_soup_min_children
        self.tol = tol
        self.n_threads = n_threads
        self.random_state = random_state
        self.callback = callback

    #: fit-time state of the δ rule (the projection basis, the cached near pairs), set by
    #: :func:`~.training.fit_em` and cleared when it ends; None outside a fit
    _basis = None
    _near = None

    _PARAMS = (
        "n_clusters", "min_clusters", "lambda_c", "lambda_s", "lambda_d", "lambda_m", "delta", "margin",
        "n_sweeps", "eta", "eps", "batch_shapes", "n_pairs", "max_d_pairs", "n_epochs",
        "learning_rate", "center_learning_rate", "m_steps", "warmup_steps", "init_centers",
        "near_groups", "seed_power", "seed_inner_share", "tag_clamp", "d_weight", "center_update", "s_balance", "s_mix", "d_lineage",
        "d_sibling_leaves", "d_sampling", "d_margin", "merge_tagged", "merge_min_rate", "match_min_share", "embedding_norm",
        "linear_skip", "skip_trainable", "skip_init", "standardize", "input_clip", "ec_scale", "m_loss", "ec_free_scale", "root_weight", "hierarchy_rule", "nest_share",
        "alike_overlap", "position_split", "sibling_split", "height_split", "edge_weight",
        "fragments", "fragment_min_children", "fragment_min_overlap", "root_soup", "root_soup_min_children",
        "tol", "n_threads", "random_state",
    )

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self._PARAMS}

    def set_params(self, **params) -> PartAnalyzer:
        for k, v in params.items():
            if k not in self._PARAMS and k != "callback":
                raise ConfigError(f"PartAnalyzer has no hyperparameter {k!r}")
            setattr(self, k, v)
        return self

    def __repr__(self) -> str:
        return f"PartAnalyzer(n_clusters={self.n_clusters!r}, n_epochs={self.n_epochs})"

    # ------------------------------------------------------------------ checks
    def _check_params(self):
        if not (isinstance(self.root_weight, (int, float)) and 0 < self.root_weight <= 1):
            raise ConfigError(f"root_weight must be in (0, 1], got {self.root_weight!r}")
        for k in ("lambda_c", "lambda_s", "lambda_d", "lambda_m", "delta", "margin", "eps", "ec_scale"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and v >= 0 and math.isfinite(v)):
                raise ConfigError(f"{k} must be a finite number >= 0, got {v!r}")
        for k in ("n_sweeps", "batch_shapes", "n_epochs", "m_steps", "min_clusters"):
            v = getattr(self, k)
            if not (isinstance(v, (int, np.integer)) and v >= 1):
                raise ConfigError(f"{k} must be an integer >= 1, got {v!r}")
        if not (0 < self.eta <= 1):
            raise ConfigError(f"eta must be in (0, 1], got {self.eta}")
        if not (self.learning_rate > 0):
            raise ConfigError(f"learning_rate must be > 0, got {self.learning_rate}")
        if not (isinstance(self.seed_power, (int, float)) and self.seed_power > 0):
            raise ConfigError(f"seed_power must be a number > 0, got {self.seed_power!r}")
        if not (isinstance(self.seed_inner_share, (int, float)) and 0 <= self.seed_inner_share <= 1):
            raise ConfigError(f"seed_inner_share must be in [0, 1], got {self.seed_inner_share!r}")
        if self.init_centers not in INIT_CENTERS:
            raise ConfigError(f"init_centers must be 'normal', 'kmeans++' or 'kmeans', got {self.init_centers!r}")
        if self.center_update not in ("adam", "median", "median_batch"):
            raise ConfigError(f"center_update must be 'adam', 'median' or 'median_batch', "
                              f"got {self.center_update!r}")
        for k in ("input_clip", "embedding_norm", "ec_free_scale"):
            v = getattr(self, k)
            if v is not None and not (isinstance(v, (int, float)) and v > 0):
                raise ConfigError(f"{k} must be None or > 0, got {v!r}")
        if self.linear_skip is not None and not (isinstance(self.linear_skip, (int, float))
                                                 and not isinstance(self.linear_skip, bool)
                                                 and self.linear_skip > 0):
            raise ConfigError(f"linear_skip must be None or > 0, got {self.linear_skip!r}")
        if self.m_loss not in ("sum", "mean"):
            raise ConfigError(f"m_loss must be 'sum' or 'mean', got {self.m_loss!r}")
        if self.skip_init not in ("pca", "gaussian"):
            raise ConfigError(f"skip_init must be 'pca' or 'gaussian', got {self.skip_init!r}")
        if self.fragments not in ("fit", "inherit"):
            raise ConfigError(f"fragments must be 'fit' or 'inherit', got {self.fragments!r}")
        if not (isinstance(self.fragment_min_children, (int, np.integer))
                and self.fragment_min_children >= 2):
            raise ConfigError(f"fragment_min_children must be an integer >= 2, "
                              f"got {self.fragment_min_children!r}")
        fo = self.fragment_min_overlap
        if fo is not None and (isinstance(fo, bool) or not isinstance(fo, (int, float, np.number))
                               or not np.isfinite(fo) or fo < 1):
            raise ConfigError(f"fragment_min_overlap must be None or a number >= 1, got {fo!r}")
        if self.root_soup not in ("tree", "keep", "inherit"):
            raise ConfigError(f"root_soup must be 'tree', 'keep' or 'inherit', got {self.root_soup!r}")
        rm = self.root_soup_min_children
        if not (isinstance(rm, (int, np.integer)) and rm >= 2):
            raise ConfigError(f"root_soup_min_children must be an integer >= 2, got {rm!r}")
        if self.hierarchy_rule not in ("paper", "conditional"):
            raise ConfigError(f"hierarchy_rule must be 'paper' or 'conditional', "
                              f"got {self.hierarchy_rule!r}")
        for name in ("nest_share", "alike_overlap", "merge_min_rate", "match_min_share", "position_split",
                     "sibling_split", "height_split"):
            v = getattr(self, name)  # the post-fit rules' shares
            if not (v is None or (isinstance(v, (int, float, np.floating)) and 0 <= v <= 1)):
                raise ConfigError(f"{name} must be None or a number in [0, 1], got {v!r}")
        if self.edge_weight not in ("one", "inverse_children"):
            raise ConfigError(f"edge_weight must be 'one' or 'inverse_children', "
                              f"got {self.edge_weight!r}")
        if self.d_margin not in ("fixed", "scaled"):
            raise ConfigError(f"d_margin must be 'fixed' or 'scaled', got {self.d_margin!r}")
        if self.d_sampling not in ("pairs", "nodes"):
            raise ConfigError(f"d_sampling must be 'pairs' or 'nodes', got {self.d_sampling!r}")
        if self.s_mix not in ("union", "tagged"):
            raise ConfigError(f"s_mix must be 'union' or 'tagged', got {self.s_mix!r}")
        if self.s_balance not in ("pairs", "tag"):
            raise ConfigError(f"s_balance must be 'pairs' or 'tag', got {self.s_balance!r}")
        if self.d_weight not in ("all", "label", "tagged"):
            raise ConfigError(f"d_weight must be 'all', 'label' or 'tagged', got {self.d_weight!r}")
        if not (isinstance(self.warmup_steps, (int, np.integer)) and self.warmup_steps >= 0):
            raise ConfigError(f"warmup_steps must be an integer >= 0, got {self.warmup_steps!r}")
        nc = self.n_clusters
        if not (nc is None or nc == "auto" or (isinstance(nc, (int, np.integer)) and nc >= 1)):
            raise ConfigError(f"n_clusters must be None, 'auto' or an integer >= 1, got {nc!r}")

    def _check_fitted(self):
        if not hasattr(self, "cluster_centers_"):
            raise NotFittedError("PartAnalyzer is not fitted: call fit() or PartAnalyzer.load()")

    # ------------------------------------------------------------------ helpers
    def _tensors(self, feats, idx=None, inplace=False):
        """Network inputs of rows ``idx`` (all rows when None; standardised when
        ``standardize``). ``inplace``: ``feats`` is a gathered copy (:meth:`_rows`) that may be
        standardised in place (the same float32 values, without two temporaries per group)."""
        rows = feats if idx is None else self._rows(feats, idx)
        mean = getattr(self, "input_mean_", None)
        if not mean:
            return {k: torch.from_numpy(np.ascontiguousarray(rows[k])) for k in self.feature_groups_}
        sc = self.input_scale_
        clip = getattr(self, "input_clip", None)
        clip = None if clip is None else np.float32(clip)
        if inplace or idx is not None:
            out = {}
            for k in self.feature_groups_:
                r = rows[k]
                if r.dtype != np.float32 or not r.flags.writeable or not r.flags.c_contiguous:
                    r = np.array(r, dtype=np.float32, order="C")  # a copy
                np.subtract(r, mean[k], out=r)
                np.divide(r, sc[k], out=r)
                if clip is not None:
                    np.clip(r, -clip, clip, out=r)
                out[k] = torch.from_numpy(r)
            return out
        if clip is None:
            return {k: torch.from_numpy((rows[k] - mean[k]) / sc[k]) for k in self.feature_groups_}
        return {k: torch.from_numpy(np.clip((rows[k] - mean[k]) / sc[k], -clip, clip))
                for k in self.feature_groups_}

    @staticmethod
    def _rows(feats, idx):
        """Rows ``idx`` of every feature group (one gather per batch, shared by the network
        inputs and the δ rule)."""
        return {k: v[idx] for k, v in feats.items()}

    def _fit_input_scaling(self, feats):
        """Per-dimension mean and scale of every group (``standardize``; scale 1 for constant
        dimensions)."""
        self.input_mean_, self.input_scale_ = {}, {}
        if not self.standardize:
            return
        for k in self.feature_groups_:
            mu, sd = _column_mean_std(feats[k])
            self.input_mean_[k] = mu.astype(np.float32)
            self.input_scale_[k] = np.where(sd > 1e-8, sd, 1.0).astype(np.float32)

    def _embed(self, feats, idx=None, chunk=65536):
        n = len(next(iter(feats.values())))
        idx = np.arange(n) if idx is None else idx
        out = []
        with torch.no_grad():
            for s in range(0, len(idx), chunk):
                out.append(self.embedding_(self._tensors(feats, idx[s:s + chunk])))
        return torch.cat(out) if out else torch.zeros((0, self.embedding_.out_dim))

    def _near_group_names(self):
        groups = [k for k in self.feature_groups_ if self.near_groups is None or k in self.near_groups]
        return groups or list(self.feature_groups_)

    def _near_x(self, feats, idx=None):
        """The raw x compared by the δ rule of S, for rows ``idx`` (all by default; the fit
        takes it batch by batch, never for all N nodes at once: 1 GB at 2,000 cars)."""
        groups = self._near_group_names()
        if idx is None:
            return np.concatenate([feats[k] for k in groups], 1)
        return np.concatenate([feats[k][idx] for k in groups], 1)

    def _batch_near(self, shapes, idx):
        """The batch's near pairs from the fit's cache, or None (no cache: found per batch)."""
        return None if self._near is None else self._near.restrict(shapes, idx)

    def _batch_pairs(self, tg, nx, near, lpar, shape, rng):
        """S and D pairs of one mini-batch (batch-local node indices): ``n_pairs`` S pairs
        (same tag, or the δ rule: ``near`` when the fit caches it, else found from the raw
        δ-rule features ``nx``), and D, the same-shape pairs not in S (without the
        (ancestor, descendant) pairs when ``d_lineage``, without pairs of sibling leaves
        unless ``d_sibling_leaves``)."""
        excl = lpar < 0
        s_pairs, near_rel = sample_s_pairs(
            tg, nx, self.n_pairs, self.delta, rng, exclude=excl, basis=self._basis,
            balance=self.s_balance, mix=self.s_mix, near=near)
        if self.d_lineage:
            near_rel = np.concatenate([near_rel, lineage_pairs(lpar)])
        dp = d_pairs(shape, tg, near_rel, excl, self.max_d_pairs, rng, sampling=self.d_sampling)
        if not self.d_sibling_leaves and len(dp):
            dp = dp[~sibling_leaf_pairs(dp, lpar)]
        return s_pairs, dp

    def _dist(self, fx, centers):
        """(n, L) L1 distances, column 0 (root) = 0 (ignored by the E-step)."""
        d = torch.cdist(fx, centers, p=1)
        return np.concatenate([np.zeros((len(d), 1)), d.numpy().astype(np.float64)], 1)

    # ------------------------------------------------------------------ fit
    def fit(self, features, shape_index, parent, tags=None, tag_names: Sequence[str] | None = None,
            category: str | None = None) -> PartAnalyzer:
        """Run the generalized EM on one category's nodes.

        Parameters
        ----------
        features : mapping str -> (N, d) float32
            Part features per group (App. A); the groups of Table ``tab:network_param`` that
            are present are used (unknown groups get no tower and are an error).
        shape_index : (N,) int
        parent : (N,) int
            Global parent index, ``-1`` for each shape's root.
        tags : (N,) int, optional
            Input tag index, ``-1`` untagged.
        tag_names : sequence of str, optional
            Names of the tag indices (default ``tag_0``, ...).
        category : str, optional

        Returns
        -------
        self
        """
        self._check_params()
        feats, si, par, tg, depth = check_part_inputs(features, shape_index, parent, tags)
        unknown = sorted(set(feats) - set(PART_TOWERS))
        if unknown:
            raise ValidationError("part data", [f"unknown feature groups {unknown}; "
                                                f"expected some of {list(PART_TOWERS)}"])
        n_tags = int(tg.max()) + 1 if (tg >= 0).any() else 0
        if tag_names is None:
            tag_names = [f"tag_{i}" for i in range(n_tags)]
        tag_names = [str(t) for t in tag_names]
        if len(tag_names) < n_tags:
            raise ValidationError("part data", [f"tag index {n_tags - 1} but only {len(tag_names)} tag names"])
        frag = self._fragments(par, feats)
        keep = np.flatnonzero(~frag)
        fit_arrays = (feats, si, par, tg) if not frag.any() else _subset(feats, si, par, tg, keep)
        if self.n_clusters == "auto":
            d = self.select_n_clusters(*fit_arrays, tag_names)["n_clusters"]
        elif self.n_clusters is None:
            d = default_n_clusters(len(tag_names), self.min_clusters)
        else:
            d = int(self.n_clusters)
        d = max(1, min(d, int((fit_arrays[2] >= 0).sum())))
        from contextlib import nullcontext

        from threadpoolctl import threadpool_limits

        old_threads = torch.get_num_threads()
        if self.n_threads:
            torch.set_num_threads(int(self.n_threads))
        # numpy's BLAS too: its idle threads spin against the other processes of a busy machine
        # (a 985-wide SVD went from 1.4 s to 9.3 s with two other jobs running)
        blas = threadpool_limits(int(self.n_threads)) if self.n_threads else nullcontext()
        try:
            with blas:
                fit_em(self, *fit_arrays, depth[keep], tag_names, d, category)
                del fit_arrays  # the kept rows' copy (at 2,000 cars ~0.4 GB), before labeling
                if frag.any():
                    self._label_fragments(feats, par, keep, frag)
                self.n_fragments_ = int(frag.sum())
        finally:
            if self.n_threads:
                torch.set_num_threads(old_threads)
        return self

    # ------------------------------------------------------------------ inference
    def _fragments(self, par, features=None) -> np.ndarray:
        """(N,) bool: the nodes left out of the EM (``fragments="inherit"``), else all False.
        ``features``: the part features; their ``area`` decides ``fragment_min_overlap``'s
        test (without it the count alone decides)."""
        if self.fragments != "inherit":
            return np.zeros(len(par), bool)
        soup = getattr(self, "root_soup", "keep") == "inherit"
        mo = getattr(self, "fragment_min_overlap", None)  # absent from models pickled before session 19
        area = None if features is None or mo is None else features.get("area")
        return fragment_nodes(par, self.fragment_min_children,
                              self.root_soup_min_children if soup else None, area, mo)

    def _tree_excluded(self, par) -> np.ndarray | None:
        """(N,) bool: the nodes left out of the tree's counts (``root_soup="tree"``), or None."""
        if getattr(self, "root_soup", "keep") != "tree":
            return None
        out = root_soup_leaves(par, self.root_soup_min_children)
        return out if out.any() else None

    def _label_fragments(self, feats, par, keep, frag):
        """Extend ``proba_``, ``labels_cluster_`` and ``labels_`` of a fit on the rows ``keep``
        to all N nodes: each fragment from its container (:func:`~.fragments.fragment_proba`)."""
        P = self._with_fragment_rows(feats, par, keep, frag, self.proba_)
        self.proba_ = P
        init = np.zeros_like(P)
        init[keep] = self.init_proba_
        init[frag] = P[frag]
        self.init_proba_ = init
        self.labels_cluster_ = np.where(par >= 0, P.argmax(1), -1)
        self.labels_ = self._node_labels(self.labels_cluster_, par, frag, _com(feats), _size(feats))

    def _with_fragment_rows(self, feats, par, keep, frag, p_keep):
        """(N, D) probabilities: ``p_keep`` on the rows ``keep``, and each fragment's from its
        container's argmax cluster (:func:`~.fragments.fragment_proba`)."""
        P = np.zeros((len(par), self.n_clusters_))
        P[keep] = p_keep
        rows = np.flatnonzero(frag)
        fx = self._embed(feats, rows)  # in chunks: no copy of the fragments' features
        centers = torch.from_numpy(np.asarray(self.cluster_centers_, np.float32))
        dist = self._dist(fx, centers)[:, 1:]
        container = np.where(par[par[rows]] >= 0, P[par[rows]].argmax(1), -1)  # -1: a root
        P[rows] = fragment_proba(dist, container, self.cluster_to_label_,
                                 self.hierarchy_, self.lambda_c)
        return P

    def _fixed_labels(self, tg, par, D):
        """(N,) label fixed by ``tag_clamp`` (tag t -> label t + 1), -1 free; None when off."""
        if not self.tag_clamp:
            return None
        return np.where((tg >= 0) & (tg < D) & (par >= 0), tg + 1, -1).astype(np.int64)

    def _predict_proba_arrays(self, feats, si, par, depth, p0=None, fixed=None):
        N = len(si)
        L = self.n_clusters_ + 1
        fx = self._embed(feats)
        dist = self._dist(fx, torch.from_numpy(np.asarray(self.cluster_centers_, np.float32)))
        if p0 is None:
            p0 = np.zeros((N, L))
            nr = par >= 0
            p0[~nr, 0] = 1
            p0[np.flatnonzero(nr), np.argmin(dist[nr][:, 1:], 1) + 1] = 1
        levels = tree_levels(par, depth)
        return e_step(dist, par, levels, np.log(self.M_), self.lambda_c, self.lambda_m, p0,
                      self.n_sweeps, fixed, edge_weight_arg(par, self.edge_weight))

    def predict_proba(self, features, shape_index, parent):
        """(N, D) cluster probabilities of new nodes (E-step with the learned f, c, M; with
        ``fragments="inherit"`` the E-step runs without the fragments, which then take their
        containers' labels as in :meth:`fit`).

        Root rows are all zero (the root label is fixed)."""
        return self._proba_and_fragments(features, shape_index, parent)[0]

    def _proba_and_fragments(self, features, shape_index, parent):
        """:meth:`predict_proba` and the fragment mask it used (for :meth:`predict`)."""
        self._check_fitted()
        feats, si, par, _, depth = check_part_inputs(features, shape_index, parent)
        self._check_groups(feats)
        frag = self._fragments(par, feats)
        if not frag.any():
            return self._predict_proba_arrays(feats, si, par, depth)[:, 1:], frag
        keep = np.flatnonzero(~frag)
        f2, s2, p2, _ = _subset(feats, si, par, np.full(len(par), -1), keep)
        return self._with_fragment_rows(feats, par, keep, frag,
                                        self._predict_proba_arrays(f2, s2, p2, depth[keep])[:, 1:]), frag

    def predict(self, features, shape_index, parent):
        """(N,) hierarchy label index of every node (0 for roots), by argmax p (Sec. 4.3)."""
        p, frag = self._proba_and_fragments(features, shape_index, parent)
        par = np.asarray(parent)
        # clusters pruned from the hierarchy (no training part) never win
        p = np.where(self.cluster_to_label_[None, :] >= 0, p, -1.0)
        return self._node_labels(np.where(par >= 0, p.argmax(1), -1), par, frag, _com(features),
                                 _size(features))

    def _node_labels(self, cluster, par, frag=None, com=None, size=None) -> np.ndarray:
        """(N,) hierarchy labels from argmax clusters (``-1`` for roots), with the outer labels
        of the nest split (:func:`~.nesting.node_labels`), the twins of the position split
        (:func:`~.placement.apply_position_splits`, from the nodes' centres of mass ``com``;
        required when the model has twins), the labels of the sibling split
        (:func:`~.siblings.apply_sibling_splits`, from the nodes' log diameters ``size``) and
        those of the height split (:func:`~.heights.apply_height_splits`, from ``com`` and
        ``size``); the fragments ``frag`` follow their containers; required when the model has
        such splits."""
        lab = node_labels(cluster, par, self.cluster_to_label_, getattr(self, "nest_outer_", None), frag)
        lab = self._with_siblings(self._with_twins(lab, com), size, par, frag)
        return self._with_heights(lab, com, size, par, frag)

    def split_label_starts(self) -> dict[str, int]:
        """The first hierarchy label of each post-fit split's new labels: they come last in the
        hierarchy, the position split's twins, then the sibling split's, then the height
        split's (``{"position": i, "sibling": j, "height": k}``; a split with no labels starts
        where the next one does)."""
        L, out = self.hierarchy_.n_labels, {}
        # records absent from models pickled before sessions 16, 24 and 25
        for name in ("height", "sibling", "position"):
            rec = getattr(self, f"{name}_splits_", None)
            L -= 0 if rec is None else len(rec["split"])
            out[name] = L
        return out

    def _with_twins(self, lab, com) -> np.ndarray:
        """``lab`` with the twins of the position split applied (unchanged without twins)."""
        ps = getattr(self, "position_splits_", None)
        if ps is None or not len(ps["split"]):
            return lab
        if com is None:
            raise ValidationError("part data", [("the model splits labels by position and needs "
                                                 "the 'com' feature group")])
        return apply_position_splits(lab, com, ps["split"], ps["centres"], self.split_label_starts()["position"])

    def _with_siblings(self, lab, size, par, frag=None) -> np.ndarray:
        """``lab`` with the labels of the sibling split applied (unchanged without them)."""
        ss = getattr(self, "sibling_splits_", None)
        if ss is None or not len(ss["split"]):
            return lab
        if size is None:
            raise ValidationError("part data", [("the model splits labels by size and needs "
                                                 "the 'diameter' feature group")])
        return apply_sibling_splits(lab, size, par, ss["split"], ss["threshold"], ss["large"],
                                    self.split_label_starts()["sibling"], follow=frag)

    def _with_heights(self, lab, com, size, par, frag=None) -> np.ndarray:
        """``lab`` with the labels of the height split applied (unchanged without them)."""
        hs = getattr(self, "height_splits_", None)
        if hs is None or not len(hs["split"]):
            return lab
        if com is None or size is None:
            raise ValidationError("part data", [("the model splits labels by height and needs "
                                                 "the 'com' and 'diameter' feature groups")])
        return apply_height_splits(lab, node_heights(com), size, par, hs["split"], hs["lower"],
                                   self.split_label_starts()["height"], hs["tau"], follow=frag)

    def label_tags(self) -> list[str | None]:
        """The input tag every hierarchy label stands for, None for a discovered ``cluster_N``
        (:func:`~.nesting.label_tags`: both labels of a split pair, ``seat`` and ``seat_part``,
        stand for ``seat``)."""
        self._check_fitted()
        return label_tags(self.hierarchy_.labels, self.tag_names_, getattr(self, "nest_outer_", None))

    def transform(self, features):
        """(N, F) embeddings ``f(x)``."""
        self._check_fitted()
        feats = {k: np.asarray(v, np.float32) for k, v in features.items()}
        self._check_groups(feats)
        return self._embed(feats).numpy()

    def _check_groups(self, feats):
        miss = [k for k in self.feature_groups_ if k not in feats]
        bad = [k for k in self.feature_groups_ if k in feats and feats[k].shape[1] != self.feature_dims_[k]]
        if miss or bad:
            raise ValidationError("part data", [f"missing feature groups {miss}" if miss else "",
                                                f"wrong widths for {bad}: expected {self.feature_dims_}"])

    def label_names(self) -> list[str]:
        self._check_fitted()
        return list(self.hierarchy_.labels)

    # ------------------------------------------------------------------ objective
    def objective(self, features, shape_index, parent, tags=None, proba=None, seed=0):
        """The terms of Eq. ``eq:EMobj`` on a data set with the learned parameters.

        Returns dict with Ec, Es, Ed, Em, H, total (S pairs sampled per 50-shape batch as in
        training, with ``seed``)."""
        self._check_fitted()
        feats, si, par, tg, depth = check_part_inputs(features, shape_index, parent, tags)
        P = self._predict_proba_arrays(feats, si, par, depth) if proba is None else np.concatenate(
            [np.where(par[:, None] < 0, 1.0, 0.0), proba], 1)
        fx = self._embed(feats)
        dist = self._dist(fx, torch.from_numpy(np.asarray(self.cluster_centers_, np.float32)))
        ec, em, h = e_terms(P, dist, par, np.log(self.M_), edge_weight_arg(par, self.edge_weight))
        rng = np.random.default_rng(seed)
        us, sl = np.unique(si, return_inverse=True)
        es = ed = 0.0
        for b0 in range(0, len(us), self.batch_shapes):
            idx = np.flatnonzero((sl >= b0) & (sl < b0 + self.batch_shapes))
            sp, dp = self._batch_pairs(tg[idx], self._near_x(feats, idx), None,
                                       local_parent(par, idx, len(par)), sl[idx], rng)
            fb = fx[idx]
            if len(sp):
                es += float((fb[sp[:, 0]] - fb[sp[:, 1]]).abs().sum())
            if len(dp):
                es_d = (fb[dp[:, 0]] - fb[dp[:, 1]]).abs().sum(1)
                ed += float(torch.relu(self.margin - es_d).sum())
        total = (self.lambda_c * ec + self.lambda_s * es + self.lambda_d * ed + self.lambda_m * em - h)
        return {"Ec": ec, "Es": es, "Ed": ed, "Em": em, "H": h, "total": total}

    # ------------------------------------------------------------------ model selection
    def select_n_clusters(self, features, shape_index, parent, tags, tag_names,
                          candidates: Sequence[int] | None = None, n_epochs: int = 8,
                          holdout: float = 0.3) -> dict:
        """Choose D by the held-out E-step objective (``n_clusters="auto"``; beyond the paper).

        Candidates (default, since session 14): 0.5, 0.75, 1, 1.5 and 2 times the default
        rule ``max(2·|T| + 5, min_clusters)`` (:func:`~.selection.default_candidates`; until
        session 13: T, T+1, T+2, 1.5T+2, 2T+5, 3T+5, mostly below the rule's floor of 16).
        For every candidate D, fit on 70% of the shapes (``n_epochs`` epochs) and score the
        held-out 30% by the E-step free energy per node, ``(λc Ec + λm Em − H) / n`` at the
        E-step optimum (lower is better) plus a BIC-like penalty ``(F·D + D²)·ln(n) / (2n)·λc``
        for the centres and M. Returns ``{"n_clusters": D, "scores": {D: score}}``.
        """
        from .selection import select_n_clusters

        return select_n_clusters(self, features, shape_index, parent, tags, tag_names,
                                 candidates, n_epochs, holdout)

    # ------------------------------------------------------------------ persistence
    def save(self, folder: str | Path) -> Path:
        """Write ``model.json`` (config, version, category, hierarchy, tag map, history) and
        ``weights.pt`` (state dicts) into ``folder`` (:func:`.persist.save_analyzer`)."""
        self._check_fitted()
        return save_analyzer(self, folder)

    @classmethod
    def load(cls, folder: str | Path) -> PartAnalyzer:
        """Load a model written by :meth:`save` (weights with ``weights_only=True``)."""
        return load_analyzer(cls, folder)


__all__ = ["PartAnalyzer", "e_step", "e_step_naive", "e_objective", "optimal_m", "normc",
           "m_statistics", "sample_s_pairs", "d_pairs", "near_pairs", "projection_basis", "check_part_inputs", "tree_levels",
           "default_n_clusters", "ROOT"]
