"""Grammars and procedural geometry of furniture: chair, table, sofa.

Frame: +Y up, +Z front (the side a person sits on faces +Z). The grammars follow the part
taxonomy of PartNet (``shared/data/partnet-hierarchies``: chair_back > back_surface/back_frame,
chair_seat > seat_surface/seat_frame, chair_base as regular-leg or star-leg base with casters),
trimmed to what artists model as separate pieces.
"""

from __future__ import annotations

import numpy as np

from .. import geometry as g
from ..grammar import CategoryGrammar, PartDef
from ._common import AXLE_X, ring_positions

# ============================================================================ chair
CHAIR_PARTS = (
    PartDef("seat", "root", "seat", 1.0, "1", ("seat", "seat cushion", "sitting", "cushion"),
            {"es": ("asiento",), "de": ("sitz", "sitzflaeche"), "fr": ("assise",)}),
    PartDef("seat_surface", "seat", None, 1.0, "1", ("cushion", "seat surface", "pad"), {"de": ("polster",)}),
    PartDef("seat_frame", "seat", None, 0.5, "1"),  # never named
    PartDef("back", "root", "back", 1.0, "1", ("back", "backrest", "back rest", "chair back"),
            {"es": ("respaldo",), "de": ("lehne", "rueckenlehne"), "fr": ("dossier",)}),
    PartDef("back_surface", "back", None, 1.0, "1|slats", ("back panel", "backrest pad", "slats")),
    PartDef("back_frame", "back", None, 0.6, "1-4"),  # never named
    PartDef("arm", "root", "arm", 0.45, "2", ("arm", "armrest", "arm rest", "arms"),
            {"es": ("brazo", "apoyabrazos"), "de": ("armlehne",), "fr": ("accoudoir",)}),
    PartDef("leg", "root", "leg", 1.0, "4|5", ("leg", "legs", "chair leg", "foot"),
            {"es": ("pata",), "de": ("bein", "stuhlbein"), "fr": ("pied",)}),
    PartDef("stretcher", "root", None, 0.4, "2-4", (), variant="base=four_leg"),  # never named
    PartDef("column", "root", None, 1.0, "1", (), variant="base=swivel"),  # never named (gas lift)
    PartDef("wheel", "root", "wheel", 0.85, "5", ("wheel", "caster", "castor", "wheels"),
            {"es": ("rueda", "rodaja"), "de": ("rolle",), "fr": ("roulette",)}, variant="base=swivel"),
)
CHAIR_SYNONYMS = {"seat": ["seat", "seatcushion"], "back": ["back", "backrest", "chairback"],
                  "arm": ["arm", "armrest"], "leg": ["leg", "chairleg"], "wheel": ["wheel", "caster", "castor"]}
CHAIR_INIT = {"arm": 1.5, "leg": 3.6, "back": 0.9, "seat": 2.4, "wheel": 1.4}


