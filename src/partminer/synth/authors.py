"""Authors: who made each synthetic shape, and the habits that turn parts into a messy scene graph.

Every shape is made by one author of a per-category population whose sizes are heavy-tailed (a
few authors make many shapes, most make a handful). An author has habits:

* **naming** -- canonical English words, synonyms, side qualifiers and numbering in the author's
  own style (``Wheel_FL``, ``RightTire``, ``wheel.003``), Spanish/German/French words,
  misspellings, the generic names of the author's modelling tool (``Mesh.012``, ``Box01``,
  ``polySurface12``, ``Group#3``, ``Object_7``), blank names, wrong names, names only on groups;
* **hierarchy** -- flat (every piece under the root), partly grouped, deep and canonical, wrapper
  nodes above the object (``RootNode``, ``Sketchfab_model``, ``Scene``), groups that cut across
  the canonical hierarchy (``Left``, ``front_parts``), cameras and lights exported as nodes;
* **granularity** -- a part's children merged into it (a wheel not split into tire and rim),
  children absorbed by their parent (windows part of the body), one node per connected component
  instead of one per part.

How often a tag is named is calibrated, not left to chance: :func:`carried_tags` decides for
shape ``i`` which tags it carries (has at least one node whose name maps to the tag through the
category's dictionary) so that, over any run of consecutive indices, the fraction of shapes per
tag matches the noise preset's target -- for ``paper``, Table ``tab:labelfrequency`` "Init". The
decision is a Gaussian copula of a per-shape naming rank (shared by all tags of the shape, so
tags co-occur as with diligent real authors) and a per-tag term; both come from Kronecker
low-discrepancy sequences in the shape index, so the realised fractions are within about a point
of the target already at a few hundred shapes. The naming step then enforces the decision: names
of carried tags are checked with :meth:`~partminer.tags.TagDictionary.tag_of`, and any other name
that would map to a tag the shape does not carry is replaced by a generic one.
"""

from __future__ import annotations

import logging
import zlib
from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr, ndtri

from .grammar import CategoryGrammar

log = logging.getLogger(__name__)

N_AUTHORS = 300
SOFTWARE = ("blender", "max", "maya", "sketchup", "generic")
CASES = ("lower", "title", "upper", "camel", "snake_title")
QUALIFIER_STYLES = ("suffix", "prefix", "number", "none")
WRAPPERS = (
    (),
    ("RootNode",),
    ("Sketchfab_model", "root", "GLTF_SceneRootNode"),
    ("Scene",),
    ("Scene", "RootNode"),
    ("{model}.fbx", "RootNode"),
    ("Collada visual scene group",),
)
QUAL_WORDS = {  # short qualifier -> words
    "FL": ("front", "left"), "FR": ("front", "right"), "RL": ("rear", "left"), "RR": ("rear", "right"),
    "BL": ("back", "left"), "BR": ("back", "right"), "L": ("left",), "R": ("right",),
    "front": ("front",), "rear": ("rear",), "left": ("left",), "right": ("right",),
}
FOREIGN_QUAL = {
    "es": {"left": "izquierda", "right": "derecha", "front": "delantera", "rear": "trasera", "back": "trasera"},
    "de": {"left": "links", "right": "rechts", "front": "vorne", "rear": "hinten", "back": "hinten"},
    "fr": {"left": "gauche", "right": "droite", "front": "avant", "rear": "arriere", "back": "arriere"},
}
CROSS_NAMES = {"x": (("left", "left_side", "Links", "L_parts"), ("right", "right_side", "Rechts", "R_parts")),
               "z": (("front", "front_parts", "Front", "nose"), ("rear", "back_parts", "Rear", "tail_end"))}
EXTRA_NODES = ("Camera", "Light", "Lamp", "Sun", "Camera.001", "Point Light", "Spot")

#: noise presets: how each habit is scaled (documented in docs/synth.md)
PRESETS = {
    "clean": dict(carry=None, diligence=1.0, cross=0.0, merge=0.0, absorb=0.0, per_component=0.0, misspell=0.0,
                  blank=0.0, wrong=0.0, foreign=0.0, wrappers=0.0, extras=0.0, unconstrained_wrong=0.0, soup=0.0),
    "paper": dict(carry=1.0, diligence=None, cross=1.0, merge=1.0, absorb=1.0, per_component=1.0, misspell=1.0,
                  blank=1.0, wrong=1.0, foreign=1.0, wrappers=1.0, extras=1.0, unconstrained_wrong=0.0, soup=1.0),
    "hard": dict(carry=0.5, diligence=0.6, cross=2.0, merge=1.5, absorb=1.5, per_component=1.6, misspell=2.0,
                 blank=1.5, wrong=2.0, foreign=1.5, wrappers=1.2, extras=2.0, unconstrained_wrong=0.003, soup=1.5),
}
RHO = 0.5  # copula correlation between the tags of one shape


