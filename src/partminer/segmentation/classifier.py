"""The face classifier of Sec. 5.1: network g (App. B, Table ``tab:facenet_param``) + a linear
softmax over the leaf labels, trained with the robust loss ``eq:robustsoftmax``.

Training faces are often known only at an inner label (a wheel not split into tire and rim).
The table ``A(a, b)`` gives the probability that a face whose deepest known label is ``b`` has
the leaf label ``a``; the loss marginalises over the unknown leaf:

    E = -sum_k log sum_{i in D} A(i, b_k) P(L_i | y_k)                     (eq:robustsoftmax)

``A`` is estimated from co-counts: ``Â(a, b)`` counts the training faces whose deepest known
label is the leaf ``a`` (these faces are labeled with both ``a`` and every ancestor ``b`` of
``a``), ``Â(a, b) = 0`` unless ``b`` is ``a`` or an ancestor of ``a``; the columns are then
normalised (``A = normc(Â)``). A column whose leaves were never observed becomes uniform over the
leaves below ``b``.

Connected-component probabilities are the mean of the component's face probabilities
(``eq:segunary``, :func:`cc_probabilities`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping

import numpy as np
import torch
from torch import nn

from ..analysis.embedding import FACE_HEAD, FACE_TOWERS, TowerNet
from ..analysis.hierarchy import CanonicalHierarchy
from ..errors import ConfigError, NotFittedError, ValidationError
from ..geometry import scatter_add

log = logging.getLogger(__name__)

#: feature groups of App. B, in the order of Table ``tab:facenet_param``
FEATURE_KEYS = tuple(FACE_TOWERS)


# ---------------------------------------------------------------------------- training labels
def deepest_known_labels(face_node: np.ndarray, node_parent: np.ndarray,
                         node_labels: np.ndarray) -> np.ndarray:
    """Deepest known label of every face: the label of its owning node, or of the nearest
    labeled ancestor (0 = ``root`` when none is labeled).

    Parameters
    ----------
    face_node : (m,) int
        Owning node of each face (``SceneGraph.face_node``).
    node_parent : (k,) int
        Scene-graph parents in topological order (``parent[i] < i``).
    node_labels : (k,) int
        Hierarchy label id of every node, ``-1`` unknown.

    Returns
    -------
    (m,) int
    """
    node_labels = np.asarray(node_labels, dtype=np.int64)
    node_parent = np.asarray(node_parent, dtype=np.int64)
    if len(node_labels) != len(node_parent):
        raise ValidationError("node labels", [
            f"{len(node_labels)} labels for a scene graph with {len(node_parent)} nodes"])
    known = node_labels.copy()
    if len(known) and known[0] < 0:
        known[0] = 0
    # topological order: every parent is resolved before its children (k-sized loop)
    for i in range(1, len(known)):
        if known[i] < 0:
            known[i] = known[node_parent[i]]
    return known[np.asarray(face_node, dtype=np.int64)]


def estimate_leaf_table(b: np.ndarray, hierarchy: CanonicalHierarchy,
                        weights: np.ndarray | None = None, pseudocount: float = 0.0) -> np.ndarray:
    """The table ``A(a, b)`` of Sec. 5.1 from co-counts.

    Parameters
    ----------
    b : (n,) int
        Deepest known label of each training face (hierarchy label ids).
    hierarchy : CanonicalHierarchy
    weights : (n,) float, optional
        Per-face counts (default 1).
    pseudocount : float
        Added to every allowed entry before normalising (0 = the paper).

    Returns
    -------
    A : (n_leaves, L) float64
        Rows: the leaves ``hierarchy.leaves`` in order; columns: every label. Column ``b``
        sums to 1 and is zero outside the leaves below ``b`` (``b`` itself when it is a leaf).
    """
    leaves = hierarchy.leaves
    L = hierarchy.n_labels
    b = np.asarray(b, dtype=np.int64)
    if len(b) and (b.min() < 0 or b.max() >= L):
        raise ValidationError("training labels", [
            f"labels must lie in 0..{L - 1}, found {int(b.min())}..{int(b.max())}"])
    counts = np.bincount(b, weights=weights, minlength=L)[leaves]  # faces known at leaf a
    allowed = hierarchy.ancestor_matrix[:, leaves].T  # (n_leaves, L): b is a or an ancestor
    a_hat = allowed * (counts[:, None] + pseudocount)
    col = a_hat.sum(axis=0)
    empty = col <= 0
    a_hat[:, empty] = allowed[:, empty]  # never observed below b: uniform over its leaves
    col = a_hat.sum(axis=0)
    return a_hat / np.where(col > 0, col, 1.0)


def robust_softmax_loss(logits: torch.Tensor, b: torch.Tensor, log_a: torch.Tensor,
                        weight: torch.Tensor | None = None) -> torch.Tensor:
    """Mean of the robust loss ``eq:robustsoftmax`` over a batch.

    ``-log sum_i A(i, b) softmax(logits)_i = logsumexp(logits) - logsumexp(logits + log A[:, b])``
    (computed in log space, stable).

    Parameters
    ----------
    logits : (n, n_leaves) tensor
    b : (n,) long tensor
        Deepest known label of each face.
    log_a : (n_leaves, L) tensor
        ``log A`` (``-inf`` where ``A`` is 0).
    weight : (n,) tensor, optional
    """
    lse = torch.logsumexp(logits, dim=1)
    marg = torch.logsumexp(logits + log_a[:, b].T, dim=1)
    loss = lse - marg
    if weight is None:
        return loss.mean()
    return (loss * weight).sum() / weight.sum()


def cc_probabilities(p_face: np.ndarray, face_cc: np.ndarray, n_cc: int | None = None,
                     weights: np.ndarray | None = None) -> np.ndarray:
    """Connected-component probabilities, Eq. ``eq:segunary``: the mean of the faces'.

    Parameters
    ----------
    p_face : (m, n_leaves) float
    face_cc : (m,) int
        Component of each face.
    n_cc : int, optional
        Number of components (default ``face_cc.max() + 1``).
    weights : (m,) float, optional
        Per-face weights (default 1: the paper's plain mean).

    Returns
    -------
    (n_cc, n_leaves) float64; a component without faces gets a uniform row.
    """
    p_face = np.asarray(p_face, dtype=np.float64)
    face_cc = np.asarray(face_cc, dtype=np.int64)
    n_cc = int(face_cc.max()) + 1 if n_cc is None else int(n_cc)
    w = np.ones(len(face_cc)) if weights is None else np.asarray(weights, dtype=np.float64)
    out = scatter_add(face_cc, p_face * w[:, None], n_cc)
    tot = np.bincount(face_cc, weights=w, minlength=n_cc)
    empty = tot <= 0
    out[empty] = 1.0 / p_face.shape[1]
    tot[empty] = 1.0
    return out / tot[:, None]


# ---------------------------------------------------------------------------- the network
class _Net(nn.Module):
    """Standardisation -> g -> linear scores w_i^T g(y)."""

    def __init__(self, dims: Mapping[str, int], n_leaves: int):
        super().__init__()
        self.keys = list(dims)
        # face_network(dims) for the App. B groups; other groups get a (32, 64, 64) tower
        towers = {**{k: (32, 64, 64) for k in dims}, **FACE_TOWERS}
        self.g = TowerNet(dims, towers, FACE_HEAD, final_activation=True)
        self.w = nn.Linear(self.g.out_dim, n_leaves)
        for k, d in dims.items():
            self.register_buffer(f"mean_{k}", torch.zeros(d))
            self.register_buffer(f"std_{k}", torch.ones(d))

    def embed(self, x: Mapping[str, torch.Tensor]) -> torch.Tensor:
        z = {k: (x[k] - getattr(self, f"mean_{k}")) / getattr(self, f"std_{k}") for k in self.keys}
        return self.g(z)

    def forward(self, x):
        return self.w(self.embed(x))


def _check_features(features: Mapping[str, np.ndarray], dims: Mapping[str, int] | None = None
                    ) -> tuple[dict[str, np.ndarray], int]:
    if not isinstance(features, Mapping) or not features:
        raise ValidationError("face features", ["expected a non-empty dict of (n, d) arrays"])
    out, n = {}, None
    for k, v in features.items():
        a = np.asarray(v, dtype=np.float32)
        if a.ndim == 1:
            a = a[:, None]
        if a.ndim != 2:
            raise ValidationError("face features", [f"group {k!r} has shape {a.shape}, expected (n, d)"])
        if n is None:
            n = len(a)
        elif len(a) != n:
            raise ValidationError("face features", [f"group {k!r} has {len(a)} rows, expected {n}"])
        out[k] = a
    if dims is not None:
        missing = sorted(set(dims) - set(out))
        if missing:
            raise ValidationError("face features", [
                f"missing groups {missing}; the model was trained on {sorted(dims)}"])
        bad = [k for k in dims if out[k].shape[1] != dims[k]]
        if bad:
            raise ValidationError("face features", [
                f"group {k!r} has {out[k].shape[1]} columns, the model expects {dims[k]}" for k in bad])
        out = {k: out[k] for k in dims}
    bad = [k for k, a in out.items() if not np.isfinite(a).all()]
    if bad:
        raise ValidationError("face features", [f"group {k!r} has NaN or infinite values" for k in bad])
    return out, int(n)


class FaceClassifier:
    """The face classifier g + softmax over the leaf labels (Sec. 5.1), robust loss.

    Parameters
    ----------
    epochs, patience, batch_size, learning_rate, weight_decay : training hyperparameters
        Adam on mini-batches; stops when the validation loss has not improved for ``patience``
        epochs and restores the best weights.
    val_fraction : float
        Fraction of the training groups (shapes) held out for early stopping; 0 disables it.
    a_pseudocount : float
        See :func:`estimate_leaf_table`.
    random_state : int
    progress : bool
        Show a tqdm progress bar over epochs (stderr).
    torch_threads : int
        ``torch.set_num_threads`` during fit/predict (0 = leave torch's default).

    Attributes
    ----------
    hierarchy_ : CanonicalHierarchy
    leaves_ : (n_leaves,) int
        Hierarchy label ids of the softmax outputs.
    A_ : (n_leaves, L) float64
        The table A(a, b).
    feature_dims_ : dict
    history_ : list of dict
        Per epoch: train loss, validation loss.
    """

    def __init__(self, epochs: int = 30, patience: int = 3, batch_size: int = 2048,
                 learning_rate: float = 1e-3, weight_decay: float = 1e-5, val_fraction: float = 0.15,
                 a_pseudocount: float = 0.0, random_state: int = 0, progress: bool = True,
                 torch_threads: int = 0):
        self.epochs = epochs
        self.patience = patience
        self.batch_size = batch_size
        self.learning_rate = learning_rate
        self.weight_decay = weight_decay
        self.val_fraction = val_fraction
        self.a_pseudocount = a_pseudocount
        self.random_state = random_state
        self.progress = progress
        self.torch_threads = torch_threads

    def get_params(self) -> dict:
        return {k: getattr(self, k) for k in ("epochs", "patience", "batch_size", "learning_rate",
                                              "weight_decay", "val_fraction", "a_pseudocount",
                                              "random_state", "progress", "torch_threads")}

    # ------------------------------------------------------------------ fit
    def fit(self, features: Mapping[str, np.ndarray], b: np.ndarray, hierarchy: CanonicalHierarchy,
            groups: np.ndarray | None = None, sample_weight: np.ndarray | None = None,
            validation: tuple[Mapping[str, np.ndarray], np.ndarray] | None = None) -> FaceClassifier:
        """Train on faces with their deepest known labels.

        Parameters
        ----------
        features : dict str -> (n, d) float
            Face features y (App. B groups; any groups work, each gets a tower from
            Table ``tab:facenet_param`` or, for unknown names, (32, 64, 64)).
        b : (n,) int
            Deepest known hierarchy label of each face.
        hierarchy : CanonicalHierarchy
        groups : (n,) int, optional
            Shape of each face: the validation split holds out whole shapes.
        sample_weight : (n,) float, optional
        validation : (features, b), optional
            Explicit validation faces for early stopping (then ``groups`` and ``val_fraction``
            are not used for splitting).
        """
        if self.epochs < 1 or self.batch_size < 1 or self.learning_rate <= 0:
            raise ConfigError("epochs and batch_size must be >= 1 and learning_rate > 0")
        feats, n = _check_features(features)
        b = np.asarray(b, dtype=np.int64).reshape(-1)
        if len(b) != n:
            raise ValidationError("training labels", [f"{len(b)} labels for {n} faces"])
        if n == 0:
            raise ValidationError("training labels", ["no training faces"])
        n_val_given = 0
        if validation is not None:
            vf, nvf = _check_features(validation[0], {k: v.shape[1] for k, v in feats.items()})
            vb = np.asarray(validation[1], dtype=np.int64).reshape(-1)
            if len(vb) != nvf:
                raise ValidationError("validation labels", [f"{len(vb)} labels for {nvf} faces"])
            n_val_given = len(vb)
            if n_val_given:
                feats = {k: np.concatenate([feats[k], vf[k]]) for k in feats}
                b = np.concatenate([b, vb])
                groups = np.r_[np.zeros(n, np.int64), np.ones(n_val_given, np.int64)]
                if sample_weight is not None:
                    sample_weight = np.r_[np.asarray(sample_weight, float), np.ones(n_val_given)]
        rng = np.random.default_rng(self.random_state)
        torch.manual_seed(int(self.random_state))
        with _threads(self.torch_threads):
            return self._fit(feats, b, hierarchy, groups, sample_weight, rng, n_val_given)

    def _fit(self, feats, b, hierarchy, groups, sample_weight, rng, n_val_given=0):
        n = len(b)
        self.hierarchy_ = hierarchy
        self.leaves_ = hierarchy.leaves.copy()
        w = None if sample_weight is None else np.asarray(sample_weight, dtype=np.float64)
        n_tr = n - n_val_given  # A is counted on the training faces only
        self.A_ = estimate_leaf_table(b[:n_tr], hierarchy, None if w is None else w[:n_tr],
                                      self.a_pseudocount)
        self.feature_dims_ = {k: int(v.shape[1]) for k, v in feats.items()}
        # validation split by group (whole shapes), for early stopping
        if groups is None:
            groups = np.arange(n)
        groups = np.asarray(groups)
        ug = np.unique(groups)
        n_val = int(round(self.val_fraction * len(ug)))
        if self.val_fraction > 0 and len(ug) >= 2:
            n_val = min(max(n_val, 1), len(ug) - 1)
        else:
            n_val = 0
        val_groups = rng.choice(ug, n_val, replace=False) if n_val else ug[:0]
        is_val = np.isin(groups, val_groups)
        if n_val_given:
            is_val = np.arange(n) >= n_tr
        tr, va = np.flatnonzero(~is_val), np.flatnonzero(is_val)

        net = _Net(self.feature_dims_, len(self.leaves_))
        for k in net.keys:  # standardise each feature column on the training faces
            x = feats[k][tr]
            getattr(net, f"mean_{k}").copy_(torch.from_numpy(x.mean(axis=0)))
            getattr(net, f"std_{k}").copy_(torch.from_numpy(np.maximum(x.std(axis=0), 1e-6)))
        log_a = torch.from_numpy(np.log(np.maximum(self.A_, 1e-300)).astype(np.float32))
        log_a[torch.from_numpy(self.A_ <= 0)] = -math.inf
        X = {k: torch.from_numpy(v) for k, v in feats.items()}
        B = torch.from_numpy(b)
        W = None if w is None else torch.from_numpy(w.astype(np.float32))
        opt = torch.optim.Adam(net.parameters(), lr=self.learning_rate, weight_decay=self.weight_decay)

        def batch_loss(idx):
            ti = torch.from_numpy(idx)
            logits = net({k: v[ti] for k, v in X.items()})
            return robust_softmax_loss(logits, B[ti], log_a, None if W is None else W[ti])

        bar = _progress(self.epochs, self.progress, "train face classifier")
        self.history_ = []
        best, best_state, bad = math.inf, None, 0
        self.stopped_early_ = False
        for epoch in range(self.epochs):
            net.train()
            perm = rng.permutation(tr)
            tot, cnt = 0.0, 0
            for s in range(0, len(perm), self.batch_size):
                idx = perm[s:s + self.batch_size]
                loss = batch_loss(idx)
                opt.zero_grad()
                loss.backward()
                opt.step()
                tot += float(loss.detach()) * len(idx)
                cnt += len(idx)
            rec = {"epoch": epoch + 1, "train_loss": tot / max(cnt, 1)}
            if len(va):
                net.eval()
                with torch.no_grad():
                    vl = sum(float(batch_loss(va[s:s + 8192])) * len(va[s:s + 8192])
                             for s in range(0, len(va), 8192)) / len(va)
                rec["val_loss"] = vl
                if vl < best - 1e-4:
                    best, bad = vl, 0
                    best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
                else:
                    bad += 1
            self.history_.append(rec)
            log.info("epoch %d: %s", epoch + 1, rec)
            bar.update(1)
            bar.set_postfix({k: f"{v:.4f}" for k, v in rec.items() if k != "epoch"})
            if len(va) and bad >= self.patience:
                self.stopped_early_ = True
                break
        bar.close()
        if best_state is not None:
            net.load_state_dict(best_state)
        net.eval()
        self.net_ = net
        self.n_train_faces_ = len(tr)
        self.n_val_faces_ = len(va)
        return self

    # ------------------------------------------------------------------ predict
    def _check_fitted(self):
        if not hasattr(self, "net_"):
            raise NotFittedError("FaceClassifier is not fitted: call fit() or load() first")

    def _forward(self, features, fn, batch: int = 65536) -> np.ndarray:
        self._check_fitted()
        feats, n = _check_features(features, self.feature_dims_)
        outs = []
        with _threads(self.torch_threads), torch.no_grad():
            for s in range(0, n, batch):
                outs.append(fn({k: torch.from_numpy(v[s:s + batch]) for k, v in feats.items()}).numpy())
        if not outs:
            return np.zeros((0, len(self.leaves_) if fn is not self.net_.embed else self.net_.g.out_dim),
                            dtype=np.float32)
        return np.concatenate(outs)

    def decision_function(self, features) -> np.ndarray:
        """(n, n_leaves) float32: scores w_i^T g(y)."""
        self._check_fitted()
        return self._forward(features, self.net_)

    def predict_proba(self, features) -> np.ndarray:
        """(n, n_leaves) float32: P_face(L_i | y), columns in ``leaves_`` order."""
        s = self.decision_function(features)
        s = s - s.max(axis=1, keepdims=True) if len(s) else s
        e = np.exp(s)
        return e / e.sum(axis=1, keepdims=True)

    def predict(self, features) -> np.ndarray:
        """(n,) int: hierarchy label id of the most probable leaf."""
        return self.leaves_[np.argmax(self.predict_proba(features), axis=1)]

    def embed(self, features) -> np.ndarray:
        """(n, 128) float32: the learned features g(y) (for domain adaptation, Sec. 6)."""
        self._check_fitted()
        return self._forward(features, self.net_.embed)

    def loss(self, features, b) -> float:
        """Mean robust loss of faces with deepest known labels ``b``."""
        self._check_fitted()
        s = torch.from_numpy(self.decision_function(features))
        log_a = torch.from_numpy(np.log(np.maximum(self.A_, 1e-300))).float()
        log_a[torch.from_numpy(self.A_ <= 0)] = -math.inf
        return float(robust_softmax_loss(s, torch.from_numpy(np.asarray(b, dtype=np.int64)), log_a))

    # ------------------------------------------------------------------ persistence
    def state(self) -> tuple[dict, dict]:
        """(JSON-able description, torch state dict)."""
        self._check_fitted()
        meta = {
            "params": self.get_params(),
            "hierarchy": self.hierarchy_.to_dict(),
            "feature_dims": self.feature_dims_,
            "A": self.A_.tolist(),
            "history": self.history_,
        }
        return meta, self.net_.state_dict()

    @classmethod
    def from_state(cls, meta: dict, state_dict: dict) -> FaceClassifier:
        clf = cls(**meta["params"])
        clf.hierarchy_ = CanonicalHierarchy.from_dict(meta["hierarchy"])
        clf.leaves_ = clf.hierarchy_.leaves.copy()
        clf.feature_dims_ = {k: int(v) for k, v in meta["feature_dims"].items()}
        clf.A_ = np.asarray(meta["A"], dtype=np.float64)
        clf.history_ = meta.get("history", [])
        net = _Net(clf.feature_dims_, len(clf.leaves_))
        net.load_state_dict(state_dict)
        net.eval()
        clf.net_ = net
        return clf


# ---------------------------------------------------------------------------- helpers
class _threads:
    def __init__(self, n: int):
        self.n = int(n or 0)

    def __enter__(self):
        self.old = torch.get_num_threads()
        if self.n > 0:
            torch.set_num_threads(self.n)

    def __exit__(self, *exc):
        torch.set_num_threads(self.old)


class _NoBar:
    def update(self, n=1):
        pass

    def set_postfix(self, d):
        pass

    def close(self):
        pass


def _progress(total: int, enabled: bool, desc: str):
    if not enabled:
        return _NoBar()
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="epoch", leave=False)
