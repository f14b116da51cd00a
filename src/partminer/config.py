"""Frozen dataclass configurations, one per stage.

Every field is documented; defaults are the paper's values where the paper gives one. Configs
serialise to plain dicts (``to_dict``) so that every run can write the config it used beside its
outputs, and load back with ``from_dict`` (unknown keys are an error, not silently ignored).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, TypeVar

from .errors import ConfigError

#: the starts of the EM's centres (``AnalysisConfig.init_centers``, ``PartAnalyzer``)
INIT_CENTERS = ("normal", "kmeans++", "kmeans")

T = TypeVar("T", bound="StageConfig")


@dataclass(frozen=True)
class StageConfig:
    """Base class: dict round trip and range checks."""

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls: type[T], d: dict[str, Any]) -> T:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ConfigError(f"{cls.__name__}: unknown keys {unknown}; expected some of {sorted(names)}")
        return cls(**d)

    def replace(self: T, **changes: Any) -> T:
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class IngestConfig(StageConfig):
    """How model files are read into the canonical frame."""

    #: up axis of files that do not state one: "auto" (the format's convention: +Y for glTF,
    #: FBX/OBJ/COLLADA per their header, else +Y), or one of "+x", "+y", "+z", "-x", "-y", "-z"
    up_axis: str = "auto"
    #: vertex weld tolerance for connected components, relative to the bounding-box diagonal
    weld_tolerance: float = 1e-5
    #: refuse files with more faces than this (0 = no limit)
    max_faces: int = 2_000_000

    def __post_init__(self):
        if self.up_axis not in {"auto", "+x", "+y", "+z", "-x", "-y", "-z"}:
            raise ConfigError(f"up_axis must be auto or a signed axis like '+z', got {self.up_axis!r}")
        if not (0 < self.weld_tolerance < 0.1):
            raise ConfigError(f"weld_tolerance must be in (0, 0.1), got {self.weld_tolerance}")
        if self.max_faces < 0:
            raise ConfigError(f"max_faces must be >= 0, got {self.max_faces}")


@dataclass(frozen=True)
class SegmentationConfig(StageConfig):
    """Hierarchical mesh segmentation (Sec. 5): face classifier, MRF, grouping.

    Defaults are the paper's values where it states one (K, kappa1, kappa2, lambda_t); the
    rest are ours and documented in ``docs/segmentation.md``.
    """

    #: labeling unit: "cc" (connected components, Eq. ``eqn:mrfseg``), "face" (per-face MRF with
    #: the edge term after ``eqn:mrfseg``) or "auto" (cc when the mesh has at least
    #: ``auto_min_components`` components, else face)
    mode: str = "cc"
    #: meshes with fewer components than this are segmented per face in mode "auto"
    auto_min_components: int = 8
    # ---- classifier g (Sec. 5.1, App. B)
    #: training faces sampled per shape, area-weighted (without replacement, at most m)
    faces_per_shape: int = 500
    #: maximum SGD epochs (Adam); early stopping on the validation faces
    epochs: int = 30
    #: epochs without validation improvement before stopping
    patience: int = 3
    #: mini-batch size (2048: ~3x the throughput of 512 on CPU)
    batch_size: int = 2048
    learning_rate: float = 1e-3
    weight_decay: float = 1e-5
    #: fraction of the training shapes held out for early stopping and the choice of lambda
    val_fraction: float = 0.15
    #: pseudo-count added to every allowed entry of the table A(a, b) before normalising
    #: (0 = the paper's plain co-counts)
    a_pseudocount: float = 0.0
    #: rounds of self-training beyond the paper: retrain the classifier on its own labels of
    #: the training faces' components (0 = the paper: one classifier on the input labels; 1
    #: raised the CC-mode leaf accuracy on the same analysis labels by 0.008-0.013, see
    #: docs/segmentation.md, session 15)
    self_training_rounds: int = 1
    # ---- MRF (Eq. ``eqn:mrfseg``)
    #: K = min(k_max, ceil(k_fraction * N)) nearest components (CC mode) or face centroids
    k_max: int = 30
    k_fraction: float = 0.01
    #: K cap for the face-mode centroid graph (the paper's 30 costs seconds per 10k faces)
    face_k_max: int = 30
    #: the face-mode edge term: kappa1, kappa2, lambda_t for faces sharing an edge
    kappa1: float = 5.0
    kappa2: float = 2.5
    lambda_t: float = 10.0
    #: MRF weight lambda; None = chosen by cross-validation over ``lambda_grid`` during fit
    mrf_lambda: float | None = None
    lambda_grid: tuple[float, ...] = (0.0, 0.1, 0.3, 1.0, 3.0)
    #: held-out training shapes used to score each lambda (the first ones of the split)
    cv_max_shapes: int = 10
    #: gco needs integer energies: every term is multiplied by this and rounded
    cost_scale: float = 1000.0
    #: probabilities are clipped below at this before -ln (bounds the unary term)
    min_probability: float = 1e-6
    #: alpha-beta swap cycles over all label pairs (-1: until convergence). 2 cycles reach the
    #: converged energy within 0.01% on a 20k-face face-mode graph in 56% of the time
    swap_cycles: int = 2
    #: surface samples per connected component for the K-nearest component distances
    cc_samples: int = 8
    #: components with surface samples in neighbouring grid cells of this size (fraction of the
    #: bounding-box diagonal) count as adjacent for bottom-up grouping
    adjacency_tolerance: float = 0.02
    #: area-weighted surface samples (at least 4 per component) for that adjacency test
    adjacency_samples: int = 10000
    # ---- large meshes
    #: face features are computed on at most this many faces (a subsample with every
    #: component represented); labels propagate to the other faces (see docs)
    max_feature_faces: int = 20000
    #: CPU threads torch may use (0 = torch default; 1 is much faster on a loaded machine)
    torch_threads: int = 1

    def __post_init__(self):
        if self.mode not in {"cc", "face", "auto"}:
            raise ConfigError(f"mode must be 'cc', 'face' or 'auto', got {self.mode!r}")
        for name in ("faces_per_shape", "epochs", "batch_size", "k_max", "face_k_max",
                     "cc_samples", "max_feature_faces"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not (0.0 <= self.val_fraction < 1.0):
            raise ConfigError(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        if self.mrf_lambda is not None and self.mrf_lambda < 0:
            raise ConfigError(f"mrf_lambda must be >= 0 or None, got {self.mrf_lambda}")
        if any(x < 0 for x in self.lambda_grid) or not self.lambda_grid:
            raise ConfigError(f"lambda_grid must be non-empty and >= 0, got {self.lambda_grid}")
        if self.cost_scale <= 0 or not (0 < self.min_probability < 1):
            raise ConfigError("cost_scale must be > 0 and min_probability in (0, 1)")
        if self.self_training_rounds < 0:
            raise ConfigError(f"self_training_rounds must be >= 0, got {self.self_training_rounds}")
        if self.learning_rate <= 0 or self.a_pseudocount < 0:
            raise ConfigError("learning_rate must be > 0 and a_pseudocount >= 0")

    @classmethod
    def from_dict(cls, d):
        d = dict(d)
        if "lambda_grid" in d:
            d["lambda_grid"] = tuple(d["lambda_grid"])
        return super().from_dict.__func__(cls, d)


@dataclass(frozen=True)
class FaceFeatureConfig(StageConfig):
    """Per-face features y (App. B; ``partminer.features.face``, documented in
    ``docs/face_features.md``). The paper fixes 10,000 samples and 50 neighbours; the other
    values are ours."""

    #: points sampled area-weighted on the shape (App. B: 10,000)
    n_samples: int = 10_000
    #: neighbours that define the local radius (App. B: 50); the radius of a face is the
    #: distance from its centroid to the k-th nearest sample of the scale's level
    n_neighbors: int = 50
    #: pyramid levels of the scales: level l uses the first n_samples / 4**l samples, so its
    #: k-NN radius is about 2**l times the level-0 local radius (default: r, 2r, 4r)
    scale_levels: tuple[int, ...] = (0, 1, 2)
    #: seed of the surface sampling when face_features is called without rng
    seed: int = 0
    #: spin-image cells along alpha (distance from the normal axis, [0, radius])
    si_alpha_bins: int = 4
    #: spin-image cells along beta (height along the normal, [-radius, radius])
    si_beta_bins: int = 8
    #: reference samples of the global descriptors (shape context, distance distribution)
    sc_points: int = 256
    #: shape-context radial bins, log2-spaced from sc_r_min (innermost ball) outwards
    sc_radial_bins: int = 5
    #: radius of the innermost shape-context bin, in bbox diagonals
    sc_r_min: float = 1.0 / 16
    #: shape-context elevation bins, uniform in the cosine of the angle to +Y (up)
    sc_elevation_bins: int = 4
    #: shape-context azimuth bins around +Y (4 = left/right x back/front quadrants)
    sc_azimuth_bins: int = 4
    #: distance-distribution bins, uniform on [0, 1] bbox diagonal
    dd_bins: int = 16
    #: curvatures are clipped to +-this (units: 1 / bbox diagonal) so creases stay bounded
    curvature_clip: float = 100.0
    #: ridge term of the quadric fit, relative to the neighbour count (> 0: keeps the normal
    #: equations regular when the neighbours lie on a line, e.g. on a thin rod)
    quadric_ridge: float = 1e-6
    #: guard of the local-PCA ratio denominators, relative to the eigenvalue sum
    lpca_eps: float = 1e-6
    #: scale levels >= this are evaluated once at the level's own samples and faces take the
    #: values of their nearest compatible sample (wide scales vary slowly along the surface)
    coarse_from_level: int = 1
    #: level whose samples carry shape context and distance distribution (-1: at every face)
    global_level: int = 1
    #: where the fine levels (< coarse_from_level) are evaluated: "faces" (at every requested
    #: face's centroid), "samples" (at the level's samples, faces take their nearest compatible
    #: sample) or "auto" (samples when more than samples_mode_ratio * n_samples faces are asked)
    evaluate: str = "auto"
    #: threshold of evaluate="auto"
    samples_mode_ratio: float = 2.0
    #: samples considered when mapping a face to a sample (evaluate="samples")
    map_neighbors: int = 8
    #: a face takes the nearest of those samples whose normal has at least this cosine with its own
    map_min_cos: float = 0.9
    #: output dtype and working precision: "float32" or "float64"
    dtype: str = "float32"
    #: threads of the cKDTree queries (1 = single core, as in the speed target; -1 = all cores)
    workers: int = 1
    #: query points per chunk of the kernels (bounds memory; not a per-face loop)
    chunk_size: int = 4096

    def __post_init__(self):
        object.__setattr__(self, "scale_levels", tuple(int(x) for x in self.scale_levels))
        if self.n_samples < 16 or self.n_neighbors < 7:
            raise ConfigError(
                f"need n_samples >= 16 and n_neighbors >= 7 (the quadric has 6 unknowns), got "
                f"{self.n_samples} and {self.n_neighbors}"
            )
        if self.n_neighbors > self.n_samples:
            raise ConfigError(f"n_neighbors ({self.n_neighbors}) exceeds n_samples ({self.n_samples})")
        if not self.scale_levels or min(self.scale_levels) < 0:
            raise ConfigError(f"scale_levels must be non-negative levels, got {self.scale_levels}")
        for name in ("si_alpha_bins", "si_beta_bins", "sc_points", "sc_radial_bins",
                     "sc_elevation_bins", "sc_azimuth_bins", "dd_bins", "map_neighbors", "chunk_size"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not (0 < self.sc_r_min < 1):
            raise ConfigError(f"sc_r_min must be in (0, 1) bbox diagonals, got {self.sc_r_min}")
        if self.curvature_clip <= 0 or self.quadric_ridge <= 0 or self.lpca_eps < 0:
            raise ConfigError(
                f"curvature_clip and quadric_ridge must be > 0 and lpca_eps >= 0, got "
                f"{self.curvature_clip}, {self.quadric_ridge}, {self.lpca_eps}"
            )
        if self.coarse_from_level < 0 or self.global_level < -1:
            raise ConfigError(
                f"coarse_from_level must be >= 0 and global_level >= -1, got "
                f"{self.coarse_from_level} and {self.global_level}"
            )
        if self.evaluate not in {"auto", "faces", "samples"}:
            raise ConfigError(f"evaluate must be auto, faces or samples, got {self.evaluate!r}")
        if self.samples_mode_ratio <= 0:
            raise ConfigError(f"samples_mode_ratio must be > 0, got {self.samples_mode_ratio}")
        if not (-1 <= self.map_min_cos <= 1):
            raise ConfigError(f"map_min_cos must be in [-1, 1], got {self.map_min_cos}")
        if self.dtype not in {"float32", "float64"}:
            raise ConfigError(f"dtype must be float32 or float64, got {self.dtype!r}")
        if self.workers == 0 or self.workers < -1:
            raise ConfigError(f"workers must be -1 or >= 1, got {self.workers}")


@dataclass(frozen=True)
class PartFeatureConfig(StageConfig):
    """Part features x of App. A (``partminer.features.part``).

    The paper fixes the descriptor's ingredients and the 30^3 voxel grid; the silhouette
    resolution and the HOG parameters are ours (documented in ``docs/part_features.md``).
    """

    #: silhouette side in pixels (the three LFD views are ``resolution x resolution``)
    resolution: int = 32
    #: HOG cell side in pixels
    hog_cell: int = 8
    #: HOG block side in cells (blocks overlap with a stride of one cell)
    hog_block: int = 2
    #: HOG orientation bins over 0-180 degrees
    hog_bins: int = 9
    #: voxels per side of the whole-object grid for the approximate area (App. A: 30)
    voxel_grid: int = 30
    #: silhouette back end: "auto" (the faster: numpy, see features/render.py), "embree", "numpy";
    #: all give the same images
    backend: str = "auto"

    def __post_init__(self):
        for name in ("resolution", "hog_cell", "hog_block", "hog_bins", "voxel_grid"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.resolution // self.hog_cell < self.hog_block:
            raise ConfigError(
                f"resolution {self.resolution} holds {self.resolution // self.hog_cell} HOG cells "
                f"of {self.hog_cell} pixels per side, fewer than one block of {self.hog_block}"
            )
        if self.backend not in {"auto", "embree", "numpy"}:
            raise ConfigError(f"backend must be 'auto', 'embree' or 'numpy', got {self.backend!r}")


@dataclass(frozen=True)
class AnalysisConfig(StageConfig):
    """Part-based analysis (Sec. 4, ``partminer.analysis.em.PartAnalyzer``).

    Defaults are the paper's values; the fields the paper leaves open (σd, learning rates,
    Adam steps per batch, warm-up, D) are ours and documented in ``docs/analysis.md``.
    """

    #: D: an integer, "auto" (held-out criterion, beyond the paper) or None (max(2·|T| + 5, 16))
    n_clusters: Any = None
    #: the floor of the default D rule max(2 |T| + 5, min_clusters)
    min_clusters: int = 16
    #: weights of Ec, Es, Ed, Em in Eq. eq:EMobj
    lambda_c: float = 0.1
    lambda_s: float = 1.0
    lambda_d: float = 1.0
    lambda_m: float = 0.05
    #: S holds pairs with ||x - x'||^2 <= delta (Eq. eq:Es)
    delta: float = 0.1
    #: sigma_d, the L1 margin of Ed (Eq. eq:Ed); open in the paper
    margin: float = 200.0
    #: coordinate-descent sweeps per E-step (App. C)
    n_sweeps: int = 5
    #: stochastic-EM step for M (Eq. eqn:updatecm_minibatch) and the epsilon added to M
    eta: float = 0.5
    eps: float = 1e-6
    #: shapes per mini-batch, S pairs per mini-batch, cap on D pairs per mini-batch
    batch_shapes: int = 50
    n_pairs: int = 20_000
    max_d_pairs: int = 50_000
    #: passes over the data
    n_epochs: int = 30
    #: Adam step sizes for the network f and for the centres c; Adam steps per mini-batch
    learning_rate: float = 1e-3
    center_learning_rate: float = 0.2
    m_steps: int = 3
    #: at most this many Adam steps on Es + Ed alone before the initialisation of Sec. 4.2,
    #: stopping once <= 5% of a batch's D pairs are within the margin (0 = the paper's init;
    #: 100 since session 8, measured in docs/analysis.md)
    warmup_steps: int = 100
    #: untagged centres: "kmeans" (k-means++ seeds refined by Lloyd's iterations, default since
    #: session 17), "kmeans++" (the seeds alone) or "normal" (Sec. 4.2); see docs/analysis.md
    init_centers: str = "kmeans"
    #: feature groups compared by the ||x - x'||^2 <= delta rule (None = all)
    near_groups: Any = ("lfd", "pca", "diameter", "area")
    #: beyond the paper: fix every tagged part's p to its tag's cluster in the E-step
    #: (False = the paper; see docs/analysis.md)
    tag_clamp: bool = False
    #: beyond the paper (measured, docs/analysis.md): "label" weights Ed's pair (a, b) by
    #: 1 - p_a.p_b ("all" = the paper)
    d_weight: str = "label"
    #: beyond the paper: "median" also sets every centre to its members' median after each epoch
    #: (measured better on 150 synthetic cars, docs/analysis.md; "adam" = the paper)
    center_update: str = "median"
    #: beyond the paper: "tag" draws same-tag S pairs tag by tag ("pairs" = the paper)
    s_balance: str = "pairs"
    #: beyond the paper's letter: "tagged" draws n_pairs same-tag pairs and the near pairs apart
    #: ("union" draws n_pairs from both lists together)
    s_mix: str = "union"
    #: beyond the paper: keep (ancestor, descendant) pairs, which share geometry, out of D
    d_lineage: bool = False
    #: beyond the paper (measured, docs/analysis.md): False keeps pairs of sibling leaves,
    #: mostly fragments of one part in exploded exports, out of D (True = the paper)
    d_sibling_leaves: bool = False
    #: beyond the paper (measured, docs/analysis.md): "nodes" subsamples D with shapes in
    #: proportion to their node count ("pairs" = every same-shape pair equally likely, the paper)
    d_sampling: str = "nodes"
    #: beyond the paper: "scaled" gives a D pair the margin σd·min(1, ||x−x'|| / median over the
    #: batch's D pairs) ("fixed" = σd for every pair, the paper)
    d_margin: str = "fixed"
    #: beyond the paper (measured, docs/analysis.md): an unmatched cluster whose input tags are
    #: mostly one matched tag joins that tag's label (False = the paper's one-to-one naming)
    merge_tagged: bool = True
    #: beyond the paper (session 18, docs/analysis.md): with merge_tagged, a cluster joins tag
    #: t's label only if its share of t-tagged nodes is at least this times the share in t's
    #: own cluster (None = no check)
    merge_min_rate: Any = 0.2
    #: beyond the paper (default since session 23): a tag is not matched to a cluster whose
    #: input tags show (95% upper bound) that it is less than this share of them (None = any
    #: cluster with one of its tags, the paper)
    match_min_share: Any = 0.25
    #: beyond the paper: f(x) scaled to this Euclidean norm (None = the paper's plain last layer)
    embedding_norm: Any = None
    #: beyond the paper: f(x) plus a linear map of x that starts as a random projection with a
    #: median random-pair L1 distance of this many σd (None = the paper's network; session 7)
    linear_skip: Any = 1.0
    #: with linear_skip: train that map with the network (False = keep the projection fixed)
    skip_trainable: bool = True
    #: with linear_skip: its start, "pca" (x's top principal directions) or "gaussian"
    skip_init: str = "gaussian"
    #: beyond the paper: standardise the network's inputs per dimension (False = the paper's raw x)
    standardize: bool = True
    #: beyond the paper (session 22): with standardize, clip the standardised inputs to
    #: [-input_clip, input_clip] (None = off)
    input_clip: Any = None
    #: beyond the paper (session 27): Ec's weight in the M-step is ec_scale·λc (the E-step
    #: keeps λc); 1 = the paper
    ec_scale: float = 1.0
    #: beyond the paper (session 27): the M-step's terms as sums ("sum", the paper's equation)
    #: or as means over their nodes / pairs ("mean")
    m_loss: str = "sum"
    #: beyond the paper (session 27): a further factor on Ec's M-step weight at the clusters
    #: no tag started (None = 1)
    ec_free_scale: Any = None
    #: weight of "parent = whole object" evidence in the hierarchy (1 = the paper; 0.1 measured
    #: worse with learned labels in session 4, docs/analysis.md)
    root_weight: float = 1.0
    #: how the canonical tree is taken: "conditional" (beyond the paper, default since session
    #: 11: the share of v parts under a u among the shapes that have a u) or "paper" (the
    #: directed MST of -ln M)
    hierarchy_rule: str = "conditional"
    #: beyond the paper (default since session 12, with hierarchy_rule="conditional"): a label
    #: nested in itself in at least this share of the shapes that have it gets an outer label
    #: for its nodes that hold one of their own (None = off, the paper; analysis/nesting.py)
    nest_share: Any = 0.25
    #: beyond the paper (with hierarchy_rule="conditional"): two group labels whose children's
    #: labels overlap at least this much and that (almost) never share a shape are folded into
    #: one (None = off; analysis/alike.py)
    alike_overlap: Any = 0.5
    #: beyond the paper (default since session 16, with hierarchy_rule="conditional"): a label
    #: whose tags sit in one of two position groups (2-means of the centres of mass) and whose
    #: other group has at most this times their tag rate splits that group off as
    #: <name>_twin (None = off; analysis/placement.py)
    position_split: Any = 0.25
    #: beyond the paper (default since session 24, with hierarchy_rule="conditional"): a label
    #: at least this share of whose sibling pairs (two of its nodes with one parent) fall on
    #: the two sides of a 2-means split of the log diameters splits its less tagged side off
    #: as <name>_large or <name>_small (None = off; analysis/siblings.py)
    sibling_split: Any = 0.9
    #: beyond the paper (default since session 25, with hierarchy_rule="conditional"): a label
    #: whose two children of one parent sit more than this apart in height (and differ in size)
    #: in at least 0.9 of its parents with exactly two such children splits the lower (or
    #: higher) ones off as <name>_lower or <name>_upper (None = off; analysis/heights.py)
    height_split: Any = 0.02
    #: with init_centers="kmeans++" or "kmeans": the power of the L1 distance that weights the
    #: draws (2 = the classic k-means++), and the share of untagged centres drawn among inner
    #: nodes only
    seed_power: float = 1.0
    seed_inner_share: float = 0.0
    #: beyond the paper: the weight of a parent-child edge in Em and in M's statistics, "one"
    #: (the paper) or "inverse_children" (1 / the parent's number of children, so an exploded
    #: part counts as one inner node, not as hundreds of edges)
    edge_weight: str = "one"
    #: beyond the paper (default since session 10, measured in docs/analysis.md): "inherit"
    #: fits the EM without the leaf children of exploded parts (a non-root node with >=
    #: fragment_min_children children, all leaves) and labels each from its container
    #: afterwards ("fit" = every node in the EM, the paper)
    fragments: str = "inherit"
    fragment_min_children: int = 8
    #: beyond the paper (session 19; 1.35 then, 1.5 since session 20): such a node is an exploded
    #: part only if its children's occupied voxels overlap (their summed area >= this times its
    #: own); None: the count alone
    fragment_min_overlap: Any = 1.5
    #: beyond the paper: the leaves of a root with at least root_soup_min_children leaf children
    #: (a polygon soup exported flat) are left out of the tree's counts ("tree"), counted
    #: ("keep", until session 13) or also left out of the EM ("inherit"; analysis/fragments.py)
    root_soup: str = "tree"
    root_soup_min_children: int = 100
    #: relative change of the per-epoch objective below which the fit counts as converged
    tol: float = 1e-2
    #: torch threads during the fit (None = torch's default; 1 is fastest on a shared 2-core box)
    n_threads: Any = 1

    def __post_init__(self):
        nc = self.n_clusters
        if not (nc is None or nc == "auto" or (isinstance(nc, int) and nc >= 1)):
            raise ConfigError(f"n_clusters must be None, 'auto' or an integer >= 1, got {nc!r}")
        for name in ("n_sweeps", "batch_shapes", "n_epochs", "m_steps"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.init_centers not in INIT_CENTERS:
            raise ConfigError(f"init_centers must be 'normal', 'kmeans++' or 'kmeans', got {self.init_centers!r}")
        if not (0 < self.eta <= 1):
            raise ConfigError(f"eta must be in (0, 1], got {self.eta}")
        if isinstance(self.near_groups, list):
            object.__setattr__(self, "near_groups", tuple(self.near_groups))
