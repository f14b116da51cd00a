"""A toy part repository with known hierarchy and tags (array level), shared by the analysis tests."""

from __future__ import annotations

import numpy as np

#: type -> (parent type, tag or None, count per shape); type 0 is the root
TOY_TYPES = {
    1: (0, "body", 1),
    2: (1, None, 1),      # spoiler: never named
    3: (0, "wheel", 4),
    4: (3, "hub", 1),     # one hub under every wheel
}
TOY_TAGS = ["body", "wheel", "hub"]
DIMS = {"lfd": 12, "pca": 9, "com": 3, "diameter": 1, "area": 1}


def toy_repository(n_shapes=40, tag_rate=0.5, noise=0.03, seed=0):
    """Return features, shape_index, parent, tags, node_type (all (N,) arrays, dict of groups)."""
    rng = np.random.default_rng(seed)
    proto_rng = np.random.default_rng(1234)
    protos = {t: {g: proto_rng.normal(0, 1, d) for g, d in DIMS.items()} for t in range(5)}
    rows = {g: [] for g in DIMS}
    si, par, tags, typ = [], [], [], []

    def add(s, t, p, com_shift):
        i = len(si)
        for g, d in DIMS.items():
            v = protos[t][g] + rng.normal(0, noise, d)
            if g == "com":
                v = v + com_shift
            rows[g].append(v)
        si.append(s)
        par.append(p)
        typ.append(t)
        name = TOY_TYPES[t][1] if t else None
        tagged = name is not None and rng.random() < tag_rate
        tags.append(TOY_TAGS.index(name) if tagged else -1)
        return i

    for s in range(n_shapes):
        r = add(s, 0, -1, 0.0)
        b = add(s, 1, r, 0.0)
        add(s, 2, b, 0.0)
        for w in range(4):
            shift = np.array([(-1) ** w, 0, (-1) ** (w // 2)]) * 0.4
            wi = add(s, 3, r, shift)
            add(s, 4, wi, shift)
    feats = {g: np.asarray(v, np.float32) for g, v in rows.items()}
    return feats, np.array(si), np.array(par), np.array(tags), np.array(typ)


def fit_toy(data, tag_names, n_clusters=3, **params):
    """A PartAnalyzer fitted as the post-fit rules' tests fit it (6 epochs, 2,000 pairs, seed
    0) on ``data`` = (features, shape_index, parent, tags, kind), convergence warnings muted;
    ``params``: the rule under test."""
    import warnings

    from partminer.analysis.em import PartAnalyzer
    from partminer.errors import ConvergenceWarning

    feats, si, par, tg, _ = data
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return PartAnalyzer(n_clusters=n_clusters, n_epochs=6, n_pairs=2000, random_state=0,
                            **params).fit(feats, si, par, tg, list(tag_names))


class PrototypeRepository:
    """Nodes whose features are a prototype of their kind (one normal draw per kind and
    feature group) plus normal noise: the toy repositories of the post-fit rules' tests."""

    def __init__(self, kinds, seed=0, proto_seed=50, noise=0.02):
        self.rng = np.random.default_rng(seed)
        proto_rng = np.random.default_rng(proto_seed)
        self.proto = {t: {g: proto_rng.normal(0, 1, d) for g, d in DIMS.items()} for t in kinds}
        self.noise = noise
        self.rows = {g: [] for g in DIMS}
        self.si, self.par, self.tags, self.kind = [], [], [], []

    def add(self, shape, kind, parent, tag, proto=None, com=None, diameter=None):
        """Append a node of ``kind`` (features of ``proto``, default ``kind``; its centre of
        mass ``com`` and its ``diameter`` instead of the prototype's when given); its index."""
        given = {"com": com, "diameter": None if diameter is None else [diameter]}
        for g, d in DIMS.items():
            own = given.get(g)
            base = self.proto[proto or kind][g] if own is None else np.asarray(own, float)
            self.rows[g].append(base + self.rng.normal(0, self.noise, d))
        self.si.append(shape)
        self.par.append(parent)
        self.tags.append(tag)
        self.kind.append(kind)
        return len(self.si) - 1

    def arrays(self):
        """(features, shape_index, parent, tags, kind)."""
        feats = {g: np.asarray(v, np.float32) for g, v in self.rows.items()}
        return (feats, np.array(self.si), np.array(self.par), np.array(self.tags),
                np.array(self.kind))


def random_labeled_forest(rng, n_shapes=6, n_labels=4, sizes=(2, 12)):
    """``(label, parent, shape)`` of random trees, one per shape: every non-root node hangs
    from an earlier node of its shape and has a label in 1..n_labels-1 or -1 (a left-out
    node); roots have label 0. ``sizes``: the range of nodes per shape."""
    par, lab, si = [], [], []
    for s in range(n_shapes):
        base = len(par)
        par.append(-1)
        lab.append(0)
        si.append(s)
        for j in range(1, int(rng.integers(*sizes))):
            par.append(base + int(rng.integers(0, j)))
            lab.append(int(rng.integers(-1, n_labels)) or 1)
            si.append(s)
    return np.array(lab), np.array(par), np.array(si)


def load_as_saved_before(folder, rule: str, plain):
    """The model saved in ``folder``, loaded as if saved before its post-fit ``rule``
    (``"sibling"``, ``"height"``) existed: ``<rule>_split`` gone from its config,
    ``<rule>_splits`` from its record, and the hierarchy of ``plain`` (a fit without the
    rule) in place of its own."""
    import json
    from pathlib import Path

    from partminer.analysis.em import PartAnalyzer

    path = Path(folder) / "model.json"
    meta = json.loads(path.read_text())
    del meta["config"][f"{rule}_split"], meta[f"{rule}_splits"]
    meta["hierarchy"] = plain.hierarchy_.to_dict()
    path.write_text(json.dumps(meta))
    return PartAnalyzer.load(folder)
