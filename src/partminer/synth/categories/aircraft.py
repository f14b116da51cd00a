"""Grammar and procedural geometry of airplanes (airliner, propeller plane, fighter).

Frame: +Y up, +Z front (the nose points to +Z), wings along x.
"""

from __future__ import annotations

import numpy as np

from .. import geometry as g
from ..grammar import CategoryGrammar, PartDef
from ._common import AXIS_Z

PLANE_PARTS = (
    PartDef("body", "root", "body", 1.0, "1", ("body", "fuselage", "hull", "main body"),
            {"es": ("fuselaje",), "de": ("rumpf",), "fr": ("fuselage",)}),
    PartDef("cockpit", "root", None, 0.8, "1"),  # never named (canopy / cockpit glass)
    PartDef("wing", "root", "wing", 1.0, "2", ("wing", "wings", "main wing"),
            {"es": ("ala",), "de": ("fluegel", "tragflaeche"), "fr": ("aile",)}),
    PartDef("tail", "root", "tail", 1.0, "1", ("tail", "empennage", "tail section"),
            {"es": ("cola",), "de": ("leitwerk", "heck"), "fr": ("queue",)}),
    PartDef("stabilizer", "tail", None, 1.0, "2", ("stabilizer", "elevator", "horizontal stabilizer"),
            {"de": ("hoehenleitwerk",), "fr": ("stabilisateur",)}),
    PartDef("fin", "tail", None, 1.0, "1|2", ("fin", "rudder", "vertical stabilizer"),
            {"de": ("seitenleitwerk",), "fr": ("derive",)}),
    PartDef("engine", "root", "engine", 0.95, "1-4", ("engine", "engines", "turbine", "jet engine", "motor"),
            {"es": ("motor",), "de": ("triebwerk",), "fr": ("moteur", "reacteur")}),
    PartDef("propeller", "root", None, 1.0, "1-4", ("propeller", "prop", "blades"), {"de": ("propeller",), "fr": ("helice",)},
            variant="type=propeller"),
    PartDef("missile", "root", "missile", 0.6, "2-6", ("missile", "missiles", "rocket", "weapon"),
            {"es": ("misil",), "de": ("rakete",), "fr": ("missile",)}, variant="type=fighter"),
    PartDef("landing_gear", "root", None, 0.7, "3"),  # never named
)
PLANE_SYNONYMS = {"body": ["body", "fuselage", "mainbody"], "wing": ["wing", "mainwing"],
                  "tail": ["tail", "empennage", "tailsection"],
                  "engine": ["engine", "turbine", "jetengine", "motor"], "missile": ["missile", "rocket"]}
PLANE_INIT = {"wing": 5.9, "engine": 5.5, "body": 2.3, "tail": 1.5, "missile": 0.4}


def _wing(span, root_chord, tip_chord, thick, sweep, b, dihedral=0.0):
    """A tapered wing panel along +x from x = 0 (an extruded airfoil, then sheared and tapered)."""
    t = np.linspace(0, 2 * np.pi, b.seg(12, 6), endpoint=False)
    foil = np.stack([0.5 * np.cos(t), thick * np.sin(t) * (0.6 + 0.4 * np.cos(t))], 1)  # chord along first coord
    v, f = g.extrude(foil, 1.0, b.seg(4, 1))  # extrude along z -> span
    s = v[:, 2] + 0.5  # 0 at the root, 1 at the tip
    chord = root_chord + (tip_chord - root_chord) * s
    out = np.stack([s * span, v[:, 1] * chord + s * span * dihedral, v[:, 0] * chord - s * span * sweep], 1)
    return out, f


