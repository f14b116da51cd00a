"""Tag dictionary: from the artists' raw node names to canonical part tags.

The paper (Sec. 6, "Input Data") prescribes, per category, "a list of relevant tags and possible
synonyms": it automatically creates a list of the most-used names of the category and then
manually picks the relevant English nouns. Table ``tab:labelfrequency`` ("Init" column) reports,
for each tag, the percentage of shapes that have at least one scene-graph node with that tag.
This module implements both halves:

* :meth:`TagDictionary.suggest` tokenises every raw name, counts each token by the fraction of
  shapes that have it, drops generic names (``Mesh``, ``Cube``, ``Group``, ``polySurface``, ...)
  and non-part nodes (``Camera``, ``Lamp``, ``Sun``, ...), and returns a dictionary whose YAML
  form (:meth:`TagDictionary.to_yaml`) carries the counts as comments, for a person to edit;
* :meth:`TagDictionary.tag_of` maps one raw name to a tag (or ``None``);
* :func:`apply_tags` fills the ``tag`` column of a workspace's nodes table.

Tokenisation
------------
A raw name is split at CamelCase boundaries, ``_``, ``-``, ``.``, spaces and any other
non-alphanumeric character, and between letters and digits; letters are lower-cased and accents
removed (NFKD). Numbers (``.001``, ``_0``, ``#3``, ``Box01``) are dropped. Words that only say where
a part sits (left/right/front/back/rear/top/bottom, ``L``/``R``/``FL``/``RR``, ... see
:data:`QUALIFIERS`) are set aside as *qualifiers*::

    >>> tokenize("SportsCar_FrontLeftWheel")
    (['sports', 'car', 'wheel'], ['front', 'left'])
    >>> tokenize("Cop _SUV_BackWheels")
    (['cop', 'suv', 'wheels'], ['back'])

Matching rule (:meth:`TagDictionary.tag_of`)
---------------------------------------------
1. Candidates are the words of the name (qualifiers included, numbers not) and the
   concatenations of 2 or 3 adjacent words (``"back pillow"`` gives ``"backpillow"``).
2. A candidate spanning a word listed under ``exclude`` (or equal to one) removes those words:
   ``exclude: [steeringwheel]`` makes ``SteeringWheel`` untagged while ``Wheel`` stays a wheel.
3. A candidate matches a tag when it equals one of the tag's synonyms, or, with
   ``match_plurals`` (default on), when its singular form equals a synonym's singular form
   (:func:`singular`: ``wheels -> wheel``, ``bodies -> body``, ``glasses -> glass``), or when it
   fully matches one of the tag's regular expressions (``patterns``).
4. Candidates made only of qualifiers (``back``, ``top``) count only when nothing else matched:
   a chair's ``Back`` is a back, but ``LegBackLeft`` is a leg.
5. Among the matches, the one ending at the **last** word wins (the English head noun:
   ``WheelCover`` with tags wheel and cover is a cover); at the same end, the longer span wins
   (``BackPillow`` is a backpillow, not a pillow).
"""

from __future__ import annotations

import logging
import re
import unicodedata
from collections import Counter, defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import yaml

from .errors import ConfigError

log = logging.getLogger(__name__)

def _wordset(text: str) -> frozenset[str]:
    return frozenset(text.split())


#: words that say where a part is, not what it is; set aside by :func:`tokenize`
QUALIFIERS = _wordset(
    """
    left right front back rear top bottom upper lower up down inner outer middle mid center centre
    side l r f b lt rt lh rh fl fr rl rr bl br lf rf lr lb rb ft bk frt
    links rechts vorne vorn hinten oben unten
    gauche droite droit avant arriere haut bas
    izquierda izquierdo derecha derecho delantera delantero trasera trasero
    sinistra sinistro destra destro anteriore posteriore
    """
)

#: names that say nothing about the part (modelling-tool defaults, primitives, containers)
GENERIC_NAMES = _wordset(
    """
    mesh meshes object objects obj cube box cylinder sphere plane polysurface poly surface pcube
    pcylinder psphere pplane ptorus torus cone circle disc disk capsule icosphere ico prism pyramid
    primitive group grp default node nodes root rootnode scene model models geometry geo shape
    shapes part parts component components element piece item entity instance transform layer
    untitled unnamed noname dummy helper null empty pivot bone bones armature joint joints
    material materials mat submesh subset line curve spline nurbs patch
    collada visual sketchup fbx obj gltf blender maya max copy tmp temp new low high
    lowpoly highpoly hipoly lod g o
    small big large little tall long short wide narrow simple basic
    """
)

