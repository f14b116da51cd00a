"""From part instances to an artist's scene graph: hierarchy, granularity and names.

:func:`realise` takes the part instances that a category's builder made (a clean, canonical
part tree) and an :class:`~partminer.synth.authors.Author`, and produces the scene graph that
author would have exported: which parts are merged, absorbed or split per component, which are
grouped and how deep, wrapper and cross-cutting groups, camera and light nodes, and every name.
It works on instances and components (tens to hundreds), never on faces.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from .authors import CROSS_NAMES, EXTRA_NODES, PRESETS, Author, Namer
from .grammar import CategoryGrammar, Instance

log = logging.getLogger(__name__)


@dataclass
class Node:
    """One scene-graph node while it is being built."""

    parent: int
    kind: str  #: object, wrapper, group, unit, component, cross, extra
    label: str | None = None
    qualifier: str | None = None
    number: int | None = None
    comps: list[int] = field(default_factory=list)
    name: str | None = None
    locked: bool = False  #: a deliberate wrong name the "hard" preset keeps


def realise(grammar: CategoryGrammar, instances: list[Instance], comp_of: list[list[int]], comp_box: np.ndarray,
            author: Author, rng: np.random.Generator, dictionary, carried: set[str] | None,
            preset: str = "paper", model_name: str = "model") -> list[Node]:
    """Build the scene graph of one shape.

    Parameters
    ----------
    grammar : CategoryGrammar
    instances : list of Instance
    comp_of : list of list of int
        Global component ids of every instance (instance order, then component order).
    comp_box : (c, 2, 3) float
        Bounding box of every component (for cross-cutting groups).
    author : Author
    rng : numpy.random.Generator
    dictionary : TagDictionary
    carried : set of str or None
        Tags the shape must carry (``None``: the clean preset, every named part canonical).
    preset : str
    model_name : str
        Substituted into wrapper names such as ``{model}.fbx``.

    Returns
    -------
    nodes : list of Node
        Node 0 is the root; parents precede children.
    """
    a = author
    kids: dict[int, list[int]] = {-1: []}
    for inst in instances:
        kids.setdefault(inst.index, [])
        kids.setdefault(inst.parent, []).append(inst.index)
    ctags = carried or set()

    def subtree(i: int) -> list[int]:
        out, st = [], [i]
        while st:
            x = st.pop()
            out.append(x)
            st.extend(kids.get(x, []))
        return out

    def comps_below(i: int) -> list[int]:
        return sorted(c for x in subtree(i) for c in comp_of[x])

    def carried_below(i: int) -> bool:
        return any(grammar.part(instances[x].label).tag in ctags for x in subtree(i) if x != i)

    nodes: list[Node] = []

    def new(parent: int, kind: str, **kw) -> int:
        nodes.append(Node(parent, kind, **kw))
        return len(nodes) - 1

    # wrappers, then the object node
    parent = -1
    for w in a.wrappers:
        parent = new(parent, "wrapper", name=w.replace("{model}", model_name))
    obj = new(parent, "object")

    # granularity decisions, per part label (an author is consistent within a shape)
    labels = {i.label for i in instances}
    merge_label = {lab: rng.random() < a.merge for lab in sorted(labels)}
    absorb_label = {}
    for lab in sorted(labels):
        p = grammar.part(lab)
        absorb_label[lab] = (p.parent != "root" and p.tag not in ctags and not p.never_named
                             and rng.random() < a.absorb * 0.5)
    explode = rng.random() < a.per_component
    flat = a.hierarchy == "flat"

    def emit_unit(label: str, qual: str | None, comps: list[int], parent: int, number: int | None) -> None:
        if explode and 1 < len(comps) <= 400 and rng.random() < 0.7:
            if flat:
                for k, c in enumerate(comps):
                    new(parent, "component", label=label, number=k + 1, comps=[c])
            else:
                u = new(parent, "unit", label=label, qualifier=qual, number=number)
                for k, c in enumerate(comps):
                    new(u, "component", label=label, number=k + 1, comps=[c])
        else:
            new(parent, "unit", label=label, qualifier=qual, number=number, comps=list(comps))

    def emit(i: int, parent: int, number: int | None) -> None:
        inst = instances[i]
        ch = kids.get(i, [])
        if not ch:
            emit_unit(inst.label, inst.qualifier, comp_of[i], parent, number)
            return
        if merge_label[inst.label] and not carried_below(i):
            emit_unit(inst.label, inst.qualifier, comps_below(i), parent, number)
            return
        keep = a.hierarchy == "deep" or (a.hierarchy == "partial" and rng.random() < 0.5)
        keep = keep or grammar.part(inst.label).tag in ctags  # a carried tag needs its node
        absorbed = [c for c in ch if absorb_label[instances[c].label] and not kids.get(c)]
        rest = [c for c in ch if c not in absorbed]
        if keep:
            node = new(parent, "unit", label=inst.label, qualifier=inst.qualifier, number=number,
                       comps=sorted(x for c in absorbed for x in comp_of[c]))
            emit_children(rest, node)
        else:
            # absorbed children join the first remaining leaf sibling (e.g. windows into the body shell)
            host = next((c for c in rest if not kids.get(c)), None)
            if host is None:
                rest, host_extra = ch, []
            else:
                host_extra = sorted(x for c in absorbed for x in comp_of[c])
            extra = {host: host_extra} if host is not None else {}
            emit_children(rest, parent, extra)

    def emit_children(ch: list[int], parent: int, extra: dict | None = None) -> None:
        extra = extra or {}
        by_label: dict[str, list[int]] = {}
        for c in ch:
            by_label.setdefault(instances[c].label, []).append(c)
        for lab, group in by_label.items():
            target = parent
            if len(group) >= 2 and rng.random() < a.group_same * (0.3 if flat else 1.0):
                target = new(parent, "group", label=lab)
            for k, c in enumerate(group):
                if extra.get(c):
                    inst = instances[c]
                    emit_unit(inst.label, inst.qualifier, sorted(comp_of[c] + extra[c]), target,
                              k + 1 if len(group) > 1 else None)
                else:
                    emit(c, target, k + 1 if len(group) > 1 else None)

    if not ctags and carried is not None and rng.random() < a.single:
        nodes[obj].comps = sorted(c for cs in comp_of for c in cs)  # the whole model as one mesh
    else:
        emit_children(kids[-1], obj)

    # cross-cutting groups: a side of the object regardless of the canonical hierarchy
    if rng.random() < a.cross:
        top = [n for n in range(len(nodes)) if nodes[n].parent == obj]
        axis = "x" if rng.random() < 0.5 else "z"
        ax = 0 if axis == "x" else 2
        side = int(rng.integers(0, 2))
        below = _node_comps(nodes)
        cand = []
        for n in top:
            cs = below[n]
            if not cs:
                continue
            lo = comp_box[cs, 0, ax].min()
            hi = comp_box[cs, 1, ax].max()
            if (side == 1 and lo > 0) or (side == 0 and hi < 0):
                cand.append(n)
        if 2 <= len(cand) < len(top):
            g = new(obj, "cross", name=str(rng.choice(CROSS_NAMES[axis][side])) if rng.random() < 0.7 else None)
            for n in cand:
                nodes[n].parent = g
    if rng.random() < a.extras:
        for _ in range(int(rng.integers(1, 3))):
            new(0, "extra", name=str(rng.choice(EXTRA_NODES)))

    _name_nodes(grammar, nodes, a, rng, dictionary, carried, preset)
    return _topological(nodes)


def _node_comps(nodes: list[Node]) -> list[list[int]]:
    """Components in every node's subtree."""
    out = [list(n.comps) for n in nodes]
    # parents may come after children once cross groups re-parent: iterate to a fixed point on depth
    depth = [0] * len(nodes)
    for i, n in enumerate(nodes):
        d, p = 0, n.parent
        while p >= 0:
            d, p = d + 1, nodes[p].parent
        depth[i] = d
    for i in sorted(range(len(nodes)), key=lambda i: -depth[i]):
        p = nodes[i].parent
        if p >= 0:
            out[p] += out[i]
    return out