def build_chair(b) -> None:
    """A four-legged chair or a swivel office chair; arms optional."""
    u = b.uniform
    base = b.variant("base")
    sw, sd = u(0.4, 0.55), u(0.4, 0.52)
    sh = u(0.4, 0.5)
    st = u(0.03, 0.1)
    seat = b.part("seat")
    b.leaf("seat_surface", seat, g.place(g.box((sw, st, sd), (b.seg(4), 1, b.seg(4)), u(0.0, 0.8)), (0, sh, 0)))
    if b.present("seat_frame"):
        b.leaf("seat_frame", seat, g.place(g.box((sw * 1.02, 0.03, sd * 1.02), (b.seg(2), 1, b.seg(2))), (0, sh - st / 2 - 0.012, 0)))
    back = b.part("back")
    bh, tilt = u(0.35, 0.6), u(0.0, 0.25)
    rot = g.rotation("x", -tilt)
    bc = np.array([0, sh + st / 2 + bh / 2 + 0.02, -sd / 2 + 0.03])
    if b.variant("back_style") == "slats":
        ns = int(b.rng.integers(3, 7))
        slats = [g.place(g.box((sw * 0.8 / ns * 0.6, bh * 0.8, 0.02), (1, b.seg(2), 1)), bc + [x, 0, 0], rot)
                 for x in np.linspace(-sw * 0.35, sw * 0.35, ns)]
        b.leaf("back_surface", back, *slats)
    else:
        b.leaf("back_surface", back, g.place(g.panel(sw * 0.95, bh, u(0.02, 0.08), b.seg(4), b.seg(4), curve=u(0, 0.05)), bc, rot))
    if b.present("back_frame"):
        posts = [g.bar((sx * sw * 0.48, sh - 0.02, -sd / 2 + 0.03), (sx * sw * 0.48, sh + bh + 0.05, -sd / 2 - bh * np.sin(tilt) + 0.03),
                       0.015, b.seg(6, 4)) for sx in (-1, 1)]
        b.leaf("back_frame", back, *posts)
    if b.present("arm"):
        ah = u(0.18, 0.28)
        for sx, q in ((-1, "L"), (1, "R")):
            x = sx * (sw / 2 + 0.03)
            rest = g.place(g.box((0.05, 0.03, sd * 0.8), (1, 1, b.seg(3)), 0.5), (x, sh + ah, 0.0))
            post = g.bar((x, sh, sd * 0.3), (x, sh + ah - 0.01, sd * 0.3), 0.015, b.seg(6, 4))  # looks like a leg
            b.leaf("arm", None, rest, post, qualifier=q)
    if base == "four_leg":
        lr = u(0.015, 0.03)
        splay = u(0.0, 0.05)
        corners = [(-1, 1, "FL"), (1, 1, "FR"), (-1, -1, "BL"), (1, -1, "BR")]
        for sx, sz, q in corners:
            top = (sx * (sw / 2 - 0.04), sh - st / 2 + 0.01, sz * (sd / 2 - 0.04))
            bot = (sx * (sw / 2 - 0.04 + splay), 0.0, sz * (sd / 2 - 0.04 + splay))
            if b.rng.random() < 0.5:
                b.leaf("leg", None, g.bar(top, bot, lr, b.seg(8, 4)), qualifier=q)
            else:
                c = (np.array(top) + bot) / 2
                b.leaf("leg", None, g.place(g.box((lr * 2, sh, lr * 2), (1, b.seg(3), 1)), c), qualifier=q)
        if b.present("stretcher"):
            y = sh * u(0.2, 0.4)
            for (a, c) in (((-1, 1), (-1, -1)), ((1, 1), (1, -1))):
                p0 = (a[0] * (sw / 2 - 0.04 + splay * 0.7), y, a[1] * (sd / 2 - 0.04 + splay * 0.7))
                p1 = (c[0] * (sw / 2 - 0.04 + splay * 0.7), y, c[1] * (sd / 2 - 0.04 + splay * 0.7))
                b.leaf("stretcher", None, g.bar(p0, p1, lr * 0.6, b.seg(6, 4)))
    else:
        b.leaf("column", None, g.place(g.cylinder(0.025, sh - 0.1, b.seg(12, 6)), (0, (sh - 0.1) / 2 + 0.07, 0)))
        rad = u(0.28, 0.35)
        wheels = b.present("wheel")
        for k, (x, z) in enumerate(ring_positions(5, rad, b.uniform(0, 1))):
            b.leaf("leg", None, g.bar((x * 0.08, 0.1, z * 0.08), (x, 0.06, z), 0.02, b.seg(6, 4)), qualifier=str(k + 1))
            if wheels:
                w = g.place(g.cylinder(0.03, 0.025, b.seg(10, 6)), (x, 0.03, z), AXLE_X)
                fork = g.place(g.box((0.035, 0.02, 0.02)), (x, 0.062, z))
                b.leaf("wheel", None, w, fork, qualifier=str(k + 1))


CHAIR = CategoryGrammar(
    "chair", CHAIR_PARTS, CHAIR_INIT,
    {"base": {"four_leg": 0.65, "swivel": 0.35}, "back_style": {"panel": 0.7, "slats": 0.3}},
    build_chair, ("chair", "Chair", "stuhl", "silla", "chaise", "office chair", "model"), CHAIR_SYNONYMS,
    ("legrest", "backplate"),
)

# ============================================================================ table
TABLE_PARTS = (
    PartDef("top", "root", "top", 1.0, "1", ("top", "tabletop", "table top", "desktop", "board", "surface"),
            {"es": ("tablero",), "de": ("platte", "tischplatte"), "fr": ("plateau",)}),
    PartDef("top_panel", "top", None, 1.0, "1|planks", ("board", "plank", "panel")),
    PartDef("apron", "top", None, 0.5, "4"),  # never named
    PartDef("leg", "root", "leg", 1.0, "1|2|4", ("leg", "legs", "table leg", "support", "pedestal"),
            {"es": ("pata",), "de": ("bein", "tischbein"), "fr": ("pied",)}),
    PartDef("foot", "root", None, 1.0, "1|4", (), variant="base=pedestal"),  # never named
    PartDef("stretcher", "root", None, 0.35, "2-4", (), variant="base=four_leg"),  # never named
    PartDef("shelf", "root", None, 0.2, "1", ("shelf",), {"de": ("ablage",)}),
)
TABLE_SYNONYMS = {"top": ["top", "tabletop", "desktop"], "leg": ["leg", "tableleg"]}
TABLE_INIT = {"top": 1.9, "leg": 6.4}


