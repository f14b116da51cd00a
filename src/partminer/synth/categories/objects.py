"""Grammars and procedural geometry of guitars and rifles.

Frame: +Y up, +Z front. A guitar stands upright (neck up, strings facing +Z); a rifle lies
along z with the muzzle at +Z.
"""

from __future__ import annotations

import numpy as np

from .. import geometry as g
from ..grammar import CategoryGrammar, PartDef
from ._common import AXIS_Z, AXLE_X

# ============================================================================ guitar
GUITAR_PARTS = (
    PartDef("body", "root", "body", 1.0, "1", ("body", "guitar body", "corpus", "soundbox"),
            {"es": ("cuerpo", "caja"), "de": ("korpus", "koerper"), "fr": ("corps", "caisse")}),
    PartDef("body_shell", "body", None, 1.0, "1", ("top", "shell", "back")),
    PartDef("pickguard", "body", None, 0.6, "1"),  # never named
    PartDef("bridge", "body", None, 1.0, "1"),  # never named
    PartDef("pickup", "body", None, 1.0, "1-3", ("pickup", "pickups"), {"de": ("tonabnehmer",)}, variant="kind=electric"),
    PartDef("knobs", "body", None, 1.0, "2-4", ("knob", "knobs", "volume"), variant="kind=electric"),
    PartDef("soundhole", "body", None, 1.0, "1", ("soundhole", "rosette"), variant="kind=acoustic"),
    PartDef("neck", "root", "neck", 1.0, "1", ("neck", "guitar neck", "fretboard", "fingerboard"),
            {"es": ("mastil", "diapason"), "de": ("hals",), "fr": ("manche",)}),
    PartDef("neck_shaft", "neck", None, 1.0, "1", ("neck", "shaft")),
    PartDef("frets", "neck", None, 0.9, "12-24"),  # never named
    PartDef("headstock", "neck", None, 1.0, "1", ("head", "headstock", "peghead"), {"de": ("kopf",), "fr": ("tete",)}),
    PartDef("tuners", "neck", None, 1.0, "6"),  # never named
    PartDef("strings", "root", None, 0.85, "4-12", ("strings", "string"), {"es": ("cuerdas",), "de": ("saiten",), "fr": ("cordes",)}),
)
GUITAR_SYNONYMS = {"neck": ["neck", "guitarneck", "fretboard", "fingerboard"], "body": ["body", "guitarbody", "soundbox"]}
GUITAR_INIT = {"neck": 3.1, "body": 0.8}