#: nodes that are not parts of the object (cameras, lights, helpers of the scene)
NON_PART_NAMES = _wordset(
    """
    camera cameras cam lamp lamps light lights sun spot spotlight point hemi omni area target
    world sky skydome environment env ambient directional illumination
    """
)

#: opposite qualifiers: a compound such as ``backpillow`` is only suggested when its mirror
#: (``frontpillow``) is rare, which tells a part name from a position (``frontwheel``/``backwheel``)
OPPOSITES = {
    "left": ("right",), "right": ("left",), "front": ("back", "rear"), "back": ("front",),
    "rear": ("front",), "top": ("bottom",), "bottom": ("top",), "upper": ("lower",),
    "lower": ("upper",), "up": ("down",), "down": ("up",), "inner": ("outer",), "outer": ("inner",),
    "l": ("r",), "r": ("l",), "f": ("b",), "b": ("f",),
}

_MAX_SPAN = 3  # concatenations of up to this many adjacent words are candidates


# ---------------------------------------------------------------------------- tokenising
def _strip_accents(s: str) -> str:
    s = unicodedata.normalize("NFKD", s)
    return "".join(c for c in s if not unicodedata.combining(c))


def _split_camel(chunk: str) -> list[str]:
    """Split one run of letters at case boundaries: ``HTMLParser -> HTML, Parser``."""
    out: list[str] = []
    cur = ""
    n = len(chunk)
    for i, c in enumerate(chunk):
        if cur:
            prev = cur[-1]
            nxt = chunk[i + 1] if i + 1 < n else ""
            # lower -> Upper starts a word; UPPER -> Upper+lower starts a word at the last upper
            if (prev.islower() and c.isupper()) or (
                prev.isupper() and c.isupper() and nxt.islower()
            ):
                out.append(cur)
                cur = ""
        cur += c
    if cur:
        out.append(cur)
    return out


_CHUNK = re.compile(r"[^\W\d_]+|\d+")


@lru_cache(maxsize=65536)
def _words(name: str | None) -> tuple[tuple[str, bool], ...]:
    """All words of a name, lower-case, numbers dropped, as ``(word, is_qualifier)``."""
    if not name:
        return ()
    s = _strip_accents(str(name))
    words: list[tuple[str, bool]] = []
    for m in _CHUNK.finditer(s):
        chunk = m.group(0)
        if chunk.isdigit():
            continue
        for w in _split_camel(chunk):
            w = w.lower()
            words.append((w, w in QUALIFIERS))
    return tuple(words)


def normalize_name(name: str | None) -> str:
    """The normalised form of a raw node name: its words, lower-case, space-separated.

    Numbers and punctuation are dropped; qualifiers are kept (they are part of the name).
    ``None`` and blank names give ``""``.

    >>> normalize_name("SportsCar_FrontLeftWheel")
    'sports car front left wheel'
    >>> normalize_name("Sun.001")
    'sun'
    """
    return " ".join(w for w, _ in _words(name))


def tokenize(name: str | None) -> tuple[list[str], list[str]]:
    """Split a raw name into tokens and qualifiers.

    Returns
    -------
    tokens : list of str
        Lower-case words, numbers and qualifiers removed, in order.
    qualifiers : list of str
        The qualifier words (see :data:`QUALIFIERS`), in order.
    """
    ws = _words(name)
    return [w for w, q in ws if not q], [w for w, q in ws if q]


@lru_cache(maxsize=65536)
def singular(word: str) -> str:
    """A crude English singular, applied to both sides of a comparison.

    ``wheels -> wheel``, ``bodies -> body``, ``glasses -> glass``, ``boxes -> box``,
    ``benches -> bench``; words ending in ``ss``/``us``/``is`` and words of 3 letters or fewer are
    left alone. Irregular plurals (``feet``) belong in the synonym list.
    """
    w = word
    if len(w) <= 3:
        return w
    if w.endswith("ies") and len(w) > 4:
        return w[:-3] + "y"
    if w.endswith(("sses", "shes", "ches", "xes", "zes")):
        return w[:-2]
    if w.endswith("s") and not w.endswith(("ss", "us", "is")):
        return w[:-1]
    return w