def build_table(b) -> None:
    """A four-legged, pedestal or trestle table (rectangular or round top)."""
    u = b.uniform
    base = b.variant("base")
    round_top = b.rng.random() < (0.6 if base == "pedestal" else 0.15)
    W, D = u(0.8, 2.0), u(0.6, 1.0)
    if round_top:
        D = W = u(0.7, 1.3)
    H, t = u(0.65, 0.78), u(0.02, 0.06)
    top = b.part("top")
    if round_top:
        b.leaf("top_panel", top, g.place(g.cylinder(W / 2, t, b.seg(32, 10), b.seg(1, 1)), (0, H - t / 2, 0)))
    elif b.rng.random() < 0.2:  # planks: one part, many components
        n = int(b.rng.integers(4, 8))
        planks = [g.place(g.box((W, t, D / n * 0.95), (b.seg(4), 1, 1)), (0, H - t / 2, z))
                  for z in np.linspace(-D / 2 + D / n / 2, D / 2 - D / n / 2, n)]
        b.leaf("top_panel", top, *planks)
    else:
        b.leaf("top_panel", top, g.place(g.box((W, t, D), (b.seg(6), 1, b.seg(4)), u(0, 0.3)), (0, H - t / 2, 0)))
    lr = u(0.02, 0.05)
    if base == "four_leg":
        if not round_top and b.present("apron"):
            for (sx, sz, w, d) in ((0, 1, W * 0.9, 0.02), (0, -1, W * 0.9, 0.02), (1, 0, 0.02, D * 0.9), (-1, 0, 0.02, D * 0.9)):
                b.leaf("apron", top, g.place(g.box((w, 0.08, d), (b.seg(3), 1, 1)), (sx * W * 0.44, H - t - 0.045, sz * D * 0.44)))
        for sx, sz, q in ((-1, 1, "FL"), (1, 1, "FR"), (-1, -1, "BL"), (1, -1, "BR")):
            x, z = sx * (W / 2 - 0.07) * (0.7 if round_top else 1), sz * (D / 2 - 0.07) * (0.7 if round_top else 1)
            leg = g.box((lr * 2, H - t, lr * 2), (1, b.seg(4), 1))
            if b.rng.random() < 0.4:
                leg = g.taper(leg, 1, -0.4)  # thicker at the top; taper about the leg's own axis
            b.leaf("leg", None, g.place(leg, (x, (H - t) / 2, z)), qualifier=q)
        if b.present("stretcher"):
            y = H * u(0.15, 0.35)
            for sx in (-1, 1):
                b.leaf("stretcher", None, g.bar((sx * (W / 2 - 0.07), y, -(D / 2 - 0.07)), (sx * (W / 2 - 0.07), y, D / 2 - 0.07), lr * 0.5, 6))
    elif base == "pedestal":
        b.leaf("leg", None, g.place(g.lathe([lr * 3, lr * 2, lr * 2, lr * 3.5], [0.05, 0.15, H - t - 0.1, H - t - 0.01], b.seg(14, 6)), (0, 0, 0)))
        if b.rng.random() < 0.5:
            b.leaf("foot", None, g.place(g.cylinder(W * 0.3, 0.04, b.seg(24, 8)), (0, 0.03, 0)))
        else:
            feet = [g.bar((x * 0.1, 0.08, z * 0.1), (x, 0.02, z), 0.025, 6) for x, z in ring_positions(4, W * 0.35)]
            b.leaf("foot", None, *feet)
    else:  # trestle: two panel legs
        for sx, q in ((-1, "L"), (1, "R")):
            b.leaf("leg", None, g.place(g.panel(0.04, H - t, D * 0.8, 1, b.seg(3), 0), (sx * W * 0.4, (H - t) / 2, 0)), qualifier=q)
    if b.present("shelf") and not round_top:
        b.leaf("shelf", None, g.place(g.box((W * 0.8, 0.02, D * 0.8), (b.seg(3), 1, b.seg(2))), (0, H * 0.25, 0)))


TABLE = CategoryGrammar(
    "table", TABLE_PARTS, TABLE_INIT,
    {"base": {"four_leg": 0.6, "pedestal": 0.25, "trestle": 0.15}},
    build_table, ("table", "Table", "desk", "mesa", "tisch", "model"), TABLE_SYNONYMS, ("tabletennis", "topology"),
)

