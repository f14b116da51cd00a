"""Domain adaptation of a trained segmenter to another label set (Sec. 6, Fig. ``fig:segeva``).

Two ways, as in the paper:

* **Direct mapping** (:class:`LabelMapping`): every label of our canonical hierarchy maps to a
  target label (or to nothing); a predicted leaf takes the mapping of the deepest label on its
  path that has one (a ``tire`` face maps to ``wheel`` when only ``wheel`` is mapped). The map is
  given by names (:meth:`LabelMapping.from_names`, e.g. the same tag) or estimated from a few
  labeled shapes by majority vote (:meth:`LabelMapping.fit`).
* **Few-shot SVM** (:class:`SVMAdapter`): a linear SVM on the learned face features ``g(y)`` of a
  few (5) labeled shapes; the adapted classifier is the softmax of the SVM scores
  ``eta_i^T g(y)``. Faces are sampled area-weighted per shape.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence

import numpy as np

from .analysis.hierarchy import CanonicalHierarchy
from .errors import NotFittedError, ValidationError
from .geometry import count_pairs

log = logging.getLogger(__name__)


class LabelMapping:
    """Our hierarchy labels -> target labels.

    Parameters
    ----------
    hierarchy : CanonicalHierarchy
        Our label set.
    targets : sequence of str
        The target label names (their index is the target id).
    mapping : mapping str -> str, optional
        Our label name -> target label name. Unmapped labels inherit from their ancestors;
        labels with no mapped ancestor map to ``-1`` (unknown).
    """

    def __init__(self, hierarchy: CanonicalHierarchy, targets: Sequence[str],
                 mapping: Mapping[str, str] | None = None):
        self.hierarchy = hierarchy
        self.targets = [str(t) for t in targets]
        self.mapping = dict(mapping or {})
        bad = sorted(v for v in self.mapping.values() if v not in self.targets)
        if bad:
            raise ValidationError("label mapping", [f"targets {bad} are not in {self.targets}"])
        unknown = sorted(k for k in self.mapping if k not in hierarchy.labels)
        if unknown:
            raise ValidationError("label mapping", [f"labels {unknown} are not in the hierarchy"])

    @classmethod
    def from_names(cls, hierarchy: CanonicalHierarchy, targets: Sequence[str],
                   synonyms: Mapping[str, str] | None = None) -> LabelMapping:
        """Map labels whose name equals a target name (after ``synonyms``: ours -> target)."""
        syn = dict(synonyms or {})
        tset = set(targets)
        mp = {}
        for lab in hierarchy.labels:
            t = syn.get(lab, lab)
            if t in tset:
                mp[lab] = t
        return cls(hierarchy, targets, mp)

    @classmethod
    def fit(cls, hierarchy: CanonicalHierarchy, targets: Sequence[str], pred_leaf: np.ndarray,
            target: np.ndarray, weights: np.ndarray | None = None) -> LabelMapping:
        """Majority vote: each of our leaves maps to the target label it co-occurs with most.

        Parameters
        ----------
        pred_leaf : (n,) int
            Our predicted leaf label ids on labeled faces.
        target : (n,) int
            Target label id of each face (``-1`` ignored).
        """
        pred_leaf = np.asarray(pred_leaf, dtype=np.int64)
        target = np.asarray(target, dtype=np.int64)
        w = np.ones(len(target)) if weights is None else np.asarray(weights, float)
        ok = target >= 0
        T = len(targets)
        co = count_pairs(pred_leaf[ok], target[ok], hierarchy.n_labels, T, weights=w[ok])
        mp = {hierarchy.labels[i]: str(targets[int(np.argmax(co[i]))])
              for i in range(hierarchy.n_labels) if co[i].sum() > 0}
        return cls(hierarchy, targets, mp)

    @property
    def table(self) -> np.ndarray:
        """(L,) int: target id of every one of our labels (``-1`` unmapped)."""
        h = self.hierarchy
        out = -np.ones(h.n_labels, dtype=np.int64)
        for i in range(h.n_labels):  # label-sized loop
            for a in h.ancestors(i, include_self=True):
                t = self.mapping.get(h.labels[a])
                if t is not None:
                    out[i] = self.targets.index(t)
                    break
        return out

    def __call__(self, labels: np.ndarray) -> np.ndarray:
        """Map our label ids (any shape) to target ids."""
        return self.table[np.asarray(labels, dtype=np.int64)]

    def to_dict(self) -> dict:
        return {"targets": self.targets, "mapping": self.mapping}


class SVMAdapter:
    """Few-shot adaptation: a linear SVM on g(y) (Sec. 6).

    Parameters
    ----------
    C : float
        SVM regularisation.
    faces_per_shape : int
        Training faces sampled per labeled shape (area-weighted).
    random_state : int

    Attributes
    ----------
    svm_ : sklearn.svm.LinearSVC
    classes_ : (c,) int
        Target ids the SVM knows.
    """

    def __init__(self, C: float = 1.0, faces_per_shape: int = 2000, random_state: int = 0):
        self.C = C
        self.faces_per_shape = faces_per_shape
        self.random_state = random_state

    def fit_embeddings(self, g: np.ndarray, target: np.ndarray) -> SVMAdapter:
        """Fit on face embeddings ``g (n, d)`` with target ids ``(n,)`` (``-1`` ignored)."""
        from sklearn.preprocessing import StandardScaler
        from sklearn.svm import LinearSVC

        g = np.asarray(g, dtype=np.float64)
        target = np.asarray(target, dtype=np.int64)
        ok = target >= 0
        if ok.sum() == 0:
            raise ValidationError("SVM adaptation", ["no labeled faces"])
        self.classes_ = np.unique(target[ok])
        self.scaler_ = StandardScaler().fit(g[ok])
        if len(self.classes_) == 1:
            self.svm_ = None
            return self
        self.svm_ = LinearSVC(C=self.C, random_state=self.random_state, max_iter=5000)
        self.svm_.fit(self.scaler_.transform(g[ok]), target[ok])
        return self

    def fit(self, segmenter, meshes: Sequence, face_targets: Sequence[np.ndarray]) -> SVMAdapter:
        """Fit on a few labeled meshes: ``face_targets[i]`` is ``(m_i,)`` target ids (``-1`` none)."""
        rng = np.random.default_rng(self.random_state)
        G, T = [], []
        for mesh, t in zip(meshes, face_targets):
            t = np.asarray(t, dtype=np.int64)
            ok = np.flatnonzero(t >= 0)
            if len(ok) == 0:
                continue
            w = mesh.face_areas[ok]
            p = w / w.sum() if w.sum() > 0 else None
            k = min(self.faces_per_shape, len(ok) if p is None else int((w > 0).sum()))
            fi = np.sort(rng.choice(ok, size=k, replace=False, p=p))
            G.append(segmenter.embed(mesh, fi))
            T.append(t[fi])
        if not G:
            raise ValidationError("SVM adaptation", ["no labeled faces in the adaptation shapes"])
        return self.fit_embeddings(np.concatenate(G), np.concatenate(T))

    def _check(self):
        if not hasattr(self, "classes_"):
            raise NotFittedError("SVMAdapter is not fitted")

    def decision_function(self, g: np.ndarray) -> np.ndarray:
        """(n, c) SVM scores ``eta_i^T g``."""
        self._check()
        g = np.asarray(g, dtype=np.float64)
        if self.svm_ is None:
            return np.zeros((len(g), 1))
        s = self.svm_.decision_function(self.scaler_.transform(g))
        if s.ndim == 1:  # binary: sklearn returns the score of classes_[1]
            s = np.stack([-s, s], axis=1)
        return s

    def predict_proba(self, g: np.ndarray) -> np.ndarray:
        """(n, c): softmax of the SVM scores, columns ``classes_``."""
        s = self.decision_function(g)
        s = s - s.max(axis=1, keepdims=True)
        e = np.exp(s)
        return e / e.sum(axis=1, keepdims=True)

    def predict(self, g: np.ndarray) -> np.ndarray:
        """(n,) target ids."""
        self._check()
        return self.classes_[np.argmax(self.decision_function(g), axis=1)]

    def predict_mesh(self, segmenter, mesh, per_component: bool = False) -> np.ndarray:
        """Target id of every face of ``mesh``; ``per_component`` averages the probabilities over
        each connected component first (Eq. ``eq:segunary`` with the adapted classifier)."""
        from .segmentation.classifier import cc_probabilities

        P = self.predict_proba(segmenter.embed(mesh))
        if per_component:
            P = cc_probabilities(P, mesh.face_cc, mesh.n_components)[mesh.face_cc]
        return self.classes_[np.argmax(P, axis=1)]
