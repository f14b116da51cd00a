"""Face classifier (Sec. 5.1): deepest known labels, the table A, the robust loss, Eq. segunary."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from partminer.errors import NotFittedError, ValidationError
from partminer.segmentation.classifier import (
    FaceClassifier,
    cc_probabilities,
    deepest_known_labels,
    estimate_leaf_table,
    robust_softmax_loss,
)

from ._seg_toy import HIER


def test_deepest_known_labels_walks_up_to_labeled_ancestor():
    # root(-1) > a(2) > b(-1) > c(3);  root > d(-1)
    parent = np.array([-1, 0, 1, 2, 0])
    labels = np.array([-1, 2, -1, 3, -1])
    face_node = np.array([0, 1, 2, 3, 4, 3])
    assert deepest_known_labels(face_node, parent, labels).tolist() == [0, 2, 2, 3, 0, 3]


def test_leaf_table_hand_made():
    # leaves of HIER: body(1), tire(3), rim(4); deepest labels of 8 faces
    b = np.array([1, 1, 3, 3, 3, 4, 2, 2])
    A = estimate_leaf_table(b, HIER)
    assert HIER.leaves.tolist() == [1, 3, 4]
    expected = np.array([
        # root   body  wheel tire rim
        [2 / 6, 1.0, 0.0, 0.0, 0.0],   # body
        [3 / 6, 0.0, 3 / 4, 1.0, 0.0],  # tire
        [1 / 6, 0.0, 1 / 4, 0.0, 1.0],  # rim
    ])
    np.testing.assert_allclose(A, expected, rtol=0, atol=1e-15)


def test_leaf_table_unobserved_leaves_and_pseudocount():
    b = np.array([1, 3, 3, 2])  # no rim face ever
    A = estimate_leaf_table(b, HIER)
    np.testing.assert_allclose(A[:, 2], [0, 1, 0])  # wheel -> tire for sure
    np.testing.assert_allclose(A[:, 4], [0, 0, 1])  # rim column: uniform over itself
    A1 = estimate_leaf_table(b, HIER, pseudocount=1.0)
    np.testing.assert_allclose(A1[:, 2], [0, 3 / 4, 1 / 4])
    np.testing.assert_allclose(A1[:, 0], [2 / 6, 3 / 6, 1 / 6])
    bodyonly = estimate_leaf_table(np.array([1]), HIER)
    np.testing.assert_allclose(bodyonly[:, 2], [0, 0.5, 0.5])  # nothing seen below wheel
    with pytest.raises(ValidationError):
        estimate_leaf_table(np.array([7]), HIER)


def _log_a(A):
    la = torch.from_numpy(np.log(np.maximum(A, 1e-300))).float()
    la[torch.from_numpy(A <= 0)] = -np.inf
    return la


def test_robust_loss_equals_softmax_loss_with_leaf_labels():
    g = torch.Generator().manual_seed(0)
    logits = torch.randn(50, 3, generator=g)
    leaf_idx = torch.randint(0, 3, (50,), generator=g)
    b = torch.from_numpy(HIER.leaves)[leaf_idx]
    A = estimate_leaf_table(b.numpy(), HIER)
    ours = robust_softmax_loss(logits, b, _log_a(A))
    plain = torch.nn.functional.cross_entropy(logits, leaf_idx)
    assert float(ours) == pytest.approx(float(plain), abs=1e-6)


def test_robust_loss_naive_reference_with_inner_labels():
    rng = np.random.default_rng(1)
    logits = rng.normal(size=(20, 3))
    b = rng.choice([0, 1, 2, 3, 4], size=20)
    A = estimate_leaf_table(np.r_[b, 1, 3, 3, 4], HIER)
    P = np.exp(logits) / np.exp(logits).sum(1, keepdims=True)
    naive = np.mean([-np.log(sum(A[i, bk] * P[k, i] for i in range(3))) for k, bk in enumerate(b)])
    ours = robust_softmax_loss(torch.from_numpy(logits).float(), torch.from_numpy(b), _log_a(A))
    assert float(ours) == pytest.approx(naive, rel=1e-5)
    # weighted mean
    w = rng.random(20)
    naive_w = sum(w[k] * -np.log(sum(A[i, bk] * P[k, i] for i in range(3))) for k, bk in enumerate(b)) / w.sum()
    ours_w = robust_softmax_loss(torch.from_numpy(logits).float(), torch.from_numpy(b), _log_a(A),
                                 torch.from_numpy(w).float())
    assert float(ours_w) == pytest.approx(naive_w, rel=1e-5)


def test_cc_probabilities_naive_reference():
    rng = np.random.default_rng(2)
    P = rng.random((30, 4))
    P /= P.sum(1, keepdims=True)
    cc = rng.integers(0, 5, 30)
    cc[cc == 3] = 4  # component 3 has no faces
    out = cc_probabilities(P, cc, 6)
    for c in range(6):
        exp = P[cc == c].mean(0) if (cc == c).any() else np.full(4, 0.25)
        np.testing.assert_allclose(out[c], exp)


def _blobs(rng, n, centres):
    lab = rng.integers(0, len(centres), n)
    x = np.asarray(centres, float)[lab] + rng.normal(0, 0.1, (n, 2))
    return x.astype(np.float32), lab


def test_classifier_learns_leaves_from_partly_known_labels():
    """Half of the tire/rim faces are only known as "wheel"; the leaves are still learned."""
    rng = np.random.default_rng(0)
    centres = [(0, 0), (3, 0), (0, 3)]  # body, tire, rim
    x, lab = _blobs(rng, 3000, centres)
    b = HIER.leaves[lab].copy()
    hide = (lab > 0) & (rng.random(3000) < 0.5)
    b[hide] = 2  # wheel
    groups = np.arange(3000) // 100
    clf = FaceClassifier(epochs=8, batch_size=128, random_state=0, progress=False)
    clf.fit({"pp": x}, b, HIER, groups=groups)
    xt, lt = _blobs(rng, 600, centres)
    assert (clf.predict({"pp": xt}) == HIER.leaves[lt]).mean() == 1.0
    P = clf.predict_proba({"pp": xt})
    assert P.shape == (600, 3)
    np.testing.assert_allclose(P.sum(1), 1, atol=1e-5)
    assert clf.embed({"pp": xt}).shape == (600, 128)
    assert clf.history_ and "val_loss" in clf.history_[0]
    # state round trip gives identical outputs
    meta, sd = clf.state()
    clf2 = FaceClassifier.from_state(meta, sd)
    np.testing.assert_array_equal(clf2.predict_proba({"pp": xt}), P)


def test_classifier_errors():
    clf = FaceClassifier(progress=False)
    with pytest.raises(NotFittedError):
        clf.predict_proba({"pp": np.zeros((2, 2))})
    with pytest.raises(ValidationError, match="labels for"):
        clf.fit({"pp": np.zeros((3, 2))}, np.array([1, 1]), HIER)
    clf.epochs = 1
    clf.fit({"pp": np.random.default_rng(0).random((20, 2))}, np.full(20, 1), HIER)
    with pytest.raises(ValidationError, match="missing groups"):
        clf.predict_proba({"pn": np.zeros((2, 2))})
    with pytest.raises(ValidationError, match="columns"):
        clf.predict_proba({"pp": np.zeros((2, 3))})
    with pytest.raises(ValidationError, match="NaN"):
        clf.predict_proba({"pp": np.full((2, 2), np.nan)})