# ============================================================================ sofa
SOFA_PARTS = (
    PartDef("frame", "root", None, 1.0, "1"),  # never named (the base and back frame)
    PartDef("back_pillow", "root", "backpillow", 0.9, "1-4", ("back pillow", "back cushion", "backpillow", "pillow", "cushion"),
            {"es": ("cojin",), "de": ("rueckenkissen", "kissen"), "fr": ("coussin",)}),
    PartDef("seat", "root", "seat", 1.0, "1-4", ("seat", "seat cushion", "cushion", "seats"),
            {"es": ("asiento",), "de": ("sitzkissen", "sitz"), "fr": ("assise",)}),
    PartDef("armrest", "root", None, 0.85, "2"),  # never named
    PartDef("feet", "root", "feet", 0.8, "4-6", ("feet", "foot", "leg", "legs"),
            {"es": ("pata",), "de": ("fuss", "fuesse"), "fr": ("pied",)}),
    PartDef("throw_pillow", "root", None, 0.3, "1-3", ("pillow", "cushion"), {"de": ("kissen",)}),
)
SOFA_SYNONYMS = {"backpillow": ["backpillow", "backcushion"], "seat": ["seat", "seatcushion"],
                 "feet": ["feet", "foot", "leg"]}
SOFA_INIT = {"backpillow": 4.7, "seat": 2.7, "feet": 3.1}


def build_sofa(b) -> None:
    """A two- to four-seat sofa: frame, seat cushions, back cushions, arms, feet."""
    u = b.uniform
    n = int(b.rng.integers(1, 5))
    cw = u(0.5, 0.7)
    W, D, H = n * cw + 0.3, u(0.8, 1.0), u(0.7, 0.9)
    hb = u(0.2, 0.35)  # base top
    frame = [g.place(g.box((W, hb - 0.1, D), (b.seg(6), 1, b.seg(3)), u(0, 0.5)), (0, 0.1 + (hb - 0.1) / 2, 0)),
             g.place(g.box((W, H - 0.1, 0.15), (b.seg(6), b.seg(3), 1), u(0, 0.5)), (0, 0.1 + (H - 0.1) / 2, -D / 2 + 0.075))]
    b.leaf("frame", None, *frame)
    xs = np.linspace(-W / 2 + 0.15 + cw / 2, W / 2 - 0.15 - cw / 2, n)
    single = b.variant("cushions") == "single"
    ct = u(0.1, 0.18)
    if single:
        b.leaf("seat", None, g.place(g.box((n * cw, ct, D * 0.8), (b.seg(6), 1, b.seg(3)), 0.7), (0, hb + ct / 2 - 0.01, 0.05)))
    else:
        for k, x in enumerate(xs):
            b.leaf("seat", None, g.place(g.box((cw * 0.97, ct, D * 0.8), (b.seg(3), 1, b.seg(3)), 0.7), (x, hb + ct / 2 - 0.01, 0.05)),
                   qualifier=str(k + 1))
    if b.present("back_pillow"):
        bh = H - hb - ct
        for k, x in enumerate(xs):
            pil = g.place(g.box((cw * 0.95, bh * 0.9, 0.16), (b.seg(3), b.seg(3), 1), 0.8), (x, hb + ct + bh * 0.45, -D / 2 + 0.2),
                          g.rotation("x", -0.15))
            b.leaf("back_pillow", None, pil, qualifier=str(k + 1))
    if b.present("armrest"):
        ah = H * u(0.55, 0.8)
        for sx, q in ((-1, "L"), (1, "R")):
            b.leaf("armrest", None, g.place(g.box((0.15, ah - 0.1, D), (1, b.seg(3), b.seg(3)), u(0.2, 0.8)),
                                            (sx * (W / 2 - 0.07), 0.1 + (ah - 0.1) / 2, 0.005)), qualifier=q)
    if b.present("feet"):
        nf = 4 if W < 2.0 or b.rng.random() < 0.5 else 6
        xs_f = [-W / 2 + 0.08, W / 2 - 0.08] + ([0.0] if nf == 6 else [])
        for x in xs_f:
            for z in (-D / 2 + 0.08, D / 2 - 0.08):
                f = g.place(g.cone(0.03, 0.02, 0.1, b.seg(8, 5)), (x, 0.05, z)) if b.rng.random() < 0.5 else \
                    g.place(g.box((0.05, 0.1, 0.05)), (x, 0.05, z))
                b.leaf("feet", None, f)
    if b.present("throw_pillow"):
        for k in range(int(b.rng.integers(1, 4))):
            x = u(-W / 3, W / 3)
            b.leaf("throw_pillow", None, g.place(g.box((0.35, 0.35, 0.1), (2, 2, 1), 0.9), (x, hb + ct + 0.2, -D / 2 + 0.35),
                                                 g.rotation("z", u(-0.3, 0.3))))


SOFA = CategoryGrammar(
    "sofa", SOFA_PARTS, SOFA_INIT, {"cushions": {"separate": 0.75, "single": 0.25}},
    build_sofa, ("sofa", "couch", "Sofa", "settee", "sofa_3seat", "model"), SOFA_SYNONYMS, ("pillowcase",),
)