# ---------------------------------------------------------------------------- the dictionary
@dataclass
class TagEntry:
    """One canonical tag: exact synonyms and optional regular expressions."""

    synonyms: list[str] = field(default_factory=list)
    patterns: list[str] = field(default_factory=list)


_BARE = re.compile(r"[a-z][a-z0-9_]*")
_YAML_SPECIAL = {"y", "n", "yes", "no", "on", "off", "true", "false", "null", "none", "nan", "inf"}


def _yq(s: str) -> str:
    """A YAML scalar for ``s``: bare when safe, else double-quoted (JSON escaping is valid YAML)."""
    import json

    if _BARE.fullmatch(s) and s not in _YAML_SPECIAL:
        return s
    return json.dumps(s, ensure_ascii=False)


class TagDictionary:
    """Canonical part tags of one category and the names that map to them.

    Parameters
    ----------
    tags : mapping of str to (list of str | dict | TagEntry)
        Canonical tag -> its synonyms (a list), or ``{"synonyms": [...], "patterns": [...]}``.
        The tag itself always counts as one of its synonyms.
    category : str, optional
    exclude : list of str
        Names or tokens that never give a tag (see the module docstring, rule 2).
    match_plurals : bool
        Compare singular forms too (rule 3).

    Attributes
    ----------
    counts : dict of str to int
        Number of shapes with each tag, when the dictionary was made by :meth:`suggest`.
    n_shapes : int or None
        Number of shapes :meth:`suggest` counted over.
    """

    def __init__(self, tags: Mapping[str, Any] | None = None, category: str | None = None,
                 exclude: Iterable[str] = (), match_plurals: bool = True):
        self.category = category
        self.match_plurals = bool(match_plurals)
        self.entries: dict[str, TagEntry] = {}
        for tag, spec in (tags or {}).items():
            tag = str(tag).strip().lower()
            if not tag:
                raise ConfigError("TagDictionary: a tag name is empty")
            if isinstance(spec, TagEntry):
                entry = TagEntry(list(spec.synonyms), list(spec.patterns))
            elif isinstance(spec, Mapping):
                unknown = set(spec) - {"synonyms", "patterns"}
                if unknown:
                    raise ConfigError(
                        f"TagDictionary: tag {tag!r} has unknown keys {sorted(unknown)}; "
                        "expected 'synonyms' and 'patterns'"
                    )
                entry = TagEntry(list(spec.get("synonyms") or []), list(spec.get("patterns") or []))
            elif spec is None:
                entry = TagEntry()
            elif isinstance(spec, str):
                entry = TagEntry([spec])
            else:
                entry = TagEntry(list(spec))
            entry.synonyms = [self._norm_syn(s, tag) for s in entry.synonyms]
            for p in entry.patterns:
                try:
                    re.compile(p)
                except re.error as e:
                    raise ConfigError(f"TagDictionary: tag {tag!r}: bad pattern {p!r}: {e}") from e
            self.entries[tag] = entry
        self.exclude = [self._norm_syn(s, "exclude") for s in exclude]
        self.counts: dict[str, int] = {}
        self.n_shapes: int | None = None
        self._build()

    @staticmethod
    def _norm_syn(s: Any, where: str) -> str:
        # a synonym is compared with a concatenation of words: drop separators and case
        w = "".join(x for x, _ in _words(str(s)))
        if not w:
            raise ConfigError(f"TagDictionary: {where}: synonym {s!r} has no letters")
        return w

    def _build(self) -> None:
        self._exact: dict[str, str] = {}
        self._single: dict[str, str] = {}
        self._patterns: list[tuple[re.Pattern, str]] = []
        for tag, e in self.entries.items():
            tag_w = "".join(x for x, _ in _words(tag)) or tag
            for s in [tag_w, *e.synonyms]:
                other = self._exact.get(s)
                if other is not None and other != tag:
                    raise ConfigError(
                        f"TagDictionary: synonym {s!r} is listed under both {other!r} and {tag!r}"
                    )
                self._exact[s] = tag
                self._single.setdefault(singular(s), tag)
            self._patterns += [(re.compile(p), tag) for p in e.patterns]
        self._exclude = set(self.exclude)
        self._exclude_single = {singular(s) for s in self.exclude}
        self._cache: dict[Any, str | None] = {}

    # ------------------------------------------------------------------ access
    @property
    def tags(self) -> dict[str, list[str]]:
        """Canonical tag -> synonyms (the tag first)."""
        out = {}
        for t, e in self.entries.items():
            syn = [t] + [s for s in e.synonyms if s != t]
            out[t] = syn
        return out

    def __len__(self) -> int:
        return len(self.entries)

    def __contains__(self, tag: str) -> bool:
        return tag in self.entries

    def __repr__(self) -> str:
        return f"TagDictionary({self.category!r}, {len(self)} tags: {', '.join(self.entries)})"

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, TagDictionary):
            return NotImplemented
        return (
            self.category == other.category
            and self.match_plurals == other.match_plurals
            and {t: (e.synonyms, e.patterns) for t, e in self.entries.items()}
            == {t: (e.synonyms, e.patterns) for t, e in other.entries.items()}
            and self.exclude == other.exclude
        )

    # ------------------------------------------------------------------ matching
    def _match(self, cand: str) -> str | None:
        t = self._exact.get(cand)
        if t is None and self.match_plurals:
            t = self._single.get(singular(cand))
        if t is None:
            for p, tag in self._patterns:
                if p.fullmatch(cand):
                    return tag
        return t

    def _excluded(self, cand: str) -> bool:
        return cand in self._exclude or (self.match_plurals and singular(cand) in self._exclude_single)

    def tag_of(self, name: str | None) -> str | None:
        """The canonical tag of a raw node name, or ``None`` (rules in the module docstring)."""
        if name is None:
            return None
        try:
            return self._cache[name]
        except KeyError:
            pass
        tag = self._tag_of_words(_words(name))
        if len(self._cache) < 200_000:
            self._cache[name] = tag
        return tag

    def _tag_of_words(self, words: tuple[tuple[str, bool], ...]) -> str | None:
        n = len(words)
        if n == 0:
            return None
        spans = [(i, j) for j in range(1, n + 1) for i in range(max(0, j - _MAX_SPAN), j)]
        cat = {(i, j): "".join(w for w, _ in words[i:j]) for i, j in spans}
        # rule 2: excluded spans remove their words
        dead = [False] * n
        for (i, j), c in cat.items():
            if self._excluded(c):
                for k in range(i, j):
                    dead[k] = True
        best = None  # (is_content, end, length) -> tag
        best_key = None
        for (i, j), c in cat.items():
            if any(dead[i:j]):
                continue
            tag = self._match(c)
            if tag is None:
                continue
            content = not all(q for _, q in words[i:j])
            key = (content, j, j - i)
            if best_key is None or key > best_key:
                best_key, best = key, tag
        return best

    def tag_counts(self, names_by_shape: Mapping[Any, Iterable[str | None]] | Iterable[Iterable[str | None]]
                   ) -> dict[str, int]:
        """Number of shapes having at least one node with each tag (the Init column, as counts)."""
        counts: Counter = Counter()
        for names in _iter_shapes(names_by_shape):
            counts.update({t for t in (self.tag_of(n) for n in names) if t is not None})
        return {t: counts.get(t, 0) for t in self.entries}

    def frequency(self, names_by_shape) -> dict[str, float]:
        """Percentage of shapes having each tag (Table ``tab:labelfrequency``, "Init")."""
        groups = list(_iter_shapes(names_by_shape))
        counts = self.tag_counts(groups)
        n = max(len(groups), 1)
        return {t: 100.0 * c / n for t, c in counts.items()}

    # ------------------------------------------------------------------ suggestion
    @classmethod
    def suggest(
        cls,
        names_by_shape: Mapping[Any, Iterable[str | None]] | Iterable[Iterable[str | None]],
        category: str | None = None,
        min_shapes: int = 2,
        min_fraction: float = 0.0,
        max_tags: int | None = 100,
        compound_ratio: float = 0.5,
        generic: Iterable[str] = GENERIC_NAMES,
        non_parts: Iterable[str] = NON_PART_NAMES,
        match_plurals: bool = True,
    ) -> TagDictionary:
        """Suggest a dictionary from the raw names of a category's shapes.

        Every token (see :func:`tokenize`) is counted once per shape that has it; plural forms
        are grouped under their singular (:func:`singular`) when ``match_plurals``. Tokens that are
        generic names or non-part nodes, or shorter than 2 letters, are left out. A concatenation
        of two adjacent words (e.g. ``backpillow``, ``gastank``) is suggested too when it is in at
        least ``compound_ratio`` of the shapes of its rarest content word; one made of a qualifier
        and a word (``backpillow``) only when, moreover, its mirror (``frontpillow``, see
        :data:`OPPOSITES`) is in fewer than ``compound_ratio`` as many shapes: ``frontwheel`` and
        ``backwheel`` say where a wheel is, ``backpillow`` names a part.

        Parameters
        ----------
        names_by_shape : mapping shape id -> iterable of raw names, or an iterable of iterables
        category : str, optional
        min_shapes : int
            Keep tokens found in at least this many shapes.
        min_fraction : float
            ... and in at least this fraction (0-1) of the shapes.
        max_tags : int or None
            Keep at most this many (most frequent first).

        Returns
        -------
        TagDictionary
            Tags ordered by frequency, with :attr:`counts` and :attr:`n_shapes` set.
        """
        skip = {s.lower() for s in generic} | {s.lower() for s in non_parts}
        groups = list(_iter_shapes(names_by_shape))
        key_of = singular if match_plurals else (lambda w: w)
        shape_count: Counter = Counter()  # key -> shapes
        surface: dict[str, Counter] = defaultdict(Counter)  # key -> surface form -> names
        compound_parts: dict[str, tuple[str, ...]] = {}
        mirror_of: dict[str, list[str]] = {}  # qualifier compound -> keys of its mirrors
        for names in groups:
            seen: set[str] = set()
            for name in names:
                ws = _words(name)
                for k, (w, q) in enumerate(ws):
                    if q or len(w) < 2 or w in skip:
                        continue
                    key = key_of(w)
                    if key in skip:
                        continue
                    seen.add(key)
                    surface[key][w] += 1
                for k in range(len(ws) - 1):
                    (a, qa), (b, qb) = ws[k], ws[k + 1]
                    if (qa and qb) or a in skip or b in skip:
                        continue
                    content = tuple(key_of(w) for w, q in (ws[k], ws[k + 1]) if not q and len(w) >= 2)
                    if not content:
                        continue
                    w = a + b
                    key = "+" + key_of(w)
                    if qa or qb:
                        q, other = (a, b) if qa else (b, a)
                        if q not in OPPOSITES:
                            continue
                        mirror_of[key] = [
                            "+" + key_of(o + other if qa else other + o) for o in OPPOSITES[q]
                        ]
                    seen.add(key)
                    surface[key][w] += 1
                    compound_parts[key] = content
            shape_count.update(seen)
        n = len(groups)
        keep = []
        for key, c in shape_count.items():
            if c < min_shapes or (n and c / n < min_fraction):
                continue
            if key.startswith("+"):
                parts = compound_parts[key]
                rarest = min(shape_count.get(p, 0) for p in parts)
                if rarest and c < compound_ratio * rarest:
                    continue
                mirrors = mirror_of.get(key, ())
                if any(shape_count.get(m, 0) >= compound_ratio * c for m in mirrors):
                    continue
            keep.append((key, c))
        keep.sort(key=lambda kc: (-kc[1], kc[0]))
        if max_tags is not None:
            keep = keep[:max_tags]
        tags: dict[str, list[str]] = {}
        counts: dict[str, int] = {}
        for key, c in keep:
            forms = [w for w, _ in sorted(surface[key].items(), key=lambda x: (-x[1], x[0]))]
            tag = key.lstrip("+")
            if tag in tags:
                continue
            syn = sorted(set(forms) | {tag}, key=lambda s: (s != tag, s))
            tags[tag] = syn
            counts[tag] = c
        d = cls(tags, category=category, match_plurals=match_plurals)
        d.counts = counts
        d.n_shapes = n
        log.info("suggested %d tags from %d shapes", len(d), n)
        return d

    # ------------------------------------------------------------------ YAML
    def to_dict(self) -> dict[str, Any]:
        return {
            "category": self.category,
            "match_plurals": self.match_plurals,
            "tags": {
                t: {"synonyms": list(e.synonyms), "patterns": list(e.patterns)}
                for t, e in self.entries.items()
            },
            "exclude": list(self.exclude),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TagDictionary:
        if not isinstance(d, Mapping):
            raise ConfigError(f"tag dictionary: expected a mapping at the top, got {type(d).__name__}")
        unknown = set(d) - {"category", "match_plurals", "tags", "exclude"}
        if unknown:
            raise ConfigError(
                f"tag dictionary: unknown keys {sorted(unknown)}; expected category, tags, exclude,"
                " match_plurals"
            )
        tags = d.get("tags") or {}
        if not isinstance(tags, Mapping):
            raise ConfigError("tag dictionary: 'tags' must map each tag to its synonyms")
        return cls(tags, category=d.get("category"), exclude=d.get("exclude") or [],
                   match_plurals=d.get("match_plurals", True))

    def to_yaml(self) -> str:
        """Editable YAML; when the dictionary was suggested, counts are written as comments."""
        from . import __version__

        lines = []
        if self.n_shapes is not None:
            lines.append(f"# suggested by partminer {__version__} from {self.n_shapes} shapes;")
            lines.append("# comments: percentage of shapes with a node of that tag (the paper's 'Init').")
            lines.append("# Edit freely: delete tags that are not parts, merge synonyms, add patterns.")
        lines.append(f"category: {_yq(self.category) if self.category else 'null'}")
        lines.append(f"match_plurals: {'true' if self.match_plurals else 'false'}")
        lines.append("tags:" if self.entries else "tags: {}")
        width = max([len(_yq(t)) for t in self.entries] + [0]) + 4
        for t, e in self.entries.items():
            head = f"  {_yq(t)}:"
            if t in self.counts and self.n_shapes:
                c = self.counts[t]
                pct = 100.0 * c / self.n_shapes
                head = head.ljust(width + 2) + f"  # {pct:.1f}% of shapes ({c} of {self.n_shapes})"
            lines.append(head)
            lines.append(f"    synonyms: [{', '.join(_yq(s) for s in e.synonyms)}]")
            lines.append(f"    patterns: [{', '.join(_yq(p) for p in e.patterns)}]")
        lines.append(f"exclude: [{', '.join(_yq(s) for s in self.exclude)}]")
        return "\n".join(lines) + "\n"

    @classmethod
    def from_yaml(cls, source: str | Path) -> TagDictionary:
        """Load from a YAML file path or from YAML text."""
        where = "text"
        if isinstance(source, Path) or (
            isinstance(source, str) and "\n" not in source and source.endswith((".yaml", ".yml"))
        ):
            p = Path(source)
            if not p.is_file():
                raise ConfigError(f"{p}: tag dictionary file not found")
            where = str(p)
            text = p.read_text(encoding="utf-8")
        else:
            text = source
        try:
            d = yaml.safe_load(text)
        except yaml.YAMLError as e:
            raise ConfigError(f"{where}: not valid YAML: {e}") from e
        try:
            return cls.from_dict(d or {})
        except ConfigError as e:
            raise ConfigError(f"{where}: {e}") from e

    def save(self, path: str | Path) -> Path:
        from .runinfo import atomic_write_bytes

        atomic_write_bytes(path, self.to_yaml().encode("utf-8"))
        return Path(path)


def _iter_shapes(names_by_shape) -> Iterable[list[str | None]]:
    if isinstance(names_by_shape, Mapping):
        names_by_shape = names_by_shape.values()
    for names in names_by_shape:
        if isinstance(names, str):
            raise TypeError("names_by_shape: expected one iterable of names per shape, got a string")
        yield list(names)


def names_by_shape(nodes) -> dict[str, list[str | None]]:
    """Group a nodes table (pandas: shape_id, raw_name) into ``{shape_id: [raw names]}``."""
    out: dict[str, list] = {}
    for sid, name in zip(nodes["shape_id"].tolist(), nodes["raw_name"].tolist()):
        out.setdefault(sid, []).append(name if isinstance(name, str) else None)
    return out


def apply_tags(workspace, dictionary: TagDictionary):
    """Fill the ``tag`` column of the workspace's nodes table and store the dictionary.

    Writes ``WS/tags.yaml`` (the dictionary used) and a run record. Returns the new nodes table.
    """
    from .runinfo import write_run_record

    nodes = workspace.nodes_table()
    tags = [dictionary.tag_of(n if isinstance(n, str) else None) for n in nodes["raw_name"].tolist()]
    nodes = nodes.copy()
    nodes["tag"] = tags
    workspace.write_nodes_table(nodes)
    dictionary.save(Path(workspace.path) / "tags.yaml")
    groups = names_by_shape(nodes)
    freq = dictionary.frequency(groups)
    write_run_record(workspace.path, "tags", dictionary.to_dict(), None,
                     n_nodes=len(nodes), n_tagged=int(sum(t is not None for t in tags)),
                     frequency=freq)
    return nodes
