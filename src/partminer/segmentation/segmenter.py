"""Hierarchical mesh segmentation (Sec. 5): :class:`HierarchicalSegmenter` and the
:class:`Segmentation` it returns.

``fit`` takes shapes, a hierarchy label per scene-graph node (``-1`` unknown) and the canonical
hierarchy; every face gets its deepest known label (:func:`classifier.deepest_known_labels`),
``faces_per_shape`` faces per shape are sampled area-weighted, the face classifier is trained
with the robust loss (then, by default, once more on its own component labels of the training
faces: ``self_training_rounds``), and lambda is chosen on the held-out shapes
(cross-validation per category: the lambda whose MRF labeling agrees best with the held-out
shapes' known labels — a face agrees when its predicted leaf lies below its deepest known
label).

``predict`` takes a mesh with geometry only (a shape's scene graph is ignored) and returns the
per-face leaf labels, a labeled scene graph (bottom-up grouping) and per-face probabilities.

Large meshes: features are computed on at most ``max_feature_faces`` faces (one random face of
every component first, then a uniform random subsample of the rest); in CC mode Eq. ``eq:segunary``
averages the subsample's faces of each component; in face mode the MRF runs on the subsample
and every other face takes the label of the nearest subsampled face centroid. Meshes larger
than ``IngestConfig.max_faces`` are refused when read.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np

from .. import __version__
from ..analysis.hierarchy import CanonicalHierarchy
from ..config import SegmentationConfig
from ..errors import NotFittedError, ValidationError
from ..geometry import scatter_add
from ..scene import Mesh, SceneGraph, Shape
from . import mrf
from .classifier import FaceClassifier, cc_probabilities, deepest_known_labels
from .grouping import face_vertex_adjacency, group_labels
from .training_data import (  # noqa: F401 - re-exported (public names of this module)
    FEATURE_SETS,
    basic_face_features,
    feature_config,
    training_sample,
)
from .training_data import sample_training_faces as _sample_training_faces  # noqa: F401

log = logging.getLogger(__name__)

MODEL_FORMAT = "partminer.segmentation/1"


# ---------------------------------------------------------------------------- features
# (the feature sets live in training_data, a torch-free module the worker processes import)
_feature_config = feature_config


# ---------------------------------------------------------------------------- result
@dataclass
class Segmentation:
    """A hierarchical segmentation of one mesh.

    Attributes
    ----------
    face_label : (m,) int
        Hierarchy label id of each face's leaf label.
    graph : SceneGraph
        The labeled part tree (node names = label names, ``graph.face_node`` = leaf node).
    node_label : (k,) int
        Hierarchy label id of every node (0 = root).
    node_confidence : (k,) float
        Mean over the node's faces of the probability of the node's label (the sum of the
        probabilities of the leaves below it).
    face_proba : (m, n_leaves) float32
        Per-face leaf probabilities, columns ``leaves``.
    leaves : (n_leaves,) int
    hierarchy : CanonicalHierarchy
    mode : str
        "cc" or "face".
    info : dict
        Timings and sizes.
    """

    face_label: np.ndarray
    graph: SceneGraph
    node_label: np.ndarray
    node_confidence: np.ndarray
    face_proba: np.ndarray
    leaves: np.ndarray
    hierarchy: CanonicalHierarchy
    mode: str
    info: dict = field(default_factory=dict)

    def __repr__(self) -> str:
        return (f"Segmentation({len(self.face_label)} faces, {self.graph.n_nodes} nodes, "
                f"mode={self.mode!r})")

    def label_names(self) -> list[str]:
        """Leaf label name of every face."""
        return [self.hierarchy.labels[i] for i in self.face_label]

    def node_paths(self) -> list[str]:
        """``root/wheel/tire`` for every node."""
        return ["/".join(self.hierarchy.path(int(i))) for i in self.node_label]

    def node_extras(self) -> list[dict]:
        """glTF ``extras`` of every node: label, path, confidence."""
        paths = self.node_paths()
        return [{"label": self.hierarchy.labels[int(l)], "path": p, "confidence": round(float(c), 4)}
                for l, p, c in zip(self.node_label, paths, self.node_confidence)]

    def to_shape(self, mesh: Mesh, shape_id: str = "segmentation", category: str | None = None,
                 source: str | None = None) -> Shape:
        """The mesh with the labeled scene graph."""
        return Shape(shape_id, category, mesh, self.graph, source, {"segmentation_mode": self.mode})

    def write_glb(self, mesh: Mesh, path: str | Path, shape_id: str = "segmentation") -> None:
        """A GLB whose node tree is the labeled hierarchy (names = labels, extras)."""
        from ..io import write_glb

        write_glb(self.to_shape(mesh, shape_id), path, node_extras=self.node_extras())

    def write_json(self, path: str | Path, name: str | None = None) -> None:
        """PartNet-style ``result.json`` (see :mod:`partminer.io.partnet`)."""
        from ..io.partnet import write_partnet_json

        write_partnet_json(self, path, name=name)

    def write_npy(self, path: str | Path) -> None:
        """Per-face leaf label ids, ``(m,) int64`` (names: ``hierarchy.labels``)."""
        import io

        from ..runinfo import atomic_write_bytes

        buf = io.BytesIO()
        np.save(buf, np.asarray(self.face_label, dtype=np.int64))
        atomic_write_bytes(path, buf.getvalue())


# ---------------------------------------------------------------------------- estimator
class HierarchicalSegmenter:
    """Learn to segment bare meshes into the canonical part hierarchy (Sec. 5).

    Parameters
    ----------
    config : SegmentationConfig, optional
        All hyperparameters (paper defaults).
    features : {"app_b", "basic"}
        Face features: App. B (:func:`partminer.features.face.face_features`) or the
        position+normal stand-in.
    feature_config : dict, optional
        ``FaceFeatureConfig`` fields for App. B features.
    random_state : int
    progress : bool
        Progress bars (stderr) during fit.

    Attributes
    ----------
    classifier_ : FaceClassifier
    hierarchy_ : CanonicalHierarchy
    lambda_ : dict
        The MRF weight per mode ("cc", "face").
    cv_ : dict
        Cross-validation scores per mode and lambda.
    self_training_ : list of dict
        Per self-training round (``config.self_training_rounds``): ``changed``, the share of
        training faces whose label changed, and ``outside``, the share moved to a leaf not
        below their old label.
    """

    def __init__(self, config: SegmentationConfig | None = None, features: str = "app_b",
                 feature_config: dict | None = None, random_state: int = 0, progress: bool = True):
        self.config = config
        self.features = features
        self.feature_config = feature_config
        self.random_state = random_state
        self.progress = progress

    # ------------------------------------------------------------------ helpers
    @property
    def _cfg(self) -> SegmentationConfig:
        return self.config if self.config is not None else SegmentationConfig()

    def _feature_fn(self):
        if self.features not in FEATURE_SETS:
            raise ValidationError("HierarchicalSegmenter", [
                f"features must be one of {sorted(FEATURE_SETS)}, got {self.features!r}"])
        fn = FEATURE_SETS[self.features]
        fcfg = _feature_config(self.features, self.feature_config)
        return lambda mesh, face_index, rng: fn(mesh, fcfg, face_index=face_index, rng=rng)

    def _check_fitted(self):
        if not hasattr(self, "classifier_"):
            raise NotFittedError("HierarchicalSegmenter is not fitted: call fit() or load() first")

    # ------------------------------------------------------------------ fit
    def fit(self, shapes: Sequence[Shape], node_labels: Sequence[np.ndarray],
            hierarchy: CanonicalHierarchy, jobs: int | None = None,
            scheduler: str | None = None) -> HierarchicalSegmenter:
        """Train on labeled scene graphs.

        Parameters
        ----------
        shapes : sequence of Shape
        node_labels : sequence of (k_i,) int
            Hierarchy label id of every node of each shape's scene graph, ``-1`` unknown.
        hierarchy : CanonicalHierarchy
        jobs : int, optional
            Worker processes for the training face features (:func:`partminer.parallel.map_shapes`;
            default all cores, 1 = in-process). The result does not depend on it: each shape's
            faces are sampled with a generator seeded by ``(random_state, shape index)``.
        scheduler : str, optional
            A Dask scheduler address instead of the local pool.
        """
        cfg = self._cfg
        shapes = list(shapes)
        node_labels = [np.asarray(x, dtype=np.int64) for x in node_labels]
        if len(shapes) != len(node_labels):
            raise ValidationError("training data", [f"{len(shapes)} shapes but {len(node_labels)} label arrays"])
        if not shapes:
            raise ValidationError("training data", ["no training shapes"])
        for s, nl in zip(shapes, node_labels):
            if len(nl) != s.graph.n_nodes:
                raise ValidationError(f"labels of shape {s.id!r}", [
                    f"{len(nl)} labels for {s.graph.n_nodes} scene-graph nodes"])
            if len(nl) and (nl.max() >= hierarchy.n_labels or nl.min() < -1):
                raise ValidationError(f"labels of shape {s.id!r}", [
                    f"labels must be -1 or 0..{hierarchy.n_labels - 1}"])
        rng = np.random.default_rng(self.random_state)
        self._feature_fn()  # checks the feature set's name
        t0 = time.perf_counter()
        n = len(shapes)
        n_val = int(round(cfg.val_fraction * n)) if n >= 3 else 0
        if cfg.val_fraction > 0 and n >= 3:
            n_val = min(max(n_val, 1), n - 1)
        perm = rng.permutation(n)
        val_idx, tr_idx = np.sort(perm[:n_val]), np.sort(perm[n_val:])

        job = partial(training_sample, self.features, self.feature_config, cfg.faces_per_shape,
                      self.random_state)

        # one job per shape, train and validation shapes together (one pool); each job seeded
        # by the shape's index, so the samples do not depend on jobs or completion order
        from ..parallel import map_shapes

        items = [(int(i), shapes[i].mesh,
                  deepest_known_labels(shapes[i].graph.face_node, shapes[i].graph.parent, node_labels[i]))
                 for i in np.r_[tr_idx, val_idx]]
        got = {}
        for item, res, err in map_shapes(job, items, jobs=jobs, scheduler=scheduler,
                                         desc="face features", progress=self.progress):
            if err is not None:
                raise ValidationError(f"training shape {shapes[item[0]].id!r}", [
                    f"face features failed: {type(err).__name__}: {err}"]) from err
            got[item[0]] = res
        del items

        def collect(ids):
            """Features, labels and component of the sampled faces (a component id unique
            over the shapes: the shape's offset plus ``face_cc``)."""
            out, comp, off = [], [], 0
            for i in ids:
                r = got[int(i)]
                if r is None:
                    continue
                out.append(r)
                comp.append(off + shapes[int(i)].mesh.face_cc[r[2]])
                off += shapes[int(i)].mesh.n_components
            if not out:
                return None, None, None
            return ({k: np.concatenate([x[0][k] for x in out]) for k in out[0][0]},
                    np.concatenate([x[1] for x in out]), np.concatenate(comp))

        Xtr, Btr, Ctr = collect(tr_idx)
        if Xtr is None:
            raise ValidationError("training data", [
                "no face has a known label below the root: every node label is -1 or root"])
        Xva, Bva, Cva = collect(val_idx) if n_val else (None, None, None)
        del got
        t_feat = time.perf_counter() - t0

        def train(b_tr, b_va):
            c = FaceClassifier(epochs=cfg.epochs, patience=cfg.patience, batch_size=cfg.batch_size,
                               learning_rate=cfg.learning_rate, weight_decay=cfg.weight_decay,
                               val_fraction=cfg.val_fraction if Xva is None else 0.0,
                               a_pseudocount=cfg.a_pseudocount, random_state=self.random_state,
                               progress=self.progress, torch_threads=cfg.torch_threads)
            return c.fit(Xtr, b_tr, hierarchy, validation=None if Xva is None else (Xva, b_va))

        clf = train(Btr, Bva)
        self.self_training_ = []
        for r in range(cfg.self_training_rounds):
            # the classifier's own component labels as the next round's training labels
            new_tr = component_pseudo_labels(clf, Xtr, Ctr)
            new_va = None if Xva is None else component_pseudo_labels(clf, Xva, Cva)
            # changed: any new label; outside: a leaf not below the old label (a refinement of
            # an inner label to one of its leaves is a change, not an outside one)
            self.self_training_.append({
                "round": r + 1, "changed": float(np.mean(new_tr != Btr)),
                "outside": float(np.mean(~hierarchy.ancestor_matrix[Btr, new_tr]))})
            log.info("self-training round %d: %.1f%% of the training faces change label, %.1f%% to "
                     "a leaf outside the old label", r + 1, 100 * self.self_training_[-1]["changed"],
                     100 * self.self_training_[-1]["outside"])
            Btr, Bva = new_tr, new_va
            clf = train(Btr, Bva)
        t_clf = time.perf_counter() - t0 - t_feat
        self.classifier_ = clf
        self.hierarchy_ = hierarchy
        self.category_ = shapes[0].category
        self.n_train_shapes_ = len(tr_idx)
        # lambda by cross-validation on the held-out shapes, per mode
        modes = ["cc", "face"] if cfg.mode == "auto" else [cfg.mode]
        self.lambda_ = {}
        self.cv_ = {}
        cv_base: dict[int, dict] = {}
        for mode in modes:
            if cfg.mrf_lambda is not None or not n_val:
                self.lambda_[mode] = 1.0 if cfg.mrf_lambda is None else float(cfg.mrf_lambda)
                continue
            scores = np.zeros(len(cfg.lambda_grid))
            weight = 0.0
            for i in val_idx[: cfg.cv_max_shapes]:
                s, nl = shapes[i], node_labels[i]
                b = deepest_known_labels(s.graph.face_node, s.graph.parent, nl)
                if i not in cv_base:  # features once per shape, shared by the modes
                    cv_base[i] = self._base(s.mesh)
                prep = self._prepare(s.mesh, mode, base=cv_base[i])
                known = b != 0
                w = s.mesh.face_areas * known
                if w.sum() <= 0:
                    continue
                for j, lam in enumerate(cfg.lambda_grid):
                    lab = self._solve(prep, lam)
                    ok = hierarchy.ancestor_matrix[b, lab]
                    scores[j] += float((ok * w).sum() / w.sum())
                weight += 1.0
            if weight == 0:
                self.lambda_[mode] = 1.0
                continue
            scores /= weight
            best = int(np.argmax(scores))
            self.lambda_[mode] = float(cfg.lambda_grid[best])
            self.cv_[mode] = {str(l): float(sc) for l, sc in zip(cfg.lambda_grid, scores)}
            log.info("lambda (%s mode) = %g, cross-validation scores %s", mode, self.lambda_[mode],
                     self.cv_[mode])
        self.timing_ = {"features_s": t_feat, "classifier_s": t_clf,
                        "lambda_cv_s": time.perf_counter() - t0 - t_feat - t_clf}
        return self

    # ------------------------------------------------------------------ predict
    def _mode_for(self, mesh: Mesh, mode: str | None) -> str:
        cfg = self._cfg
        mode = mode or cfg.mode
        if mode not in {"cc", "face", "auto"}:
            raise ValidationError("segment", [f"mode must be cc, face or auto, got {mode!r}"])
        if mode == "auto":
            mode = "cc" if mesh.n_components >= cfg.auto_min_components else "face"
        return mode

    def _base(self, mesh: Mesh, rng=None) -> dict:
        """The mode-independent part of a prediction: features, classifier probabilities and
        the component adjacency for grouping. Computed once per mesh and shared by the modes
        (:meth:`predict_modes`); deterministic (a fresh generator seeded with
        ``random_state`` unless ``rng`` is given)."""
        cfg = self._cfg
        rng = np.random.default_rng(self.random_state) if rng is None else rng
        t0 = time.perf_counter()
        m = mesh.n_faces
        sub = _feature_subset(mesh, cfg.max_feature_faces, rng)
        X = self._feature_fn()(mesh, sub if len(sub) < m else None, rng)
        t_feat = time.perf_counter() - t0
        P = self.classifier_.predict_proba(X).astype(np.float64)
        t_clf = time.perf_counter() - t0 - t_feat
        t1 = time.perf_counter()
        cc_adj = np.zeros((0, 2), np.int64)
        if mesh.n_components > 1:
            pts, pcc = mrf.sample_components(mesh.vertices, mesh.faces, mesh.face_cc, 4, rng,
                                             n_total=cfg.adjacency_samples)
            cc_adj = mrf.adjacent_components(pts, pcc, cfg.adjacency_tolerance * mesh.diagonal)
        return {"mesh": mesh, "sub": sub, "P": P, "cc_adjacency": cc_adj,
                "timing": {"features_s": t_feat, "classifier_s": t_clf,
                           "adjacency_s": time.perf_counter() - t1}}

    def _prepare(self, mesh: Mesh, mode: str, rng=None, base: dict | None = None) -> dict:
        """Features, probabilities, unary and edges (everything but the lambda-dependent solve).

        ``base``: the output of :meth:`_base` for this mesh (computed when not given)."""
        cfg = self._cfg
        if base is None:
            base = self._base(mesh, rng)
        m = mesh.n_faces
        face_cc = mesh.face_cc
        n_cc = mesh.n_components
        sub, P = base["sub"], base["P"]
        leaves = self.classifier_.leaves_
        cost = mrf.label_cost(self.hierarchy_.td, leaves)
        prep = {"mesh": mesh, "mode": mode, "sub": sub, "P": P, "cost": cost, "leaves": leaves,
                "cc_adjacency": base["cc_adjacency"], "timing": dict(base["timing"])}
        t1 = time.perf_counter()
        if mode == "cc":
            if n_cc > 1:  # its own generator: the same edges whichever modes ran before
                knn_rng = np.random.default_rng([self.random_state, 1])
                cc_edges, _, _ = mrf.component_graph(mesh.vertices, mesh.faces, face_cc, cfg.k_max,
                                                     cfg.k_fraction, cfg.cc_samples, knn_rng)
            else:
                cc_edges = np.zeros((0, 2), np.int64)
            Pcc = cc_probabilities(P, face_cc[sub], n_cc)
            prep.update(unary=mrf.unary_from_proba(Pcc, cfg.min_probability), edges=cc_edges,
                        weight=np.ones(len(cc_edges)), P_site=Pcc)
        else:
            adj = mesh.face_adjacency
            if len(sub) < m:  # adjacency among the subsampled faces only
                pos = -np.ones(m, dtype=np.int64)
                pos[sub] = np.arange(len(sub))
                adj = pos[adj]
                adj = adj[(adj >= 0).all(axis=1)]
            e, w = mrf.face_graph(mesh.face_centroids[sub], mesh.face_normals[sub], adj,
                                  cfg.face_k_max, cfg.k_fraction, cfg.kappa1, cfg.kappa2, cfg.lambda_t)
            prep.update(unary=mrf.unary_from_proba(P, cfg.min_probability), edges=e, weight=w, P_site=P)
        prep["timing"]["graph_s"] = time.perf_counter() - t1
        return prep

    def _solve(self, prep: dict, lam: float) -> np.ndarray:
        """Leaf label id of every face of the mesh."""
        cfg = self._cfg
        site = mrf.solve_mrf(prep["unary"], prep["edges"], prep["weight"], prep["cost"], lam,
                             cfg.cost_scale, n_iter=cfg.swap_cycles)
        mesh, leaves, sub = prep["mesh"], prep["leaves"], prep["sub"]
        if prep["mode"] == "cc":
            return leaves[site[mesh.face_cc]]
        if len(sub) == mesh.n_faces:
            return leaves[site]
        return leaves[site[_nearest(mesh.face_centroids[sub], mesh.face_centroids)]]

    def predict(self, x: Shape | Mesh, mode: str | None = None) -> Segmentation:
        """Segment a mesh (a shape's scene graph is ignored: geometry only).

        Parameters
        ----------
        x : Shape or Mesh
        mode : {"cc", "face", "auto"}, optional
            Overrides the config's mode.
        """
        return next(iter(self.predict_modes(x, (mode,)).values()))

    def predict_modes(self, x: Shape | Mesh, modes=("cc", "face")) -> dict[str, Segmentation]:
        """Segment a mesh in several modes, computing its features once.

        The result of each mode equals ``predict(x, mode)``; the features, classifier
        probabilities and component adjacency are computed once and shared. ``info["total_s"]``
        of each mode is what ``predict`` alone would take (its own ``mode_s`` plus the shared
        ``shared_s``).

        Returns
        -------
        dict mode -> Segmentation (keys: the resolved modes, "auto" resolved to cc or face)
        """
        self._check_fitted()
        mesh = x.mesh if isinstance(x, Shape) else x
        if not isinstance(mesh, Mesh):
            raise ValidationError("segment", [f"expected a Shape or Mesh, got {type(x).__name__}"])
        mesh.validate()
        t0 = time.perf_counter()
        resolved = list(dict.fromkeys(self._mode_for(mesh, m) for m in modes))
        base = self._base(mesh)
        vadj = _vertex_adjacency(mesh)
        t_shared = time.perf_counter() - t0
        out = {}
        for mode in resolved:
            t_mode = time.perf_counter()
            prep = self._prepare(mesh, mode, base=base)
            lam = self.lambda_.get(mode, 1.0)
            t1 = time.perf_counter()
            face_label = self._solve(prep, lam)
            t_mrf = time.perf_counter() - t1
            t2 = time.perf_counter()
            graph, node_label = group_labels(face_label, self.hierarchy_, vadj, mesh.face_cc,
                                             prep["cc_adjacency"])
            t_group = time.perf_counter() - t2
            proba = self._face_proba(prep)
            conf = _node_confidence(graph, node_label, proba, self.hierarchy_, prep["leaves"])
            t_own = time.perf_counter() - t_mode
            info = dict(prep["timing"], mrf_s=t_mrf, grouping_s=t_group, shared_s=t_shared,
                        mode_s=t_own, total_s=t_own + t_shared, lam=lam, n_faces=mesh.n_faces,
                        n_components=mesh.n_components, n_feature_faces=len(prep["sub"]),
                        n_edges=len(prep["edges"]))
            out[mode] = Segmentation(face_label, graph, node_label, conf, proba.astype(np.float32),
                                     prep["leaves"].copy(), self.hierarchy_, mode, info)
        return out

    def _face_proba(self, prep) -> np.ndarray:
        mesh, sub, P = prep["mesh"], prep["sub"], prep["P"]
        if len(sub) == mesh.n_faces:
            return P
        if prep["mode"] == "cc":
            out = prep["P_site"][mesh.face_cc].copy()
        else:
            out = P[_nearest(mesh.face_centroids[sub], mesh.face_centroids)]
        out[sub] = P
        return out

    def predict_proba(self, x: Shape | Mesh) -> np.ndarray:
        """(m, n_leaves): per-face classifier probabilities (no MRF)."""
        self._check_fitted()
        mesh = x.mesh if isinstance(x, Shape) else x
        rng = np.random.default_rng(self.random_state)
        sub = _feature_subset(mesh, self._cfg.max_feature_faces, rng)
        P = self.classifier_.predict_proba(self._feature_fn()(mesh, sub if len(sub) < mesh.n_faces else None, rng))
        if len(sub) == mesh.n_faces:
            return P
        out = P[_nearest(mesh.face_centroids[sub], mesh.face_centroids)]
        out[sub] = P
        return out

    def embed(self, mesh: Mesh, face_index: np.ndarray | None = None) -> np.ndarray:
        """(n, 128): the learned face features g(y) (for domain adaptation)."""
        self._check_fitted()
        rng = np.random.default_rng(self.random_state)
        return self.classifier_.embed(self._feature_fn()(mesh, face_index, rng))

    def face_features(self, mesh: Mesh, face_index: np.ndarray | None = None) -> dict:
        """The face features y this model was trained on."""
        return self._feature_fn()(mesh, face_index, np.random.default_rng(self.random_state))

    # ------------------------------------------------------------------ persistence
    def save(self, folder: str | Path) -> Path:
        """Write ``model.json`` and ``classifier.pt`` into ``folder``."""


        from ..runinfo import atomic_torch_save, atomic_write_json

        self._check_fitted()
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        meta, state = self.classifier_.state()
        doc = {
            "format": MODEL_FORMAT,
            "partminer_version": __version__,
            "category": self.category_,
            "config": self._cfg.to_dict(),
            "features": self.features,
            "feature_config": self.feature_config,
            "random_state": self.random_state,
            "hierarchy": self.hierarchy_.to_dict(),
            "lambda": self.lambda_,
            "cv": self.cv_,
            "timing": getattr(self, "timing_", {}),
            "self_training": getattr(self, "self_training_", []),
            "n_train_shapes": getattr(self, "n_train_shapes_", None),
            "classifier": meta,
        }
        atomic_torch_save(folder / "classifier.pt", state)
        atomic_write_json(folder / "model.json", doc)
        return folder

    @classmethod
    def load(cls, folder: str | Path) -> HierarchicalSegmenter:
        """Load a model written by :meth:`save` (weights loaded with ``weights_only=True``)."""
        import torch

        from ..errors import WorkspaceError

        folder = Path(folder)
        mj = folder / "model.json"
        if not mj.is_file():
            raise WorkspaceError(f"{mj}: no segmentation model here (run `partminer train-seg` first)")
        try:
            doc = json.loads(mj.read_text())
        except json.JSONDecodeError as e:
            raise WorkspaceError(f"{mj}: not valid JSON ({e})") from None
        if doc.get("format") != MODEL_FORMAT:
            raise WorkspaceError(f"{mj}: format {doc.get('format')!r}, expected {MODEL_FORMAT!r}")
        cfg = dict(doc["config"])
        cfg["lambda_grid"] = tuple(cfg.get("lambda_grid", SegmentationConfig().lambda_grid))
        seg = cls(SegmentationConfig.from_dict(cfg), doc["features"], doc.get("feature_config"),
                  doc.get("random_state", 0), progress=False)
        state = torch.load(folder / "classifier.pt", map_location="cpu", weights_only=True)
        seg.classifier_ = FaceClassifier.from_state(doc["classifier"], state)
        seg.classifier_.progress = False
        seg.hierarchy_ = CanonicalHierarchy.from_dict(doc["hierarchy"])
        seg.lambda_ = {k: float(v) for k, v in doc["lambda"].items()}
        seg.cv_ = doc.get("cv", {})
        seg.category_ = doc.get("category")
        seg.timing_ = doc.get("timing", {})
        seg.self_training_ = doc.get("self_training", [])
        seg.n_train_shapes_ = doc.get("n_train_shapes")
        return seg


# ---------------------------------------------------------------------------- internals
def component_pseudo_labels(classifier: FaceClassifier, features, components: np.ndarray) -> np.ndarray:
    """The classifier's label of every face's component: the leaf of largest mean
    probability over the given faces of that component (Eq. ``eq:segunary`` on the training
    faces), as hierarchy label ids.

    Parameters
    ----------
    classifier : FaceClassifier (fitted)
    features : dict str -> (n, d)
    components : (n,) int
        Component id of each face (any integers; equal ids are one component).
    """
    P = classifier.predict_proba(features)
    _, inv = np.unique(np.asarray(components), return_inverse=True)
    Pcc = cc_probabilities(P, inv.ravel())
    return classifier.leaves_[np.argmax(Pcc, axis=1)][inv.ravel()]


def _feature_subset(mesh: Mesh, max_faces: int, rng) -> np.ndarray:
    """All faces, or a sorted subsample with every connected component represented."""
    m = mesh.n_faces
    if m <= max_faces:
        return np.arange(m)
    cc = mesh.face_cc
    n_cc = mesh.n_components
    # one random face per component (random key, first per component after sorting)
    key = rng.random(m)
    order = np.lexsort((key, cc))
    first = order[np.r_[True, cc[order][1:] != cc[order][:-1]]]
    rest = max(max_faces - n_cc, 0)
    if rest:  # uniform over faces: Eq. segunary is a plain mean over a component's faces
        mask = np.ones(m, dtype=bool)
        mask[first] = False
        cand = np.flatnonzero(mask)
        extra = rng.choice(cand, size=min(rest, len(cand)), replace=False)
        first = np.concatenate([first, extra])
    return np.sort(first)


def _vertex_adjacency(mesh: Mesh) -> np.ndarray:
    """Faces sharing a welded vertex (the connectivity of ``mesh.face_cc``), for grouping."""
    from ..geometry import weld_vertices

    return face_vertex_adjacency(mesh.faces, weld_vertices(mesh.vertices, mesh.weld_tolerance))


def _nearest(src: np.ndarray, query: np.ndarray) -> np.ndarray:
    from scipy.spatial import cKDTree

    return cKDTree(src).query(query, 1)[1]


def _node_confidence(graph: SceneGraph, node_label: np.ndarray, proba: np.ndarray,
                     hierarchy: CanonicalHierarchy, leaves: np.ndarray) -> np.ndarray:
    """Mean over a node's faces of P(node label) = sum of its leaves' probabilities."""
    below = hierarchy.ancestor_matrix[np.ix_(node_label, leaves)].astype(np.float64)  # (k, nl)
    k = graph.n_nodes
    # sum of proba over each node's own faces, then up the tree
    own = scatter_add(graph.face_node, proba, k)
    sub = graph.subtree_sum(own)
    cnt = np.maximum(graph.face_count, 1)
    return (sub * below).sum(axis=1) / cnt


def _bar(items, enabled: bool, desc: str):
    if not enabled:
        return items
    from tqdm.auto import tqdm

    return tqdm(items, desc=desc, leave=False)