def _name_nodes(grammar, nodes, a: Author, rng, dictionary, carried, preset) -> None:
    namer = Namer(a, grammar, rng, dictionary, carried)
    wrong_p = a.wrong
    unconstrained = PRESETS[preset]["unconstrained_wrong"]
    tags = [p for p in grammar.parts if p.tag]
    for n in nodes:
        if n.kind in ("wrapper", "cross", "extra"):
            continue
        if n.kind == "object":
            if rng.random() < 0.15 * (a.blank > 0):
                n.name = None
            else:
                base = str(rng.choice(grammar.object_names))
                n.name = namer.style([base], None, int(rng.integers(1, 30)) if rng.random() < 0.4 else None)
            continue
        if n.kind == "group":
            n.name = namer.part_name(n.label, None, None, "group")
        elif n.kind == "component":
            n.name = namer.part_name(n.label, None, n.number, "component")
        else:
            n.name = namer.part_name(n.label, n.qualifier, n.number, "unit")
        if n.kind == "unit" and tags:
            if unconstrained and rng.random() < unconstrained:  # a mislabel, kept even if uncarried
                p = tags[int(rng.integers(0, len(tags)))]
                n.name, n.locked = namer.style([p.names[0]], n.qualifier), True
            elif carried and rng.random() < wrong_p:  # a wrong name, among the shape's tags
                cands = [p for p in tags if p.tag in carried and p.label != n.label]
                if cands:
                    p = cands[int(rng.integers(0, len(cands)))]
                    n.name = namer.style([p.names[0]], n.qualifier)
    if carried is None:
        return
    # enforce the calibrated tag set: no uncarried tag, every carried tag at least once
    present = set()
    for n in nodes:
        t = dictionary.tag_of(n.name)
        if t is not None and t not in carried and not n.locked:
            n.name = namer.generic(group=n.kind in ("group", "cross", "wrapper", "object"))
            t = dictionary.tag_of(n.name)
            if t is not None and t not in carried:
                n.name = None
                t = None
        if t is not None:
            present.add(t)
    for p in tags:
        if p.tag in carried and p.tag not in present:
            cands = [i for i, n in enumerate(nodes) if n.label == p.label and n.kind in ("unit", "group")]
            cands = cands or [i for i, n in enumerate(nodes) if n.label == p.label]
            if not cands:
                log.warning("%s: carried tag %r has no node to name", grammar.name, p.tag)
                continue
            i = cands[int(rng.integers(0, len(cands)))]
            nodes[i].name = namer.carried_name(p.label, nodes[i].qualifier)


def _topological(nodes: list[Node]) -> list[Node]:
    """Reorder into DFS preorder from the root (children in creation order), the order readers use."""
    kids: dict[int, list[int]] = {}
    root = next(i for i, n in enumerate(nodes) if n.parent < 0)
    for i, n in enumerate(nodes):
        if n.parent >= 0:
            kids.setdefault(n.parent, []).append(i)
    order, stack = [], [root]
    while stack:
        x = stack.pop()
        order.append(x)
        stack.extend(reversed(kids.get(x, [])))
    new_of = {old: k for k, old in enumerate(order)}
    out = []
    for old in order:
        n = nodes[old]
        out.append(Node(new_of[n.parent] if n.parent >= 0 else -1, n.kind, n.label, n.qualifier, n.number,
                        n.comps, n.name, n.locked))
    return out
