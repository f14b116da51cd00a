"""The canonical part hierarchy (Sec. 4.3): container, and its construction from the
parent-child matrix M.

:class:`CanonicalHierarchy` is what the part-based analysis hands to segmentation: one label per
canonical part (label 0 is always ``root``, the whole object), each with exactly one parent (the
paper's assumption, Sec. 3), the tags matched to clusters, and the tree distance ``td`` used by the
MRF pairwise term (Eq. ``eqn:mrfseg``).
"""

from __future__ import annotations

import json
from functools import cached_property
from pathlib import Path

import numpy as np

from ..errors import ValidationError

ROOT = "root"


class CanonicalHierarchy:
    """A labeled rooted tree over canonical part labels.

    Parameters
    ----------
    labels : list of str
        ``labels[0]`` must be ``"root"``. Tags (``wheel``) or generic ``cluster_N`` names.
    parent : (L,) int
        Parent label of every label; ``parent[0] == -1``.
    cluster : (L,) int, optional
        For each label, the EM cluster it came from (``-1`` for the root). Defaults to
        ``label - 1``.
    """

    def __init__(self, labels, parent, cluster=None):
        self.labels = [str(x) for x in labels]
        self.parent = np.asarray(parent, dtype=np.int64).reshape(-1)
        if cluster is None:
            cluster = np.arange(len(self.labels)) - 1
        self.cluster = np.asarray(cluster, dtype=np.int64).reshape(-1)
        self.validate()

    def __repr__(self) -> str:
        return f"CanonicalHierarchy({len(self.labels)} labels, {len(self.leaves)} leaves)"

    def __eq__(self, other) -> bool:
        return (
            isinstance(other, CanonicalHierarchy)
            and self.labels == other.labels
            and np.array_equal(self.parent, other.parent)
            and np.array_equal(self.cluster, other.cluster)
        )

    # ------------------------------------------------------------------ checks
    def validate(self) -> None:
        problems = []
        L = len(self.labels)
        if L == 0 or self.labels[0] != ROOT:
            problems.append(f"label 0 must be {ROOT!r}")
        if len(self.parent) != L:
            problems.append(f"parent has {len(self.parent)} entries for {L} labels")
        if len(self.cluster) != L:
            problems.append(f"cluster has {len(self.cluster)} entries for {L} labels")
        if len(set(self.labels)) != L:
            dup = sorted({x for x in self.labels if self.labels.count(x) > 1})
            problems.append(f"duplicate labels {dup}")
        if not problems:
            if self.parent[0] != -1 or (self.parent[1:] < 0).any() or (self.parent >= L).any():
                problems.append("parent[0] must be -1 and every other parent a valid label")
            else:
                for i in range(L):  # every label reaches the root without a cycle
                    seen, j = set(), i
                    while j != 0:
                        if j in seen:
                            problems.append(f"cycle through label {self.labels[j]!r}")
                            break
                        seen.add(j)
                        j = int(self.parent[j])
                    if problems:
                        break
        if problems:
            raise ValidationError("CanonicalHierarchy", problems)

    # ------------------------------------------------------------------ structure
    @property
    def n_labels(self) -> int:
        return len(self.labels)

    def index(self, label: str) -> int:
        try:
            return self.labels.index(label)
        except ValueError:
            raise KeyError(f"no label {label!r} in the hierarchy; labels are {self.labels}") from None

    def children(self, label: int) -> np.ndarray:
        return np.flatnonzero(self.parent == label)

    @cached_property
    def is_leaf(self) -> np.ndarray:
        leaf = np.ones(self.n_labels, dtype=bool)
        leaf[self.parent[self.parent >= 0]] = False
        return leaf

    @cached_property
    def leaves(self) -> np.ndarray:
        """(nl,) int: leaf labels in index order (the segmentation's label set D)."""
        return np.flatnonzero(self.is_leaf)

    @cached_property
    def depth(self) -> np.ndarray:
        d = np.zeros(self.n_labels, dtype=np.int64)
        for i in range(self.n_labels):
            j = i
            while self.parent[j] >= 0:
                d[i] += 1
                j = int(self.parent[j])
        return d

    def ancestors(self, label: int, include_self: bool = False) -> list[int]:
        """Ancestors from the parent up to the root."""
        out = [label] if include_self else []
        j = int(self.parent[label])
        while j >= 0:
            out.append(j)
            j = int(self.parent[j])
        return out

    def path(self, label: int) -> list[str]:
        """Label names from the root down to ``label``."""
        return [self.labels[i] for i in reversed(self.ancestors(label, include_self=True))]

    @cached_property
    def ancestor_matrix(self) -> np.ndarray:
        """(L, L) bool: ``A[b, a]`` True when ``b`` is ``a`` or an ancestor of ``a``."""
        L = self.n_labels
        a = np.zeros((L, L), dtype=bool)
        for i in range(L):
            a[self.ancestors(i, include_self=True), i] = True
        return a

    @cached_property
    def td(self) -> np.ndarray:
        """(L, L) int: tree distance (number of edges between two labels)."""
        A = self.ancestor_matrix.astype(np.int64)
        # depth of the lowest common ancestor = (number of common ancestors) - 1
        common = A.T @ A
        lca_depth = common - 1
        d = self.depth
        return d[:, None] + d[None, :] - 2 * lca_depth

    def ancestor_at_depth(self, label: np.ndarray, depth: int) -> np.ndarray:
        """Ancestor of each label at ``depth`` (the label itself when it is shallower)."""
        label = np.asarray(label, dtype=np.int64)
        table = np.arange(self.n_labels)
        for i in range(self.n_labels):
            anc = list(reversed(self.ancestors(i, include_self=True)))  # root .. i
            table[i] = anc[min(depth, len(anc) - 1)]
        return table[label]

    # ------------------------------------------------------------------ I/O
    def to_dict(self) -> dict:
        return {"labels": self.labels, "parent": self.parent.tolist(), "cluster": self.cluster.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> CanonicalHierarchy:
        return cls(d["labels"], d["parent"], d.get("cluster"))

    def save(self, path: str | Path) -> None:
        from ..runinfo import atomic_write_json

        atomic_write_json(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> CanonicalHierarchy:
        return cls.from_dict(json.loads(Path(path).read_text()))

    def describe(self, counts: dict[str, int] | None = None) -> str:
        """Indented text rendering; ``counts`` adds "(N parts)" after each label."""
        lines = []

        def rec(i, indent):
            c = f"  ({counts.get(self.labels[i], 0)} parts)" if counts is not None else ""
            lines.append("  " * indent + self.labels[i] + c)
            for ch in self.children(i):
                rec(int(ch), indent + 1)

        rec(0, 0)
        return "\n".join(lines)
