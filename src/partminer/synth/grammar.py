"""Part grammars: the ground-truth part hierarchy of a category and the builder that realises it.

A :class:`CategoryGrammar` lists the category's canonical parts (:class:`PartDef`): each has a
ground-truth label, a parent label (the canonical hierarchy, handed to evaluation as a
:class:`~partminer.analysis.hierarchy.CanonicalHierarchy`), the dictionary tag it carries (the
tags of the paper's Table ``tab:labelfrequency``), a presence probability, a multiplicity, and the
words artists use for it (English names, foreign words; an empty list marks a part that authors
never name, so that the discovery of unnamed clusters can be measured). Structural variants
(four-legged vs swivel chairs, jet vs propeller airplanes) are named choices with probabilities.

The geometry of a category is a procedural ``build(builder)`` function (``synth/categories/``):
it asks the :class:`Builder` whether optional parts are present and which variant to use, and adds
*part instances* (a label, a parent instance, a side qualifier such as ``FL``) with one or more
connected components each. Inner labels own no geometry; every face belongs to exactly one leaf
instance, so every face has exactly one ground-truth leaf label.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .geometry import Component

log = logging.getLogger(__name__)

LANGUAGES = ("es", "de", "fr")


@dataclass(frozen=True)
class PartDef:
    """One canonical part of a category.

    Attributes
    ----------
    label : str
        Ground-truth label (unique in the category).
    parent : str
        Parent label, ``"root"`` for a top-level part.
    tag : str or None
        The dictionary tag (Table ``tab:labelfrequency``) this part carries.
    presence : float
        Probability that a shape has the part (given its variant allows it).
    count : str
        Multiplicity, for the description (``"4"``, ``"2-6"``, ``"rows of 2x(6-12)"``).
    names : tuple of str
        English words authors use for the part, the canonical one first; empty: never named.
    foreign : dict of str to tuple of str
        Words in Spanish (``es``), German (``de``), French (``fr``).
    variant : str or None
        ``"key=option"``: the part exists only under that structural variant.
    """

    label: str
    parent: str = "root"
    tag: str | None = None
    presence: float = 1.0
    count: str = "1"
    names: tuple[str, ...] = ()
    foreign: dict = field(default_factory=dict)
    variant: str | None = None

    @property
    def never_named(self) -> bool:
        return not self.names


@dataclass(frozen=True)
class CategoryGrammar:
    """The ground-truth grammar of one category.

    Attributes
    ----------
    name : str
    parts : tuple of PartDef
        Parents listed before their children.
    init : dict of str to float
        Table ``tab:labelfrequency`` "Init" column: percent of shapes with a node named with the tag.
    variants : dict of str to dict of str to float
        Structural choices and their probabilities.
    build : callable
        ``build(builder) -> None``, the procedural geometry.
    object_names : tuple of str
        Names authors give the whole object (the root node).
    synonyms : dict of str to list of str
        The curated dictionary synonyms per tag (the paper's manual tag dictionary).
    exclude : tuple of str
        Dictionary ``exclude`` entries.
    """

    name: str
    parts: tuple[PartDef, ...]
    init: dict[str, float]
    variants: dict[str, dict[str, float]]
    build: Callable
    object_names: tuple[str, ...]
    synonyms: dict[str, list[str]]
    exclude: tuple[str, ...] = ()

    def __post_init__(self):
        labels = ["root"]
        for p in self.parts:
            if p.label in labels:
                raise ValueError(f"grammar {self.name}: duplicate label {p.label!r}")
            if p.parent not in labels:
                raise ValueError(f"grammar {self.name}: parent {p.parent!r} of {p.label!r} must come first")
            labels.append(p.label)
        tags = {p.tag for p in self.parts if p.tag}
        if set(self.init) != tags:
            raise ValueError(f"grammar {self.name}: init tags {sorted(self.init)} != part tags {sorted(tags)}")
        if sum(p.never_named for p in self.parts) < 2:
            raise ValueError(f"grammar {self.name}: needs at least two never-named parts")

    # ------------------------------------------------------------------ structure
    @property
    def labels(self) -> list[str]:
        return ["root"] + [p.label for p in self.parts]

    def part(self, label: str) -> PartDef:
        for p in self.parts:
            if p.label == label:
                return p
        raise KeyError(f"category {self.name!r} has no part {label!r}")

    @property
    def parent_index(self) -> np.ndarray:
        lab = self.labels
        return np.array([-1] + [lab.index(p.parent) for p in self.parts], dtype=np.int64)

    def hierarchy(self):
        """The ground-truth :class:`~partminer.analysis.hierarchy.CanonicalHierarchy`."""
        from ..analysis.hierarchy import CanonicalHierarchy

        return CanonicalHierarchy(self.labels, self.parent_index, np.arange(len(self.labels)) - 1)

    def tag_label(self, tag: str) -> str:
        """The ground-truth label carrying ``tag``."""
        for p in self.parts:
            if p.tag == tag:
                return p.label
        raise KeyError(tag)

    def descendants(self, label: str) -> list[str]:
        out, frontier = [], [label]
        while frontier:
            x = frontier.pop()
            kids = [p.label for p in self.parts if p.parent == x]
            out += kids
            frontier += kids
        return out

    def ancestors(self, label: str) -> list[str]:
        out = []
        while label != "root":
            label = self.part(label).parent
            out.append(label)
        return out

    def dictionary(self):
        """The category's curated :class:`~partminer.tags.TagDictionary`.

        Read from the shipped ``partminer/data/tags/<category>.yaml`` (a test keeps it equal to
        :meth:`grammar_dictionary`).
        """
        from importlib import resources

        from ..tags import TagDictionary

        res = resources.files("partminer") / "data" / "tags" / f"{self.name}.yaml"
        if res.is_file():
            return TagDictionary.from_yaml(res.read_text())
        return self.grammar_dictionary()

    def grammar_dictionary(self):
        """The dictionary built from :attr:`synonyms` and :attr:`exclude`."""
        from ..tags import TagDictionary

        return TagDictionary(
            {t: {"synonyms": list(s)} for t, s in self.synonyms.items()},
            category=self.name,
            exclude=self.exclude,
        )

    def describe(self) -> str:
        """The grammar as indented text (labels, tags, presence, multiplicity, names)."""
        lines = [f"category {self.name}: variants "
                 + "; ".join(f"{k}: " + ", ".join(f"{o} {p:.2f}" for o, p in v.items())
                             for k, v in self.variants.items())]

        def rec(label, ind):
            for p in self.parts:
                if p.parent != label:
                    continue
                bits = [f"x{p.count}"]
                if p.presence < 1:
                    bits.append(f"p={p.presence:.2f}")
                if p.variant:
                    bits.append(f"only {p.variant}")
                if p.tag:
                    bits.append(f"TAG {p.tag} (Init {self.init[p.tag]:.1f}%)")
                bits.append("never named" if p.never_named else "names: " + ", ".join(p.names[:4]))
                lines.append("  " * ind + f"{p.label}  [" + "; ".join(bits) + "]")
                rec(p.label, ind + 1)

        lines.append("root")
        rec("root", 1)
        return "\n".join(lines)


@dataclass
class Instance:
    """One realised part: a label, its parent instance (-1: the object), side qualifier, components."""

    index: int
    label: str
    parent: int
    qualifier: str | None = None
    components: list[Component] = field(default_factory=list)


class Builder:
    """Collects the part instances of one shape while a category's ``build`` runs.

    Parameters
    ----------
    grammar : CategoryGrammar
    rng : numpy.random.Generator
    res : float
        Resolution factor (segment counts scale with it; face counts roughly with its square).
    forced : set of str
        Labels that must be present (their tag is carried by this shape, see ``authors``).
    carry : dict of str to float
        Carry probability of each tagged label, so presence is adjusted to keep the marginal
        presence at ``PartDef.presence``.
    """

    def __init__(self, grammar: CategoryGrammar, rng: np.random.Generator, res: float = 1.0,
                 forced: set[str] | None = None, carry: dict[str, float] | None = None):
        self.grammar = grammar
        self.rng = rng
        self.res = float(res)
        self.forced = set(forced or ())
        for lab in list(self.forced):
            self.forced.update(a for a in grammar.ancestors(lab) if a != "root")
        self.carry = carry or {}
        self.instances: list[Instance] = []
        self.chosen: dict[str, str] = {}

    # ------------------------------------------------------------------ decisions
    def variant(self, key: str) -> str:
        """Choose a structural variant (an option required by a forced part wins)."""
        if key in self.chosen:
            return self.chosen[key]
        opts = self.grammar.variants[key]
        need = {p.variant.split("=")[1] for p in self.grammar.parts
                if p.variant and p.variant.split("=")[0] == key and p.label in self.forced}
        if need:
            choice = sorted(need)[0]
        else:
            names = list(opts)
            pr = np.array([opts[o] for o in names], float)
            choice = names[int(self.rng.choice(len(names), p=pr / pr.sum()))]
        self.chosen[key] = choice
        return choice

    def present(self, label: str) -> bool:
        """Whether optional part ``label`` exists in this shape (always draws one number)."""
        u = self.rng.random()
        if label in self.forced:
            return True
        p = self.grammar.part(label).presence
        c = self.carry.get(label, 0.0)
        if c > 0 and c < 1:
            p = max(0.0, (p - c) / (1 - c))  # forced shapes already account for c of the presence
        return bool(u < p)

    def seg(self, n: float, lo: int = 3) -> int:
        """A segment count scaled by the resolution factor."""
        return max(lo, int(round(n * self.res)))

    def uniform(self, lo: float, hi: float) -> float:
        return float(self.rng.uniform(lo, hi))

    # ------------------------------------------------------------------ instances
    def part(self, label: str, parent: Instance | None = None, qualifier: str | None = None) -> Instance:
        """Add an instance of ``label`` (its grammar parent must be ``parent``'s label)."""
        pdef = self.grammar.part(label)
        want = "root" if parent is None else parent.label
        if pdef.parent != want:
            raise ValueError(f"{self.grammar.name}: {label!r} must be a child of {pdef.parent!r}, not {want!r}")
        inst = Instance(len(self.instances), label, -1 if parent is None else parent.index, qualifier)
        self.instances.append(inst)
        return inst

    def add(self, inst: Instance, *components: Component) -> Instance:
        """Add connected components to a leaf instance."""
        inst.components.extend(components)
        return inst

    def leaf(self, label: str, parent: Instance | None, *components: Component,
             qualifier: str | None = None) -> Instance:
        return self.add(self.part(label, parent, qualifier), *components)


def check_instances(grammar: CategoryGrammar, instances: list[Instance]) -> None:
    """Raise when instances break the grammar (inner instances with geometry, empty leaves)."""
    has_child = {i.parent for i in instances}
    for i in instances:
        inner = i.index in has_child
        if inner and i.components:
            raise ValueError(f"{grammar.name}: inner instance {i.label!r} owns geometry")
        if not inner and not i.components:
            raise ValueError(f"{grammar.name}: instance {i.label!r} has no geometry and no children")
