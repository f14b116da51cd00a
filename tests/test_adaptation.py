"""Domain adaptation (Sec. 6): direct label mapping and the few-shot SVM on g(y)."""

from __future__ import annotations

import numpy as np
import pytest

from partminer.adaptation import LabelMapping, SVMAdapter
from partminer.errors import NotFittedError, ValidationError

from ._seg_toy import HIER

TARGETS = ["body", "wheel", "other"]


def test_direct_mapping_by_names_inherits_from_ancestors():
    mp = LabelMapping.from_names(HIER, TARGETS)
    assert mp.mapping == {"body": "body", "wheel": "wheel"}
    # root, body, wheel, tire, rim -> -1, body, wheel, wheel, wheel
    assert mp.table.tolist() == [-1, 0, 1, 1, 1]
    assert mp(np.array([[3, 4], [1, 0]])).tolist() == [[1, 1], [0, -1]]
    syn = LabelMapping.from_names(HIER, ["car body", "tyre", "rim"], {"body": "car body", "tire": "tyre"})
    assert syn.table.tolist() == [-1, 0, -1, 1, 2]
    with pytest.raises(ValidationError, match="not in"):
        LabelMapping(HIER, TARGETS, {"tire": "spoiler"})
    with pytest.raises(ValidationError, match="not in the hierarchy"):
        LabelMapping(HIER, TARGETS, {"door": "body"})


def test_mapping_fit_majority_vote():
    pred = np.array([1, 1, 1, 3, 3, 4, 4, 4])
    tgt = np.array([0, 0, 2, 1, 1, 1, 2, 2])
    mp = LabelMapping.fit(HIER, TARGETS, pred, tgt)
    assert mp.mapping == {"body": "body", "tire": "wheel", "rim": "other"}
    assert mp.table.tolist() == [-1, 0, -1, 1, 2]
    assert mp.to_dict() == {"targets": TARGETS, "mapping": mp.mapping}


def test_svm_adapter_on_separable_embeddings():
    rng = np.random.default_rng(0)
    centres = rng.normal(0, 3, (3, 16))
    t = rng.integers(0, 3, 300)
    g = centres[t] + rng.normal(0, 0.3, (300, 16))
    t[:10] = -1  # unlabeled faces are ignored
    ad = SVMAdapter().fit_embeddings(g, t)
    assert ad.classes_.tolist() == [0, 1, 2]
    t2 = rng.integers(0, 3, 100)
    g2 = centres[t2] + rng.normal(0, 0.3, (100, 16))
    assert (ad.predict(g2) == t2).all()
    P = ad.predict_proba(g2)
    assert P.shape == (100, 3) and np.allclose(P.sum(1), 1)
    with pytest.raises(NotFittedError):
        SVMAdapter().predict(g2)
    one = SVMAdapter().fit_embeddings(g[:20], np.full(20, 2))
    assert one.predict(g2).tolist() == [2] * 100
    two = SVMAdapter().fit_embeddings(g[t >= 0][:100], np.where(t[t >= 0][:100] == 0, 0, 1))
    assert two.decision_function(g2).shape == (100, 2)
