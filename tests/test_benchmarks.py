"""The benchmark scripts' own arithmetic (they live outside the package, under benchmarks/)."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
sys.path.insert(0, str(Path(__file__).resolve().parent))  # _analysis_toy
import bench_analysis_sweep as sweep


def _row(cat, seed, f, n):
    return {"config": "c", "category": cat, "seed": seed, "x": 0.5, "f": f, "label": f, "n_heldout": n}


def test_sweep_summary_pools_the_tag_accuracy_over_held_out_parts():
    rows = [_row("guitar", 0, 1.0, 1), _row("car", 0, 0.5, 3),
            _row("guitar", 1, 0.0, 2), _row("car", 1, 1.0, 2)]
    e = sweep.summarise(rows)["c"]
    # the mean over categories weighs both alike; pooled weighs every held-out part alike
    assert e["f"]["per_seed"] == [0.75, 0.5]
    assert e["f_pooled"]["per_seed"] == [pytest.approx(2.5 / 4), pytest.approx(2 / 4)]
    assert e["f_pooled"]["mean"] == pytest.approx((0.625 + 0.5) / 2)
    assert e["x_pooled"]["per_seed"] == [0.5, 0.5]
    # a seed missing a category counts in neither summary
    e = sweep.summarise(rows[:3])["c"]
    assert e["f"]["per_seed"] == [0.75] and e["f_pooled"]["per_seed"] == [pytest.approx(0.625)]


def test_fit_criteria_on_a_hand_made_fit():
    from types import SimpleNamespace

    import bench_retake as retake
    import numpy as np

    from partminer.analysis.hierarchy import CanonicalHierarchy

    # two shapes; tree: body and wheel under the root, hub under wheel
    par = np.array([-1, 0, 0, 2, 1, -1, 5, 6])
    lab = np.array([-1, 1, 2, 3, 3, -1, 2, 1])  # node 4: a hub under a body; node 7: a body under a wheel
    model = SimpleNamespace(
        labels_=lab, hierarchy_=CanonicalHierarchy(["root", "body", "wheel", "hub"], [-1, 0, 0, 2]),
        _fragments=lambda p, features=None: np.zeros(len(p), bool), _tree_excluded=lambda p: None)
    tags = np.array([-1, 0, -1, 2, -1, -1, -1, 2])
    cell = {"model": model, "data": SimpleNamespace(parent=par, tag_names=["body", "wheel", "hub"]),
            "tags": tags}
    c = retake.fit_criteria(cell)
    # nodes 1, 2, 3, 6 follow the tree, 4 and 7 do not; under non-root parents: 3 of 3, 4, 7
    assert c["agree_all"] == pytest.approx(4 / 6)
    assert c["agree_inner"] == pytest.approx(1 / 3)
    assert c["agree_label"] == pytest.approx((1 / 2 + 1 + 1 / 2) / 3)  # body, wheel, hub
    assert c["tag_agree"] == pytest.approx(2 / 3)  # node 7's hub tag is labeled body


def test_compare_summary_weighs_each_category_once():
    import bench_retake as retake

    def row(cfg, cat, parents):
        return {"config": cfg, "category": cat, "parents": parents, "node": 0.5, "purity": 0.5,
                "never_named": 1.0}

    rows = [row("a", "bus", 0.2), row("a", "bus", 0.4), row("a", "bus", 0.6), row("a", "car", 1.0),
            row("b", "car", 0.5)]
    s = retake.compare_summary(rows)
    assert s["a"]["categories"]["bus"] == {"fits": 3, "parents": pytest.approx(0.4), "node": 0.5,
                                           "purity": 0.5, "never_named": 1.0}
    assert s["a"]["mean"]["parents"] == pytest.approx(0.7)  # (0.4 + 1.0) / 2, not 2.2 / 4
    assert list(s) == ["a", "b"] and s["b"]["mean"]["parents"] == 0.5


def test_pool_fits_counts_sweep_rows_and_compare_fits_together(tmp_path):
    import json

    import bench_retake as retake

    def row(cfg, cat, seed, parents, node=0.5):
        return {"config": cfg, "category": cat, "seed": seed, "parents": parents, "node": node,
                "purity": 0.75, "never_named": 0.0, "x": 0.9}

    sweep = tmp_path / "sweep.json"
    sweep.write_text(json.dumps({"rows": [row("default", "bus", 1, 0.6), row("clip3", "bus", 1, 0.0),
                                          row("default", "car", 1, 1.0, node=0.25)]}))
    cmp = tmp_path / "cmp.json"
    cmp.write_text(json.dumps({"fits": [row("default", "bus", 0, 0.8), row("default", "bus", 0, 1.0)]}))
    out = retake.pool_fits([sweep, cmp], configs=["default"])
    assert [(r["source"], r["category"], r["parents"]) for r in out["fits"]] == [
        ("sweep.json", "bus", 0.6), ("sweep.json", "car", 1.0), ("cmp.json", "bus", 0.8), ("cmp.json", "bus", 1.0)]
    s = out["summary"]
    assert list(s) == ["default"]  # clip3 left out
    assert s["default"]["categories"]["bus"]["fits"] == 3
    assert s["default"]["categories"]["bus"]["parents"] == pytest.approx(0.8)
    assert s["default"]["mean"]["parents"] == pytest.approx(0.9)  # (0.8 + 1.0) / 2
    assert s["default"]["mean"]["node"] == pytest.approx(0.375)
    assert "x" not in out["fits"][0]


def test_pool_fits_reads_score_outputs(tmp_path):
    import json

    import bench_retake as retake

    def cell(parents):
        return {"parents": parents, "node": 0.5, "purity": 0.75, "never_named": 0.0, "labeling": 0.8}

    scored = tmp_path / "score.json"
    scored.write_text(json.dumps({"variants": {
        "default": {"cells": {"bus": {"0": cell(0.6), "1": cell(1.0)}, "car": {"0": cell(0.5)}}},
        "other": {"cells": {"bus": {"0": cell(0.0)}}}}}))
    out = retake.pool_fits([scored], configs=["default"])
    assert sorted((r["category"], r["seed"], r["parents"]) for r in out["fits"]) == [
        ("bus", "0", 0.6), ("bus", "1", 1.0), ("car", "0", 0.5)]
    assert out["summary"]["default"]["mean"]["parents"] == pytest.approx(0.65)  # (0.8 + 0.5) / 2


def test_height_split_by_hand():
    import bench_retake as retake

    # 25 seats, each a group (label 0) under the root holding a surface and, below it, a frame
    # (both label 1); 25 tables whose two legs (label 2) stand side by side at one height
    lab, par, h, tagged, size = [0], [-1], [0.0], [False], [0.0]

    def node(label, parent, height, tag=False, sz=0.0):
        lab.append(label), par.append(parent), h.append(height), tagged.append(tag), size.append(sz)
        return len(lab) - 1

    for s in range(25):
        g = node(0, 0, 0.5)
        node(1, g, 0.52, tag=s % 5 == 0, sz=0.01)  # the surface, sometimes tagged
        node(1, g, 0.48)  # the frame, never
        t = node(0, 0, 0.3)
        node(2, t, 0.25, tag=True)
        node(2, t, 0.25, tag=True)
    lab, par, h, tagged, size = map(np.array, (lab, par, h, tagged, size))
    out = retake.height_split(lab, h, tagged, par, 3, tau=0.02)
    assert [(v, kind, int(side.sum())) for v, side, kind in out] == [(1, "lower", 25)]
    assert (h[out[0][1]] == 0.48).all()
    # the frames 0.04 below the surfaces: not apart at tau 0.05; one size: copies, not apart
    assert not retake.height_split(lab, h, tagged, par, 3, tau=0.05)
    assert not retake.height_split(lab, h, tagged, par, 3, tau=0.02, size=np.zeros(len(lab)),
                                   min_size_gap=0.001)
    assert len(retake.height_split(lab, h, tagged, par, 3, tau=0.02, size=size, min_size_gap=0.001)) == 1
    # too few parents, or the frames' tag rate not low enough by the binomial test (5 tags of 50)
    assert not retake.height_split(lab, h, tagged, par, 3, tau=0.02, min_pairs=26)
    assert not retake.height_split(lab, h, tagged, par, 3, tau=0.02, tag_test=True)


def test_nmi_tails_pressed_in_and_ranks():
    import bench_nmi

    f = np.array([[0.0, 1.0], [1.0, 2.0], [2.0, 3.0], [100.0, 4.0]])
    g = bench_nmi.pressed_tails(f, 2.0)
    # centred on the medians (1.5, 2.5), MADs (1.0, 1.0); the outlier is held within 2 MADs
    assert g[3, 0] == pytest.approx(2.0 * np.tanh(98.5 / 2.0))
    assert g[0, 1] == pytest.approx(2.0 * np.tanh(-1.5 / 2.0))
    assert np.abs(g).max() <= 2.0 + 1e-6
    np.testing.assert_array_equal(bench_nmi.ranks(f), np.array([[0, 0], [1, 1], [2, 2], [3, 3]]) / 4)
    assert bench_nmi.tail_keys([2, 4]) == ("ours_tanh2", "ours_tanh4", "ours_rank")
    assert bench_nmi.tail_keys([]) == ()


def test_nmi_oracle_majority_tags():
    import bench_nmi

    gt = np.array([3, 3, 3, 5, 5, 0, 0, 7])
    tag = np.array([1, 1, 2, 2, 2, 9, 1, 9])
    # part 3 -> tag 1 (2 of 3), part 5 -> 2, part 0 -> a tie of 1 and 9 -> the smaller, 1; part 7 -> 9
    np.testing.assert_array_equal(bench_nmi.majority_tags(gt, tag), [1, 1, 1, 2, 2, 1, 1, 9])

    def naive(gt, tag):
        out = np.empty_like(tag)
        for g in np.unique(gt):
            vals, cnt = np.unique(tag[gt == g], return_counts=True)
            out[gt == g] = vals[np.argmax(cnt)]
        return out

    rng = np.random.default_rng(0)
    for _ in range(5):
        gt, tag = rng.integers(0, 6, 50), rng.integers(10, 14, 50)
        np.testing.assert_array_equal(bench_nmi.majority_tags(gt, tag), naive(gt, tag))


def test_nmi_near_shares_against_a_loop():
    import bench_nmi

    rng = np.random.default_rng(1)
    xn = rng.normal(size=(30, 4))
    gt = rng.integers(0, 4, 30)  # 0: no true part, left out
    deltas = [0.5, 2.0, 8.0]
    got = bench_nmi.near_shares(xn, gt, deltas)
    for d in deltas:
        same = near = both = 0
        for i in range(30):
            for j in range(i + 1, 30):
                if gt[i] == 0 or gt[j] == 0:
                    continue
                n = ((xn[i] - xn[j]) ** 2).sum() <= d
                s = gt[i] == gt[j]
                same += s
                near += n
                both += s and n
        assert got[f"recall{d:g}"] == pytest.approx(both / same)
        assert got[f"precision{d:g}"] == pytest.approx(both / near)
    z = {"x": np.arange(2 * 14 + 2 * 5, dtype=float).reshape(2, 19), "lfd": np.zeros((2, 5))}
    # lfd 5 | pca 9 | com 3 | diameter | area: the centre of mass (columns 14-16) left out
    np.testing.assert_array_equal(bench_nmi.near_features(z),
                                  np.delete(z["x"], [14, 15, 16], axis=1))


def test_within_shape_delta_pairs_against_a_loop():
    import bench_nmi

    import partminer.analysis.training as T

    rng = np.random.default_rng(3)
    g1, g2 = rng.normal(size=(40, 3)).astype(np.float32), rng.normal(size=(40, 2)).astype(np.float32)
    shape_of = np.sort(rng.integers(0, 5, 40))
    exclude = np.zeros(40, bool)
    exclude[[0, 7]] = True
    before = T.NearRelation
    with bench_nmi.within_shape_delta(1.0):
        rel = T.NearRelation([g1, g2], 6.0, exclude, shape_of)
    assert T.NearRelation is before
    got = {(int(a), int(b)) for a, b in zip(rel._i, rel._j)}
    want = set()
    for i in range(40):
        for j in range(i + 1, 40):
            if exclude[i] or exclude[j]:
                continue
            d2 = ((g1[i] - g1[j]) ** 2).sum() + ((g2[i] - g2[j]) ** 2).sum()
            if d2 <= (1.0 if shape_of[i] == shape_of[j] else 6.0):
                want.add((i, j))
    assert got == want and len(want) > 20
    # each shape's slice of the pairs is still where restrict looks for it
    for s in range(5):
        idx = np.flatnonzero(shape_of == s)
        local = rel.restrict(np.array([s]), idx)
        assert {(int(idx[a]), int(idx[b])) for a, b in local} == {p for p in want if shape_of[p[0]] == s == shape_of[p[1]]}


def test_term_balance_ec_gradient_against_a_loop():
    """bench_term_balance's Ec column: a node's gradient of λc·ec_scale·Σ_k p_k‖f − c_k‖₁ is
    λc·ec_scale·Σ_k p_k·sign(f − c_k) per coordinate; its L1 norm, averaged per kind, equals
    that loop over the fitted model's nodes, and every kind is counted."""
    import warnings

    import bench_term_balance as tb

    from _analysis_toy import TOY_TAGS, toy_repository
    from partminer.analysis.em import PartAnalyzer, check_part_inputs

    feats, si, par, tg, _ = toy_repository(12, seed=0)
    a = PartAnalyzer(n_clusters=4, random_state=0, n_epochs=2, n_pairs=500, ec_scale=3.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a.fit(feats, si, par, tg, TOY_TAGS, category="toy")
    f_, si_, par_, tg_, _ = check_part_inputs(feats, si, par, tg)
    hidden = np.zeros(len(par_), bool)
    hidden[np.flatnonzero((tg_ < 0) & (par_ >= 0))[:3]] = True
    got = tb.term_gradients(a, f_, si_, par_, tg_, hidden, n_batches=1)
    fx = a.transform(feats).astype(np.float64)
    C = np.asarray(a.cluster_centers_, np.float64)
    P = np.asarray(a.proba_)
    nodes = np.flatnonzero(par_ >= 0)  # 12 shapes: one batch of 50 holds them all
    norm = {i: np.abs(0.1 * 3.0 * (P[i][:, None] * np.sign(fx[i] - C)).sum(0)).sum() for i in nodes}
    for kind, m in (("hidden", hidden), ("untagged", (tg_ < 0) & ~hidden), ("tagged", tg_ >= 0)):
        sel = [i for i in nodes if m[i]]
        assert got[kind]["n"] == len(sel) > 0
        assert got[kind]["c"] == pytest.approx(np.mean([norm[i] for i in sel]), rel=1e-4)
    assert got["tagged"]["s"] > 0 and got["tagged"]["d"] >= 0


def test_polish_moves_only_f_towards_the_frozen_centres_and_paired_restores_it():
    """bench_polish: with Ec alone (no pairs) and p, centres frozen, a pass lowers the fit's
    Ec = Σ_i Σ_k p_ik‖f_i − c_k‖₁ on the captured rows; it changes f and nothing the fit took
    (p, labels, centres, the tree); zero epochs change nothing; ``paired`` scores every
    variant from the fitted network and leaves the model as the fit made it."""
    import warnings

    import bench_polish as bp

    from _analysis_toy import TOY_TAGS, toy_repository
    from partminer.analysis.em import PartAnalyzer

    feats, si, par, tg, _ = toy_repository(12, seed=0)
    a = PartAnalyzer(n_clusters=4, random_state=0, n_epochs=2, n_pairs=500)
    cap: dict = {}
    with warnings.catch_warnings(), bp.capture_fit(cap):
        warnings.simplefilter("ignore")
        a.fit(feats, si, par, tg, TOY_TAGS, category="toy")
    from partminer.analysis import em
    from partminer.analysis.training import fit_em

    assert em.fit_em is fit_em  # the capture is undone
    assert np.array_equal(cap["proba"], a.proba_) and len(cap["si"]) == len(si)
    C = np.asarray(a.cluster_centers_, np.float64)
    nonroot = cap["par"] >= 0

    def ec():
        fx = a.transform(cap["feats"]).astype(np.float64)
        d = np.abs(fx[:, None, :] - C[None]).sum(2)
        return float((cap["proba"][nonroot] * d[nonroot]).sum())

    f0, ec0 = a.transform(feats), ec()
    before = (a.proba_.copy(), a.labels_.copy(), C.copy(), a.hierarchy_.parent.copy())
    bp.polish(a, cap, ec_scale=1.0, epochs=0)
    assert np.array_equal(a.transform(feats), f0)
    ecs = []
    for _ in range(3):  # at a small step every pass lowers Ec
        bp.polish(a, cap, ec_scale=100.0, epochs=1, pairs=False, lr=1e-5)
        ecs.append(ec())
    assert ec0 > ecs[0] > ecs[1] > ecs[2]
    assert not np.allclose(a.transform(feats), f0)
    after = (a.proba_, a.labels_, np.asarray(a.cluster_centers_, np.float64), a.hierarchy_.parent)
    assert all(np.array_equal(x, y) for x, y in zip(before, after))
    a2 = PartAnalyzer(n_clusters=4, random_state=0, n_epochs=2, n_pairs=500)
    cap2: dict = {}
    with warnings.catch_warnings(), bp.capture_fit(cap2):
        warnings.simplefilter("ignore")
        a2.fit(feats, si, par, tg, TOY_TAGS, category="toy")
    g0 = a2.transform(feats)
    got = bp.paired(a2, cap2, lambda m: float(np.abs(m.transform(feats) - g0).sum()),
                    {"none": {"ec_scale": 1.0, "epochs": 0}, "one": {"ec_scale": 10.0, "epochs": 1}})
    assert got["base"] == 0.0 and got["none"] == 0.0 and got["one"] > 0.0
    assert np.array_equal(a2.transform(feats), g0)


@pytest.mark.parametrize("cap", [np.inf, 60.0])
def test_cross_pairs_mutual_neighbours_against_brute_force(cap):
    """bench_cross_pairs: with complete neighbour lists the vectorised mutual nearest
    neighbours across shapes are exactly the brute-force ones; the same-part pair count of
    different shapes equals a loop over pairs."""
    import bench_cross_pairs as cp

    rng = np.random.default_rng(3)
    x = rng.normal(size=(36, 40))
    shape = np.repeat(np.arange(6), 6)
    rng.shuffle(shape)
    nb, d2 = cp.knn_other_shapes(x, shape, k=35)
    got = cp.mutual_pairs(nb, d2, shape, cap)
    want = cp.mutual_pairs_naive(x, shape, cap)
    assert len(want) > 0
    assert np.array_equal(got[np.lexsort((got[:, 1], got[:, 0]))], want)
    gt = rng.integers(1, 4, 36)
    loop = sum(1 for i in range(36) for j in range(i + 1, 36) if shape[i] != shape[j] and gt[i] == gt[j])
    assert cp.cross_shape_same_pairs(gt, shape) == loop