def category_key(category: str) -> int:
    """A stable 32-bit number for a category name (seeds must not depend on Python's hash)."""
    return zlib.crc32(category.encode())


@dataclass(frozen=True)
class Author:
    """The habits of one author (probabilities are per node or per part unless noted)."""

    id: int
    weight: float  #: share of the category's shapes
    diligence: float  #: 0..1; diligent authors name, group and split more
    language: str  #: "en", "es", "de", "fr"
    english_mix: float  #: a foreign author's chance to use English for one name
    software: str  #: decides the generic names
    case: str
    qualifier_style: str
    hierarchy: str  #: "flat", "partial", "deep"
    wrappers: tuple
    cross: float  #: chance of a cross-cutting group
    merge: float  #: chance that an inner part is one node (children merged into it)
    absorb: float  #: chance that a child part is absorbed by its parent (windows part of the body)
    per_component: float  #: chance that a multi-component part gets one node per component
    group_same: float  #: chance that sibling instances of one part get a plural group node
    group_names_only: bool  #: names only on groups; leaves get generic names
    named: float  #: chance that a part without a carried tag still gets a real word
    misspell: float
    blank: float
    wrong: float
    extras: float  #: chance of camera/light nodes
    res: float  #: resolution preference (face counts)
    single: float  #: chance that a shape without carried tags is exported as one mesh node
    soup: float  #: chance that a shape is exported as a cracked "polygon soup" (many tiny components)
    patch: float  #: mean faces per patch of such a soup
    separator: str


def make_authors(category: str, seed: int, preset: str = "paper") -> list[Author]:
    """The author population of a category (deterministic in ``(seed, category, preset)``).

    Shares are heavy-tailed (Pareto, shape 1.1): a few authors make a large share of the shapes.
    """
    pr = PRESETS[preset]
    rng = np.random.default_rng([seed, category_key(category), 7])
    w = rng.pareto(1.1, N_AUTHORS) + 0.05
    w = w / w.sum()
    out = []
    for a in range(N_AUTHORS):  # a few hundred authors, not per shape
        d = float(rng.beta(0.9, 1.1))
        if pr["diligence"] is not None:
            d = 1.0 if pr["diligence"] == 1.0 else d * pr["diligence"]
        lang = "en" if rng.random() >= 0.28 * pr["foreign"] else str(rng.choice(["es", "de", "fr"]))
        h = rng.random()
        hierarchy = "deep" if h < 0.15 + 0.6 * d else ("flat" if h < 0.15 + 0.6 * d + 0.55 * (1 - d) else "partial")
        if preset == "clean":
            hierarchy = "deep"
        wr = WRAPPERS[int(rng.integers(1, len(WRAPPERS)))] if rng.random() < 0.45 * pr["wrappers"] else ()
        out.append(Author(
            id=a, weight=float(w[a]), diligence=d, language=lang, english_mix=float(rng.uniform(0.05, 0.4)),
            software=str(rng.choice(SOFTWARE, p=[0.3, 0.25, 0.2, 0.15, 0.1])),
            case=str(rng.choice(CASES)), qualifier_style=str(rng.choice(QUALIFIER_STYLES, p=[0.35, 0.25, 0.3, 0.1])),
            hierarchy=hierarchy, wrappers=wr,
            cross=min(1.0, (0.03 + 0.2 * (1 - d)) * pr["cross"]),
            merge=min(1.0, 0.45 * (1 - d) * pr["merge"]),
            absorb=min(1.0, (0.05 + 0.35 * (1 - d)) * pr["absorb"]),
            per_component=min(1.0, (0.05 + 0.4 * (1 - d)) * pr["per_component"]),
            group_same=float(rng.uniform(0.1, 0.7)) if preset != "clean" else 0.5,
            group_names_only=bool(rng.random() < 0.15 * pr["wrong"]),
            named=0.1 + 0.8 * d if preset != "clean" else 1.0,
            misspell=min(1.0, (0.02 + 0.1 * (1 - d)) * pr["misspell"]),
            blank=min(1.0, 0.12 * (1 - d) * pr["blank"]),
            wrong=min(1.0, 0.03 * pr["wrong"]),
            extras=min(1.0, 0.15 * pr["extras"]),
            res=float(np.exp(rng.normal(0, 0.45))),
            single=min(1.0, 0.25 * (1 - d) * pr["merge"]), soup=min(1.0, 0.45 * pr["soup"]), patch=float(np.exp(rng.normal(np.log(6.0), 0.8))),
            separator=str(rng.choice(["_", "", "-", " ", "."], p=[0.45, 0.25, 0.1, 0.1, 0.1])),
        ))
    return out