def build_airplane(b) -> None:
    """An airliner, a propeller plane or a fighter."""
    u = b.uniform
    kind = b.variant("type")
    power = "propeller" if kind == "propeller" else "jet"
    L = u(20, 60) if kind == "airliner" else u(8, 18)
    R = L * (u(0.045, 0.06) if kind == "airliner" else u(0.05, 0.08))
    n = b.seg(16, 6)
    zs = np.linspace(-L / 2, L / 2, b.seg(14, 6))
    prof = np.where(zs > L * 0.3, np.sqrt(np.clip(1 - ((zs - L * 0.3) / (L * 0.2)) ** 2, 0.01, 1)), 1.0)
    prof *= np.where(zs < -L * 0.2, 1 - 0.7 * (-L * 0.2 - zs) / (L * 0.3), 1.0)
    rad = np.concatenate([[0.0], R * prof, [0.0]])
    ys = np.concatenate([[zs[0]], zs, [zs[-1]]])
    fus = g.place(g.lathe(rad, ys, n), (0, 0, 0), AXIS_Z)
    b.leaf("body", None, fus)
    if b.present("cockpit"):
        b.leaf("cockpit", None, g.place(g.ellipsoid((R * 0.6, R * 0.45, L * 0.06), b.seg(10, 6)), (0, R * 0.75, L * 0.33)))
    span = L * (u(0.4, 0.55) if kind != "fighter" else u(0.25, 0.35))
    chord = L * (u(0.12, 0.18) if kind != "fighter" else u(0.25, 0.35))
    sweep = u(0.2, 0.6) if kind != "propeller" else u(0.0, 0.1)
    wy = -R * 0.3 if kind == "airliner" else (R * 0.6 if b.rng.random() < 0.4 else -R * 0.2)
    wz = L * u(-0.05, 0.1)
    tipc = chord * u(0.25, 0.6)
    for sx, q in ((-1, "left"), (1, "right")):
        v, f = _wing(span, chord, tipc, 0.12, sweep, b, dihedral=u(0, 0.08))
        v = v + [R * 0.5, 0, 0]
        if sx < 0:
            v, f = g.mirror_x((v, f))
        b.leaf("wing", None, g.place((v, f), (0, wy, wz)), qualifier=q)
    tail = b.part("tail")
    hs, hc = span * u(0.25, 0.4), chord * u(0.4, 0.6)
    for sx, q in ((-1, "left"), (1, "right")):
        v, f = _wing(hs, hc, hc * 0.5, 0.1, sweep, b)
        v = v + [R * 0.2, 0, 0]
        if sx < 0:
            v, f = g.mirror_x((v, f))
        b.leaf("stabilizer", tail, g.place((v, f), (0, R * 0.1, -L / 2 + hc * 0.6)), qualifier=q)
    nfin = 2 if kind == "fighter" and b.rng.random() < 0.6 else 1
    for k in range(nfin):
        v, f = _wing(span * u(0.2, 0.3), hc * 1.2, hc * 0.5, 0.1, sweep, b)
        v = v @ g.rotation("z", np.pi / 2 - (0.3 * (k * 2 - 1) if nfin == 2 else 0)).T
        b.leaf("fin", tail, g.place((v, f), ((k - 0.5) * R * 0.8 if nfin == 2 else 0, R * 0.4, -L / 2 + hc * 0.9)))
    if b.present("engine"):
        if power == "jet" and kind == "airliner":
            ne = 2 if b.rng.random() < 0.7 else 4
            xs = [span * 0.35] if ne == 2 else [span * 0.3, span * 0.6]
            for x in xs:
                for sx, q in ((-1, "L"), (1, "R")):
                    c = np.array([sx * (x + R * 0.5), wy - R * 0.5, wz + chord * 0.3 - x * sweep])
                    nac = g.place(g.lathe([R * 0.3, R * 0.36, R * 0.34, R * 0.2], [-1, -0.8, 0.4, 1.0], b.seg(14, 6)),
                                  c, AXIS_Z, scale=(1, chord * 0.5, 1))
                    fan = g.place(g.cylinder(R * 0.28, chord * 0.05, b.seg(14, 6)), c + [0, 0, chord * 0.4], AXIS_Z)
                    pylon = g.place(g.box((R * 0.06, R * 0.4, chord * 0.5)), c + [0, R * 0.3, 0])
                    b.leaf("engine", None, nac, fan, pylon, qualifier=q)
        elif power == "jet":
            b.leaf("engine", None, g.place(g.cylinder(R * 0.55, L * 0.15, b.seg(14, 6)), (0, 0, -L / 2 + L * 0.05), AXIS_Z))
        else:
            ne = 1 if b.rng.random() < 0.5 else 2
            spots = [(0.0, L / 2 - L * 0.02)] if ne == 1 else [(-span * 0.35, wz + chord * 0.5), (span * 0.35, wz + chord * 0.5)]
            for x, z in spots:
                c = np.array([x, wy if ne == 2 else 0, z])
                b.leaf("engine", None, g.place(g.lathe([R * 0.5, R * 0.5, R * 0.2], [-1.0, 0.6, 1.0], b.seg(12, 6)), c, AXIS_Z,
                                                 scale=(1, L * 0.05, 1)), qualifier="L" if x < 0 else ("R" if x > 0 else None))
                hub = g.place(g.ellipsoid((R * 0.15, R * 0.15, R * 0.25), b.seg(8, 6)), c + [0, 0, L * 0.06])
                blades = [g.place(g.box((R * 0.12, R * 1.6, R * 0.03)), c + [0, 0, L * 0.065], g.rotation("z", a))
                          for a in np.linspace(0, np.pi, int(b.rng.integers(2, 5)), endpoint=False)]
                b.leaf("propeller", None, hub, *blades)
    if kind == "fighter" and b.present("missile"):
        nm = int(b.rng.integers(1, 4))
        for k in range(nm):
            for sx, q in ((-1, "L"), (1, "R")):
                x = R + span * (0.3 + 0.25 * k)
                c = np.array([sx * x, wy - R * 0.3, wz - x * sweep])
                body = g.place(g.cylinder(R * 0.08, L * 0.12, b.seg(10, 5)), c, AXIS_Z)
                nose = g.place(g.cone(R * 0.08, 0.001, R * 0.3, b.seg(10, 5)), c + [0, 0, L * 0.06 + R * 0.16], AXIS_Z)
                fins = [g.place(g.box((R * 0.25, 0.005 * L, R * 0.2)), c - [0, 0, L * 0.05], g.rotation("z", a)) for a in (0, np.pi / 2)]
                b.leaf("missile", None, body, nose, *fins, qualifier=f"{q}{k + 1}")
    if b.present("landing_gear"):
        for (x, z) in ((0, L * 0.35), (-R * 1.2, wz - chord * 0.2), (R * 1.2, wz - chord * 0.2)):
            strut = g.bar((x, -R * 0.8, z), (x, -R * 1.6, z), R * 0.05, 6)
            wheel = g.place(g.cylinder(R * 0.2, R * 0.12, b.seg(10, 6)), (x, -R * 1.65, z), g.rotation("z", np.pi / 2))
            b.leaf("landing_gear", None, strut, wheel)


AIRPLANE = CategoryGrammar(
    "airplane", PLANE_PARTS, PLANE_INIT,
    {"type": {"airliner": 0.5, "propeller": 0.25, "fighter": 0.25}},
    build_airplane, ("airplane", "plane", "aircraft", "jet", "avion", "flugzeug", "model"), PLANE_SYNONYMS,
    ("tailwheel", "wingtip"),
)
