"""The nine categories of the paper (Sec. 6): their grammars, keyed by name."""

from __future__ import annotations

from .aircraft import AIRPLANE
from .furniture import CHAIR, SOFA, TABLE
from .objects import GUITAR, RIFLE
from .vehicles import BUS, CAR, MOTORBIKE

#: category name -> :class:`~partminer.synth.grammar.CategoryGrammar`, in the paper's table order
GRAMMARS = {g.name: g for g in (CAR, AIRPLANE, CHAIR, TABLE, SOFA, RIFLE, BUS, GUITAR, MOTORBIKE)}
CATEGORIES = tuple(GRAMMARS)


def get(category: str):
    """The grammar of ``category`` (a clear error for unknown names)."""
    try:
        return GRAMMARS[category]
    except KeyError:
        raise KeyError(f"unknown synthetic category {category!r}; choose one of {', '.join(CATEGORIES)}") from None