# ---------------------------------------------------------------------------- calibration
_PRIMES = (2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37, 41, 43, 47, 53, 59, 61, 67, 71)


def _kronecker(index: int, k: int, offset: float) -> float:
    a = np.sqrt(_PRIMES[k % len(_PRIMES)]) * (1 + k // len(_PRIMES))
    return float((offset + index * a) % 1.0)


def naming_rank(category: str, seed: int, index: int) -> float:
    """The shape's naming rank in [0, 1): small = a diligent author, many tags named."""
    off = np.random.default_rng([seed, category_key(category), 11]).random(1 + 32)
    return min(max(_kronecker(index, 0, off[0]), 1e-6), 1 - 1e-6)


def carried_tags(grammar: CategoryGrammar, seed: int, index: int, preset: str = "paper") -> set[str] | None:
    """Which tags shape ``index`` carries (``None`` for the clean preset: every present tag).

    ``P(tag)`` equals the preset's target (``paper``: the Init column; ``hard``: half of it)
    over any run of indices, up to the discrepancy of a 2-D Kronecker sequence.
    """
    scale = PRESETS[preset]["carry"]
    if scale is None:
        return None
    off = np.random.default_rng([seed, category_key(grammar.name), 11]).random(1 + 32)
    r = naming_rank(grammar.name, seed, index)
    z = ndtri(r)
    out = set()
    for k, tag in enumerate(grammar.init):  # a handful of tags
        e = min(max(_kronecker(index, k + 1, off[k + 1]), 1e-6), 1 - 1e-6)
        lat = np.sqrt(RHO) * z + np.sqrt(1 - RHO) * ndtri(e)
        if ndtr(lat) < scale * grammar.init[tag] / 100.0:
            out.add(tag)
    return out


def pick_author(authors: list[Author], rank: float) -> Author:
    """The author of a shape: authors ordered by diligence, chosen by the shape's naming rank."""
    order = sorted(authors, key=lambda a: -a.diligence)
    cum = np.cumsum([a.weight for a in order])
    return order[int(min(np.searchsorted(cum, rank * cum[-1]), len(order) - 1))]


# ---------------------------------------------------------------------------- names
class Namer:
    """Makes the names of one shape in its author's style."""

    def __init__(self, author: Author, grammar: CategoryGrammar, rng: np.random.Generator, dictionary, carried):
        self.a = author
        self.g = grammar
        self.rng = rng
        self.dict = dictionary
        self.carried = carried
        self.counter = int(rng.integers(0, 40))
        self.gcounter = int(rng.integers(1, 9))

    # ------------------------------------------------------------------ styling
    def style(self, words: list[str], qualifier: str | None = None, number: int | None = None) -> str:
        """Join words in the author's case and separator, with a side qualifier or a number."""
        a = self.a
        ws = [w for part in words for w in part.split()]
        qual = list(QUAL_WORDS.get(qualifier, (qualifier,))) if qualifier else []
        if a.language != "en" and qual:
            qual = [FOREIGN_QUAL[a.language].get(q, q) for q in qual]
        qs = a.qualifier_style
        if qualifier and qs == "prefix":
            ws = qual + ws
        elif qualifier and qs == "suffix":
            ws = ws + ([qualifier] if qualifier in QUAL_WORDS and len(qualifier) <= 2 else qual)
        elif qualifier and qs == "number" and number is None:
            number = int(self.rng.integers(1, 9))
        if a.case == "camel" or a.separator == "":
            s = "".join(w[:1].upper() + w[1:] for w in ws)
        else:
            sep = a.separator if a.separator != "." else "_"
            if a.case == "upper":
                s = sep.join(w.upper() for w in ws)
            elif a.case in ("title", "snake_title"):
                s = sep.join(w[:1].upper() + w[1:] for w in ws)
            else:
                s = sep.join(ws)
        if number is not None:
            fmt = ("{}.{:03d}", "{}_{}", "{}{:02d}", "{} {}")[self.a.id % 4]
            s = fmt.format(s, number)
        return s

    def misspell(self, word: str) -> str:
        """One random edit: swap, drop, double or replace a letter."""
        if len(word) < 4:
            return word + word[-1]
        i = int(self.rng.integers(1, len(word) - 1))
        op = int(self.rng.integers(0, 4))
        if op == 0:
            return word[:i] + word[i + 1] + word[i] + word[i + 2:]
        if op == 1:
            return word[:i] + word[i + 1:]
        if op == 2:
            return word[:i] + word[i] + word[i:]
        return word[:i] + "aeiou"[int(self.rng.integers(0, 5))] + word[i + 1:]

    def generic(self, group: bool = False, label: str | None = None) -> str | None:
        """A modelling tool's default name (``Mesh.012``, ``Box01``, ``polySurface12``, ``Group#3``)."""
        sw = self.a.software
        if group:
            self.gcounter += 1
            k = self.gcounter
            return {"blender": f"Empty.{k:03d}", "max": f"Group{k:02d}", "maya": f"group{k}",
                    "sketchup": f"Group#{k}", "generic": f"node_{k}"}[sw]
        self.counter += int(self.rng.integers(1, 4))
        k = self.counter
        if sw == "blender":
            return f"{['Cube', 'Cylinder', 'Mesh', 'Plane', 'Sphere', 'Circle'][k % 6]}.{k:03d}"
        if sw == "max":
            return f"{['Box', 'Cylinder', 'Object', 'Line', 'Sphere'][k % 5]}{k:02d}"
        if sw == "maya":
            return f"{['polySurface', 'pCube', 'pCylinder', 'polySurface'][k % 4]}{k}"
        if sw == "sketchup":
            return f"{['Group', 'Component', 'Group'][k % 3]}#{k}"
        return f"{['Object', 'mesh', 'geometry', 'Object'][k % 4]}_{k}"

    def part_name(self, label: str, qualifier: str | None, number: int | None, kind: str = "unit") -> str | None:
        """The name of a node holding (instances of) part ``label``.

        ``kind`` is "unit" (one instance), "group" (several instances), or "component".
        """
        a, rng, pdef = self.a, self.rng, self.g.part(label)
        tag = pdef.tag
        carried = self.carried is None or (tag is not None and tag in self.carried)
        if pdef.never_named:
            return None if rng.random() < a.blank else self.generic(group=kind == "group")
        if kind == "component" and rng.random() < 0.7:
            return self.generic()
        if a.group_names_only and kind != "group":
            return self.generic()
        if rng.random() < a.blank:
            return None
        # does this author give a real word here?
        p_word = max(0.9, a.named) if (tag is not None and carried) else a.named
        if rng.random() >= p_word:
            return self.generic(group=kind == "group")
        foreign = a.language != "en" and rng.random() >= a.english_mix
        if foreign and pdef.foreign.get(a.language):
            words = [str(rng.choice(pdef.foreign[a.language]))]
        else:
            n = len(pdef.names)
            k = 0 if (self.carried is None or rng.random() < 0.55) else int(rng.integers(0, n))  # canonical first
            words = [pdef.names[k]]
        if rng.random() < a.misspell:
            words = [self.misspell(words[0].replace(" ", ""))]
        if kind == "group" and not words[0].endswith("s") and rng.random() < 0.6:
            words = [words[0] + "s"]
        if kind == "component":
            number = number if number is not None else int(rng.integers(1, 20))
        return self.style(words, qualifier if kind != "group" else None, number)

    def carried_name(self, label: str, qualifier: str | None) -> str:
        """A name that maps to the tag of ``label`` (tried in the author's style, then plain)."""
        pdef = self.g.part(label)
        for _ in range(6):
            words = [pdef.names[int(self.rng.integers(0, len(pdef.names)))]]
            s = self.style(words, qualifier)
            if self.dict.tag_of(s) == pdef.tag:
                return s
        return pdef.tag