def _guitar_outline(n, w_low, w_up, waist, h):
    """(n, 2) outline of a figure-eight guitar body in x (width) and y (height)."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    y = -np.cos(t) * h / 2
    s = (y + h / 2) / h  # 0 at the bottom, 1 at the top
    width = w_low * (1 - s) + w_up * s
    width = width * (1 - waist * np.exp(-((s - 0.58) / 0.12) ** 2)) * np.sqrt(np.clip(np.sin(t) ** 2, 0, 1) ** 0.8)
    return np.stack([np.sign(np.sin(t)) * width / 2, y], 1)


def build_guitar(b) -> None:
    """An acoustic or electric guitar standing upright, strings facing +Z."""
    u = b.uniform
    kind = b.variant("kind")
    h = u(0.42, 0.52)
    wl = u(0.32, 0.4)
    wu = wl * u(0.7, 0.85)
    depth = u(0.08, 0.12) if kind == "acoustic" else u(0.035, 0.05)
    body = b.part("body")
    outline = _guitar_outline(b.seg(40, 16), wl, wu, u(0.15, 0.3) if kind == "acoustic" else u(0.05, 0.3), h)
    b.leaf("body_shell", body, g.extrude(outline, depth, b.seg(2, 1)))
    if b.present("pickguard"):
        pg = _guitar_outline(b.seg(16, 8), wl * 0.3, wu * 0.3, 0.0, h * 0.3)
        b.leaf("pickguard", body, g.place(g.extrude(pg, 0.003), (wl * 0.15, -h * 0.05, depth / 2 + 0.002)))
    b.leaf("bridge", body, g.place(g.box((wl * 0.35, 0.025, 0.012), (b.seg(2, 1), 1, 1)), (0, -h * 0.25, depth / 2 + 0.006)))
    if kind == "electric":
        n = int(b.rng.integers(1, 4))
        pk = [g.place(g.box((0.07, 0.02, 0.012), (2, 1, 1), 0.3), (0, -h * 0.15 + 0.05 * k, depth / 2 + 0.006)) for k in range(n)]
        b.leaf("pickup", body, *pk)
        nk = int(b.rng.integers(2, 5))
        kn = [g.place(g.cylinder(0.012, 0.012, b.seg(10, 6)), (wl * 0.3, -h * 0.3 + 0.03 * k, depth / 2 + 0.006), AXIS_Z)
              for k in range(nk)]
        b.leaf("knobs", body, *kn)
    else:
        r = wu * 0.22
        b.leaf("soundhole", body, g.place(g.torus(r, 0.006, b.seg(24, 8), 4), (0, h * 0.08, depth / 2 + 0.002), AXIS_Z))
    nl = u(0.42, 0.5)
    neck = b.part("neck")
    y0 = h / 2 - 0.03
    b.leaf("neck_shaft", neck, g.place(g.box((0.05, nl, 0.03), (1, b.seg(6), 1), 0.1), (0, y0 + nl / 2, 0)))
    if b.present("frets"):
        nfr = int(b.rng.integers(12, 25))
        ys = y0 + nl * (1 - 2 ** (-np.arange(1, nfr + 1) / 12) * 1.0) * 1.6
        frets = [g.place(g.box((0.05, 0.003, 0.004)), (0, y, 0.017)) for y in ys if y < y0 + nl - 0.01]
        b.leaf("frets", neck, *frets)
    hl = u(0.14, 0.2)
    hs = g.place(g.box((0.08, hl, 0.018), (1, b.seg(3), 1), 0.15), (0, y0 + nl * 0.93 + hl / 2, -0.005))  # overlaps the rounded shaft end
    b.leaf("headstock", neck, hs)
    nt = 6 if b.rng.random() < 0.85 else 4
    tuners = []
    for k in range(nt):
        side = -1 if (k < nt // 2 or b.variant("kind") == "electric" and b.rng.random() < 0.0) else 1
        y = y0 + nl + 0.025 + (hl - 0.04) * (k % (nt // 2)) / max(1, nt // 2 - 1)
        tuners.append(g.place(g.cylinder(0.006, 0.03, 6), (side * 0.055, y, -0.005), AXLE_X))
    b.leaf("tuners", neck, *tuners)
    if b.present("strings"):
        ns = nt
        ys, ye = -h * 0.25, y0 + nl
        st = [g.bar((x, ys, depth / 2 + 0.012 + 0.004), (x * 0.6, ye, 0.02), 0.0008, 3) for x in np.linspace(-0.02, 0.02, ns)]
        b.leaf("strings", None, *st)


GUITAR = CategoryGrammar(
    "guitar", GUITAR_PARTS, GUITAR_INIT, {"kind": {"acoustic": 0.45, "electric": 0.55}},
    build_guitar, ("guitar", "Guitar", "guitarra", "gitarre", "guitare", "model"), GUITAR_SYNONYMS, ("bodyshell",),
)

# ============================================================================ rifle
RIFLE_PARTS = (
    PartDef("receiver", "root", None, 1.0, "1"),  # never named
    PartDef("barrel", "root", "barrel", 1.0, "1", ("barrel", "gun barrel", "muzzle", "cannon"),
            {"es": ("canon",), "de": ("lauf",), "fr": ("canon",)}),
    PartDef("stock", "root", "stock", 0.95, "1", ("stock", "buttstock", "butt"),
            {"es": ("culata",), "de": ("schaft", "kolben"), "fr": ("crosse",)}),
    PartDef("scope", "root", "scope", 0.5, "1", ("scope", "sight", "telescope", "optic"),
            {"es": ("mira",), "de": ("zielfernrohr",), "fr": ("lunette",)}),
    PartDef("bipod", "root", "bipod", 0.25, "1", ("bipod", "stand"),
            {"es": ("bipode",), "de": ("zweibein",), "fr": ("bipied",)}),
    PartDef("magazine", "root", None, 0.8, "1"),  # never named
    PartDef("grip", "root", None, 0.9, "1"),  # never named
    PartDef("trigger", "root", None, 1.0, "1", ("trigger",), {"de": ("abzug",), "fr": ("detente",)}),
    PartDef("handguard", "root", None, 0.6, "1", ("handguard", "forend", "foregrip")),
)
RIFLE_SYNONYMS = {"barrel": ["barrel", "gunbarrel"], "bipod": ["bipod"], "scope": ["scope", "telescope", "riflescope"],
                  "stock": ["stock", "buttstock"]}
RIFLE_INIT = {"barrel": 1.2, "bipod": 1.7, "scope": 3.2, "stock": 3.2}


def build_rifle(b) -> None:
    """A bolt-action or assault rifle lying along z (muzzle +Z)."""
    u = b.uniform
    kind = b.variant("kind")
    rl = u(0.25, 0.4)
    rh = u(0.06, 0.1)
    b.leaf("receiver", None, g.place(g.box((0.045, rh, rl), (1, b.seg(2), b.seg(4)), u(0, 0.5)), (0, 0, 0)))
    bl = u(0.4, 0.7)
    br = u(0.01, 0.018)
    barrel = [g.place(g.cylinder(br, bl, b.seg(12, 6), b.seg(3, 1)), (0, rh * 0.2, rl / 2 + bl / 2 - 0.02), AXIS_Z)]
    if b.rng.random() < 0.5:
        barrel.append(g.place(g.cylinder(br * 1.6, 0.05, b.seg(12, 6)), (0, rh * 0.2, rl / 2 + bl - 0.01), AXIS_Z))  # muzzle brake
    b.leaf("barrel", None, *barrel)
    if b.present("stock"):
        sl = u(0.25, 0.35)
        t = np.array([[-0.5, -0.5], [0.5, -0.9], [0.5, 0.5], [-0.5, 0.45]])
        outline = np.stack([t[:, 0] * sl, t[:, 1] * rh * 1.4], 1)[::-1]
        outline = np.stack([np.interp(np.linspace(0, 4, b.seg(12, 4), endpoint=False), np.arange(5),
                                      np.append(outline[:, k], outline[0, k])) for k in range(2)], 1)
        st = g.extrude(outline, 0.04)
        st = (st[0][:, [2, 1, 0]] * [1, 1, 1], st[1][:, ::-1].copy())
        b.leaf("stock", None, g.place(st, (0, -rh * 0.3, -rl / 2 - sl / 2 + 0.03)))
    if b.present("grip"):
        b.leaf("grip", None, g.place(g.box((0.035, 0.1, 0.04), (1, b.seg(2), 1), 0.5), (0, -rh / 2 - 0.04, -rl * 0.25), g.rotation("x", 0.3)))
    b.leaf("trigger", None, g.place(g.box((0.008, 0.03, 0.008)), (0, -rh / 2 - 0.012, -rl * 0.1)),
           g.place(g.torus(0.022, 0.004, b.seg(12, 6), 4), (0, -rh / 2 - 0.015, -rl * 0.1), g.rotation("z", np.pi / 2)))
    if b.present("magazine") and kind == "assault":
        b.leaf("magazine", None, g.place(g.box((0.03, 0.15, 0.06), (1, b.seg(3), 1), 0.2), (0, -rh / 2 - 0.07, rl * 0.15), g.rotation("x", -0.2)))
    elif b.present("magazine"):
        b.leaf("magazine", None, g.place(g.box((0.03, 0.04, 0.08), (1, 1, 1), 0.2), (0, -rh / 2 - 0.015, rl * 0.1)))
    if b.present("handguard"):
        b.leaf("handguard", None, g.place(g.box((0.05, rh * 0.8, bl * 0.4), (1, b.seg(2), b.seg(3)), 0.6), (0, rh * 0.05, rl / 2 + bl * 0.2)))
    if b.present("scope"):
        sc = u(0.18, 0.3)
        y = rh / 2 + 0.04
        tube_ = g.place(g.lathe([0.025, 0.025, 0.016, 0.016, 0.03, 0.03], [-sc / 2, -sc / 2 + 0.05, -sc / 2 + 0.07, sc / 2 - 0.07,
                                                                          sc / 2 - 0.04, sc / 2], b.seg(14, 6)), (0, y, 0), AXIS_Z)
        rings = [g.place(g.torus(0.018, 0.004, b.seg(12, 6), 4), (0, y, z), AXIS_Z) for z in (-sc / 4, sc / 4)]
        mounts = [g.place(g.box((0.02, 0.025, 0.015)), (0, y - 0.03, z)) for z in (-sc / 4, sc / 4)]
        b.leaf("scope", None, tube_, *rings, *mounts)
    if b.present("bipod"):
        z = rl / 2 + bl * 0.6
        legs = [g.bar((0, rh * 0.2 - 0.02, z), (sx * 0.08, -0.2, z + 0.05), 0.006, 6) for sx in (-1, 1)]
        clamp = g.place(g.cylinder(br * 2, 0.03, b.seg(10, 6)), (0, rh * 0.2, z), AXIS_Z)
        b.leaf("bipod", None, clamp, *legs)


RIFLE = CategoryGrammar(
    "rifle", RIFLE_PARTS, RIFLE_INIT, {"kind": {"bolt": 0.45, "assault": 0.55}},
    build_rifle, ("rifle", "gun", "Rifle", "weapon", "gewehr", "fusil", "model"), RIFLE_SYNONYMS, ("stockade",),
)
