"""Grammars and procedural geometry of the vehicles: car, bus, motorbike.

Frame: +Y up, +Z front, x across (left is -x when looking at the front). Units are metres before
the driver normalises the shape to the canonical frame.
"""

from __future__ import annotations

import numpy as np

from .. import geometry as g
from ..grammar import CategoryGrammar, PartDef
from ._common import AXIS_Z, AXLE_X, rim_parts, tire

# ============================================================================ car
CAR_PARTS = (
    PartDef("body", names=("body", "carbody", "chassis", "car"),
            foreign={"es": ("carroceria",), "de": ("karosserie",), "fr": ("carrosserie",)}),
    PartDef("body_panel", "body", names=("body", "shell", "bodywork", "main"),
            foreign={"es": ("carroceria",), "de": ("karosserie",), "fr": ("caisse",)}),
    PartDef("door", "body", "door", 1.0, "2|4", ("door", "doors", "door panel"),
            {"es": ("puerta",), "de": ("tuer", "tur"), "fr": ("portiere",)}),
    PartDef("window", "body", "window", 1.0, "4-6", ("window", "glass", "windshield", "windscreen", "glass window"),
            {"es": ("ventana", "parabrisas"), "de": ("fenster", "scheibe"), "fr": ("vitre", "pare brise")}),
    PartDef("hood", "body", "hood", 1.0, "1", ("hood", "bonnet", "engine cover"),
            {"es": ("capo",), "de": ("motorhaube",), "fr": ("capot",)}),
    PartDef("trunk", "body", "trunk", 0.9, "1", ("trunk", "boot", "trunk lid"),
            {"es": ("maletero",), "de": ("kofferraum",), "fr": ("coffre",)}),
    PartDef("roof", "body", "roof", 1.0, "1", ("roof", "rooftop", "top"),
            {"es": ("techo",), "de": ("dach",), "fr": ("toit",)}),
    PartDef("bumper", "body", "bumper", 1.0, "2", ("bumper", "bumpers", "fascia"),
            {"es": ("parachoques",), "de": ("stossstange",), "fr": ("parechoc",)}),
    PartDef("headlight", "body", "headlight", 1.0, "2", ("headlight", "headlamp", "head light", "light", "lamp"),
            {"es": ("faro",), "de": ("scheinwerfer",), "fr": ("phare",)}),
    PartDef("taillight", "body", None, 1.0, "2", ("taillight", "tail light", "brake light", "light"),
            {"es": ("piloto",), "de": ("ruecklicht",), "fr": ("feu arriere",)}),
    PartDef("mirror", "body", "mirror", 0.95, "2", ("mirror", "side mirror", "wing mirror", "rearview"),
            {"es": ("espejo", "retrovisor"), "de": ("spiegel",), "fr": ("retroviseur",)}),
    PartDef("spoiler", "body", "spoiler", 0.3, "1", ("spoiler", "rear wing", "wing"),
            {"es": ("aleron",), "de": ("heckfluegel",), "fr": ("aileron",)}),
    PartDef("exhaust", "body", "exhaust", 0.75, "1-2", ("exhaust", "exhaust pipe", "muffler", "tailpipe", "pipe"),
            {"es": ("escape",), "de": ("auspuff",), "fr": ("echappement",)}),
    PartDef("fender", "body", "fender", 0.4, "4", ("fender", "mudguard", "wheel arch", "arch"),
            {"es": ("guardabarros",), "de": ("kotfluegel",), "fr": ("garde boue",)}),
    PartDef("floor", "body", "floor", 0.6, "1", ("floor", "underbody", "floorpan", "bottom"),
            {"es": ("piso", "suelo"), "de": ("boden",), "fr": ("plancher",)}),
    PartDef("grille", "body", None, 0.85, "1"),  # never named
    PartDef("license_plate", "body", None, 0.6, "1-2"),  # never named
    PartDef("wheel", "root", "wheel", 1.0, "4", ("wheel", "wheels", "wheel assembly"),
            {"es": ("rueda",), "de": ("rad",), "fr": ("roue",)}),
    PartDef("tire", "wheel", "tire", 1.0, "1", ("tire", "tyre", "rubber"),
            {"es": ("neumatico",), "de": ("reifen",), "fr": ("pneu",)}),
    PartDef("rim", "wheel", "rim", 1.0, "1", ("rim", "rims", "alloy", "wheel rim"),
            {"es": ("llanta",), "de": ("felge",), "fr": ("jante",)}),
    PartDef("brake_disc", "wheel", None, 0.5, "1"),  # never named
    PartDef("interior", "root", None, 0.4, "1", ("interior", "cabin", "inside"),
            {"es": ("interior",), "de": ("innenraum",), "fr": ("interieur",)}),
    PartDef("steering_wheel", "interior", None, 1.0, "1", ("steering wheel", "steeringwheel"),
            {"es": ("volante",), "de": ("lenkrad",), "fr": ("volant",)}),
    PartDef("car_seat", "interior", None, 1.0, "2-4", ("seat", "seats", "chair"),
            {"es": ("asiento",), "de": ("sitz",), "fr": ("siege",)}),
)

CAR_SYNONYMS = {
    "wheel": ["wheel", "wheelassembly", "rueda"],
    "tire": ["tire", "tyre", "tires", "tyres"],
    "rim": ["rim", "wheelrim", "felge"],
    "door": ["door", "doorpanel"],
    "window": ["window", "windshield", "windscreen", "glass", "windowglass"],
    "hood": ["hood", "bonnet"],
    "trunk": ["trunk", "boot", "trunklid"],
    "roof": ["roof", "rooftop"],
    "bumper": ["bumper"],
    "headlight": ["headlight", "headlamp", "frontlight"],
    "mirror": ["mirror", "sidemirror", "wingmirror", "rearview"],
    "spoiler": ["spoiler", "rearwing"],
    "exhaust": ["exhaust", "exhaustpipe", "muffler", "tailpipe"],
    "fender": ["fender", "mudguard", "wheelarch"],
    "floor": ["floor", "underbody", "floorpan"],
}

CAR_INIT = {"wheel": 17.4, "mirror": 6.9, "window": 9.5, "fender": 1.1, "bumper": 15.2, "roof": 2.4,
            "exhaust": 7.2, "floor": 2.6, "trunk": 4.5, "door": 19.9, "spoiler": 2.8, "rim": 4.1,
            "headlight": 14.6, "hood": 12.2, "tire": 5.3}


def build_car(b) -> None:
    """A sedan/hatch/SUV-like car: body shell, cabin with windows and roof, panels, wheels."""
    u = b.uniform
    style = b.variant("style")
    L = u(3.6, 5.2)
    W = L * u(0.38, 0.46)
    wr = u(0.29, 0.38) * (1.15 if style == "suv" else 1.0)
    ww = u(0.18, 0.28)
    Hb = L * u(0.13, 0.17) * (1.25 if style == "suv" else 1.0)
    y0 = wr * u(0.45, 0.75)  # bottom of the body
    yt = y0 + Hb  # top of the lower body
    body = b.part("body")
    shell = g.box((W, Hb, L), (b.seg(6), b.seg(3), b.seg(14)), roundness=u(0.35, 0.85))
    v, f = shell
    v = v.copy()
    front = np.clip((v[:, 2] - 0.25 * L) / (0.25 * L), 0, 1)
    v[:, 1] -= u(0.0, 0.3) * Hb * front * (v[:, 1] > 0)  # the hood slopes down to the nose
    pillars = []
    hc = L * u(0.09, 0.13) * (1.2 if style == "suv" else 1.0)
    zc1 = L * u(0.02, 0.16)  # cabin front (base of the windshield)
    zc0 = -L * (u(0.28, 0.38) if style != "hatch" else u(0.4, 0.47))
    dz1, dz0 = hc * u(0.8, 1.6), hc * u(0.3, 1.0) * (0.3 if style == "hatch" else 1.0)
    cw = W * u(0.78, 0.9)
    for sx in (-1, 1):
        for (za, zb) in ((zc1, zc1 - dz1), (zc0, zc0 + dz0)):
            pillars.append(g.bar((sx * cw / 2, yt - 0.02, za), (sx * cw / 2 * 0.93, yt + hc, zb), 0.03, b.seg(6, 4)))
    b.leaf("body_panel", body, g.place((v, f), (0, y0 + Hb / 2, 0)), *pillars)
    # roof: a thin rounded slab on the pillars
    lr = (zc1 - dz1) - (zc0 + dz0)
    b.leaf("roof", body, g.place(g.box((cw * 0.96, 0.04, lr + 0.06), (b.seg(4), 1, b.seg(6)), 0.5),
                                 (0, yt + hc + 0.015, (zc1 - dz1 + zc0 + dz0) / 2)))
    # windows: windshield, rear window, side windows
    win = []
    for (za, zb, q) in ((zc1, zc1 - dz1, "front"), (zc0, zc0 + dz0, "rear")):
        ln = np.hypot(hc, za - zb)
        ang = np.arctan2(za - zb, hc) * (1 if q == "front" else -1)
        pane = g.panel(cw * 0.9, ln * 0.95, 0.012, b.seg(3), b.seg(2), curve=0.03)
        win.append((g.place(pane, (0, yt + hc / 2, (za + zb) / 2), g.rotation("x", ang)), q))
    nside = 2 if b.variant("doors") == "four_door" else 1
    zs = np.linspace(zc0 + dz0, zc1 - dz1, nside + 1)
    for sx, q in ((-1, "left"), (1, "right")):
        for k in range(nside):
            pane = g.panel(0.012, hc * 0.8, (zs[k + 1] - zs[k]) * 0.85, 1, b.seg(2), 0)
            win.append((g.place(pane, (sx * cw / 2 * 0.97, yt + hc * 0.45, (zs[k] + zs[k + 1]) / 2)), q))
    for comp, q in win:
        b.leaf("window", body, comp, qualifier=q)
    # doors: thin side panels, each with a handle (two components)
    ndoor = 2 if b.variant("doors") == "four_door" else 1
    dz = np.linspace(zc0 + 0.1 * L * 0.2, zc1 + 0.05 * L, ndoor + 1)
    for sx, side in ((-1, "L"), (1, "R")):
        for k in range(ndoor):
            ld = (dz[k + 1] - dz[k]) * 0.95
            zc = (dz[k] + dz[k + 1]) / 2
            door = g.panel(0.03, Hb * 0.8, ld, 1, b.seg(3), 0)
            door = g.place(door, (sx * (W / 2 + 0.01), y0 + Hb * 0.5, zc))
            handle = g.place(g.box((0.03, 0.025, 0.12), (1, 1, 1), 0.6), (sx * (W / 2 + 0.04), y0 + Hb * 0.72, zc + ld * 0.3))
            q = ("F" if k == ndoor - 1 else "R") + side if ndoor == 2 else side
            b.leaf("door", body, door, handle, qualifier=q)
    # hood and trunk lids
    lh = L / 2 - zc1 - 0.1
    hood = g.panel(W * 0.85, lh, 0.025, b.seg(4), b.seg(4), curve=0.02)
    b.leaf("hood", body, g.place(hood, (0, yt - 0.02, zc1 + lh / 2 + 0.05), g.rotation("x", np.pi / 2 + 0.08)))
    if b.present("trunk"):
        lt = max(0.25, zc0 + L / 2 - 0.15)
        trunk = g.panel(W * 0.85, lt, 0.025, b.seg(4), b.seg(2), curve=0.02)
        b.leaf("trunk", body, g.place(trunk, (0, yt - 0.01, -L / 2 + lt / 2 + 0.07), g.rotation("x", np.pi / 2 - 0.05)))
    # bumpers
    for sz, q in ((1, "front"), (-1, "rear")):
        bump = g.box((W * 1.02, Hb * u(0.22, 0.35), 0.16), (b.seg(6), 1, 1), roundness=0.7)
        b.leaf("bumper", body, g.place(bump, (0, y0 + Hb * 0.18, sz * (L / 2 + 0.02))), qualifier=q)
    # lights: headlights and taillights look alike (small ellipsoids); mirrors too
    hl = (u(0.1, 0.18), u(0.05, 0.09), u(0.05, 0.08))
    for sx, q in ((-1, "L"), (1, "R")):
        b.leaf("headlight", body, g.place(g.ellipsoid(hl, b.seg(10, 6)),
                                          (sx * W * 0.36, y0 + Hb * 0.62, L / 2 - 0.03)), qualifier=q)
        b.leaf("taillight", body, g.place(g.ellipsoid((hl[0] * 1.1, hl[1], hl[2] * 0.7), b.seg(10, 6)),
                                          (sx * W * 0.38, y0 + Hb * 0.7, -L / 2 + 0.02)), qualifier=q)
    if b.present("mirror"):
        for sx, q in ((-1, "L"), (1, "R")):
            c = np.array([sx * (W / 2 + 0.13), yt + 0.08, zc1 - 0.1])
            m = g.place(g.ellipsoid((0.09, 0.06, 0.05), b.seg(10, 6)), c)
            stalk = g.bar(c - [sx * 0.06, 0.02, 0], c - [sx * 0.17, 0.08, 0], 0.015, 5)
            b.leaf("mirror", body, m, stalk, qualifier=q)
    if b.present("spoiler"):
        wing = g.place(g.box((W * 0.9, 0.03, 0.25), (b.seg(4), 1, 1), 0.4), (0, yt + 0.22, -L / 2 + 0.2))
        struts = [g.bar((sx * W * 0.3, yt - 0.03, -L / 2 + 0.2), (sx * W * 0.3, yt + 0.2, -L / 2 + 0.22), 0.02, 5)
                  for sx in (-1, 1)]
        b.leaf("spoiler", body, wing, *struts)
    if b.present("exhaust"):
        for sx in ((0.3,) if b.rng.random() < 0.6 else (-0.3, 0.3)):
            pipe = g.place(g.cylinder(0.04, 0.3, b.seg(10, 6)), (sx * W, y0 + 0.02, -L / 2 - 0.05), AXIS_Z)
            b.leaf("exhaust", body, pipe, qualifier="L" if sx < 0 else "R")
    zw = L / 2 - L * u(0.17, 0.22)
    wheel_pos = [((-1, zw), "FL"), ((1, zw), "FR"), ((-1, -zw), "RL"), ((1, -zw), "RR")]
    if b.present("fender"):
        th = np.linspace(0.15, np.pi - 0.15, b.seg(10, 5))
        for (sx, z), q in wheel_pos:
            arc = np.stack([np.full_like(th, sx * (W / 2 + 0.02)), wr + (wr + 0.06) * np.sin(th), z + (wr + 0.06) * np.cos(th)], 1)
            b.leaf("fender", body, g.tube(arc, 0.035, b.seg(6, 4)), qualifier=q)
    if b.present("floor"):
        b.leaf("floor", body, g.place(g.box((W * 0.9, 0.03, L * 0.85), (b.seg(3), 1, b.seg(4))), (0, y0 - 0.03, 0)))
    if b.present("grille"):
        gw, gh = W * u(0.35, 0.6), Hb * u(0.2, 0.35)
        frame = g.place(g.box((gw, gh, 0.03), (2, 1, 1), 0.3), (0, y0 + Hb * 0.45, L / 2 + 0.01))
        slats = [g.place(g.box((gw * 0.9, 0.012, 0.02), (b.seg(2, 1), 1, 1)), (0, y0 + Hb * 0.45 + dy, L / 2 + 0.035))
                 for dy in np.linspace(-gh * 0.35, gh * 0.35, b.seg(4, 2))]
        b.leaf("grille", body, frame, *slats)
    if b.present("license_plate"):
        for sz in ((1, -1) if b.rng.random() < 0.6 else (-1,)):
            b.leaf("license_plate", body, g.place(g.box((0.5, 0.12, 0.01)), (0, y0 + Hb * 0.3, sz * (L / 2 + 0.12))))
    spokes = int(b.rng.integers(4, 11))
    disc = b.present("brake_disc")
    for (sx, z), q in wheel_pos:
        c = np.array([sx * (W / 2 - ww * 0.35), wr, z])
        wh = b.part("wheel", None, q)
        b.leaf("tire", wh, tire(b, c, wr, ww))
        b.leaf("rim", wh, *rim_parts(b, c + [sx * ww * 0.1, 0, 0], wr, ww, spokes))
        if disc:
            b.leaf("brake_disc", wh, g.place(g.cylinder(wr * 0.45, 0.02, b.seg(16, 6)), c - [sx * ww * 0.2, 0, 0], AXLE_X))
    if b.present("interior"):
        it = b.part("interior")
        sw = g.place(g.torus(0.17, 0.02, b.seg(16, 6), 5), (-W * 0.22, yt + 0.1, zc1 - 0.35), g.rotation("x", 1.1))
        col = g.bar((-W * 0.22, yt + 0.05, zc1 - 0.3), (-W * 0.22, yt - 0.1, zc1 - 0.05), 0.02, 5)
        b.leaf("steering_wheel", it, sw, col)
        rows = 2 if nside == 2 and b.rng.random() < 0.6 else 1
        for r in range(rows):
            for sx in (-1, 1):
                zs_ = zc1 - 0.8 - r * 0.8
                cush = g.place(g.box((0.45, 0.12, 0.45), (2, 1, 2), 0.6), (sx * W * 0.22, y0 + 0.25, zs_))
                back = g.place(g.box((0.45, 0.55, 0.1), (2, 2, 1), 0.6), (sx * W * 0.22, y0 + 0.55, zs_ - 0.25))
                b.leaf("car_seat", it, cush, back, qualifier=("F" if r == 0 else "R") + ("L" if sx < 0 else "R"))


CAR = CategoryGrammar(
    "car", CAR_PARTS, CAR_INIT,
    {"style": {"sedan": 0.5, "hatch": 0.25, "suv": 0.25}, "doors": {"two_door": 0.35, "four_door": 0.65}},
    build_car, ("car", "Car", "vehicle", "sedan", "auto", "coche", "voiture", "model"),
    CAR_SYNONYMS, ("steeringwheel", "wheelhouse", "sparewheel"),
)

# ============================================================================ bus
BUS_PARTS = (
    PartDef("body", names=("body", "bus", "bodywork", "shell"),
            foreign={"es": ("carroceria",), "de": ("karosserie",), "fr": ("carrosserie",)}),
    PartDef("body_panel", "body", names=("body", "shell", "chassis"), foreign={"de": ("aufbau",)}),
    PartDef("bus_window", "body", None, 1.0, "8-24", ("window", "windows", "glass"),
            {"es": ("ventana",), "de": ("fenster",), "fr": ("vitre",)}),
    PartDef("bus_door", "body", None, 1.0, "1-3", ("door", "doors"),
            {"es": ("puerta",), "de": ("tuer",), "fr": ("porte",)}),
    PartDef("mirror", "body", "mirror", 0.85, "2", ("mirror", "side mirror", "rearview"),
            {"es": ("espejo",), "de": ("spiegel",), "fr": ("retroviseur",)}),
    PartDef("lights", "body", None, 1.0, "4"),  # never named
    PartDef("bumper_bar", "body", None, 0.8, "2"),  # never named
    PartDef("wheel", "root", "wheel", 1.0, "4|6", ("wheel", "wheels", "tire", "tyre"),
            {"es": ("rueda",), "de": ("rad",), "fr": ("roue",)}),
    PartDef("seat", "root", "seat", 0.8, "rows of 2x(5-12)", ("seat", "seats", "chair", "passenger seat"),
            {"es": ("asiento",), "de": ("sitz",), "fr": ("siege",)}),
    PartDef("destination_sign", "body", None, 0.5, "1"),  # never named
)
BUS_SYNONYMS = {"seat": ["seat", "passengerseat", "bench"], "wheel": ["wheel", "tire", "tyre", "rueda"],
                "mirror": ["mirror", "sidemirror", "rearview"]}
BUS_INIT = {"seat": 4.8, "wheel": 8.3, "mirror": 1.7}


def build_bus(b) -> None:
    """A city or coach bus: a long box with window bands, doors, seat rows, 4 or 6 wheels."""
    u = b.uniform
    L, W, H = u(9, 14), u(2.4, 2.6), u(2.8, 3.6) * (1.4 if b.variant("decks") == "double" else 1.0)
    wr = u(0.45, 0.55)
    y0 = wr * 0.7
    body = b.part("body")
    shell = g.box((W, H, L), (b.seg(4), b.seg(6), b.seg(20)), roundness=u(0.2, 0.6))
    b.leaf("body_panel", body, g.place(shell, (0, y0 + H / 2, 0)))
    nwin = int(np.clip(round(L / u(1.1, 1.6)), 5, 12))
    zs = np.linspace(-L / 2 + 1.0, L / 2 - 2.0, nwin)
    decks = (0.62,) if b.variant("decks") == "single" else (0.35, 0.8)
    for sx, q in ((-1, "L"), (1, "R")):
        for d in decks:
            for z in zs:
                pane = g.panel(0.02, H * 0.22 / len(decks) * 1.4, (zs[1] - zs[0]) * 0.85, 1, 1)
                b.leaf("bus_window", body, g.place(pane, (sx * (W / 2 + 0.005), y0 + H * d, z)), qualifier=q)
    b.leaf("bus_window", body, g.place(g.panel(W * 0.85, H * 0.35, 0.02, b.seg(3), b.seg(2)), (0, y0 + H * 0.65, L / 2 + 0.005)),
           qualifier="front")
    for z in np.linspace(L / 2 - 1.2, -L / 4, int(b.rng.integers(1, 4))):
        b.leaf("bus_door", body, g.place(g.panel(0.03, H * 0.75, 1.1, 1, b.seg(3)), (W / 2 + 0.01, y0 + H * 0.4, z)))
    if b.present("mirror"):
        for sx, q in ((-1, "L"), (1, "R")):
            c = np.array([sx * (W / 2 + 0.3), y0 + H * 0.75, L / 2 + 0.25])
            b.leaf("mirror", body, g.place(g.ellipsoid((0.08, 0.2, 0.06), b.seg(10, 6)), c),
                   g.bar(c - [sx * 0.05, -0.15, 0], c - [sx * 0.3, -0.3, 0.2], 0.02, 5), qualifier=q)
    lights = []
    for sx in (-1, 1):
        lights.append(g.place(g.ellipsoid((0.15, 0.08, 0.04), b.seg(8, 6)), (sx * W * 0.35, y0 + H * 0.15, L / 2 + 0.01)))
        lights.append(g.place(g.ellipsoid((0.1, 0.15, 0.04), b.seg(8, 6)), (sx * W * 0.38, y0 + H * 0.2, -L / 2 - 0.01)))
    b.leaf("lights", body, *lights)
    if b.present("bumper_bar"):
        for sz, q in ((1, "front"), (-1, "rear")):
            b.leaf("bumper_bar", body, g.place(g.box((W, 0.3, 0.15), (b.seg(4), 1, 1), 0.6), (0, y0 + 0.1, sz * (L / 2 + 0.05))),
                   qualifier=q)
    if b.present("destination_sign"):
        b.leaf("destination_sign", body, g.place(g.box((W * 0.6, 0.25, 0.03)), (0, y0 + H * 0.9, L / 2 + 0.02)))
    axles = [L / 2 - 2.2, -L / 2 + 2.5] + ([-L / 2 + 3.7] if b.variant("axles") == "three" else [])
    for a, z in enumerate(axles):
        for sx, s in ((-1, "L"), (1, "R")):
            c = np.array([sx * (W / 2 - 0.15), wr, z])
            comps = [tire(b, c, wr, 0.3)] + rim_parts(b, c + [sx * 0.05, 0, 0], wr, 0.3, 8 if b.res > 1 else 0, bolts=True)
            b.leaf("wheel", None, *comps, qualifier=("F" if a == 0 else "R") + s)
    if b.present("seat"):
        nrow = len(zs) - 1
        for r in range(nrow):
            for sx in (-0.75, -0.35, 0.35, 0.75):
                c = np.array([sx * W / 2, y0 + 0.6, zs[r] + 0.3])
                cush = g.place(g.box((0.42, 0.1, 0.42), (1, 1, 1), 0.4), c)
                back = g.place(g.box((0.42, 0.6, 0.08), (1, 2, 1), 0.4), c + [0, 0.35, -0.22])
                b.leaf("seat", None, cush, back, qualifier=f"{r + 1}")


BUS = CategoryGrammar(
    "bus", BUS_PARTS, BUS_INIT,
    {"decks": {"single": 0.85, "double": 0.15}, "axles": {"two": 0.8, "three": 0.2}},
    build_bus, ("bus", "Bus", "coach", "autobus", "citybus", "model"), BUS_SYNONYMS, ("busstop",),
)

# ============================================================================ motorbike
MOTO_PARTS = (
    PartDef("frame", names=(), presence=1.0),  # never named
    PartDef("seat", "root", "seat", 1.0, "1", ("seat", "saddle", "seat cushion"),
            {"es": ("asiento", "sillin"), "de": ("sitz", "sattel"), "fr": ("selle",)}),
    PartDef("engine", "root", "engine", 1.0, "1", ("engine", "motor", "engine block"),
            {"es": ("motor",), "de": ("motor",), "fr": ("moteur",)}),
    PartDef("gas_tank", "root", "gastank", 1.0, "1", ("gas tank", "fuel tank", "tank", "gastank"),
            {"es": ("deposito",), "de": ("tank",), "fr": ("reservoir",)}),
    PartDef("exhaust", "root", "exhaust", 1.0, "1-2", ("exhaust", "exhaust pipe", "muffler", "pipe"),
            {"es": ("escape",), "de": ("auspuff",), "fr": ("echappement",)}),
    PartDef("handle", "root", "handle", 1.0, "1", ("handle", "handlebar", "handlebars", "handle bar"),
            {"es": ("manillar",), "de": ("lenker",), "fr": ("guidon",)}),
    PartDef("wheel", "root", "wheel", 1.0, "2", ("wheel", "wheels", "tire", "tyre"),
            {"es": ("rueda",), "de": ("rad",), "fr": ("roue",)}),
    PartDef("fork", "root", None, 1.0, "1"),  # never named
    PartDef("mudguard", "root", None, 0.7, "1-2"),  # never named
    PartDef("headlamp", "root", None, 0.9, "1", ("light", "lamp")),
)
MOTO_SYNONYMS = {"seat": ["seat", "saddle"], "engine": ["engine", "motor"], "gastank": ["gastank", "fueltank", "tank"],
                 "exhaust": ["exhaust", "exhaustpipe", "muffler"], "handle": ["handle", "handlebar", "handlebars"],
                 "wheel": ["wheel", "tire", "tyre"]}
MOTO_INIT = {"seat": 23.5, "engine": 21.7, "gastank": 14.6, "exhaust": 1.8, "handle": 8.9, "wheel": 41.6}


def build_motorbike(b) -> None:
    """A street or off-road motorbike: two wheels, frame, fork, engine, tank, seat, handlebar."""
    u = b.uniform
    wb = u(1.3, 1.6)  # wheelbase
    wr = u(0.28, 0.36)
    sport = b.variant("style") == "sport"
    for z, q in ((wb / 2, "front"), (-wb / 2, "rear")):
        c = np.array([0.0, wr, z])
        comps = [tire(b, c, wr, u(0.1, 0.16))] + rim_parts(b, c, wr, 0.1, int(b.rng.integers(3, 9)))
        b.leaf("wheel", None, *comps, qualifier=q)
    hy = wr + u(0.45, 0.6)
    head = np.array([0.0, hy, wb / 2 - u(0.2, 0.3)])
    frame = [g.tube(np.array([head, [0, hy - 0.05, 0.0], [0, wr + 0.05, -wb / 2 + 0.05]]), 0.03, b.seg(8, 5)),
             g.tube(np.array([head - [0, 0.1, 0], [0, wr + 0.12, 0.05], [0, wr + 0.08, -wb / 4]]), 0.025, b.seg(8, 5))]
    for sx in (-1, 1):  # swingarm
        frame.append(g.bar((sx * 0.08, wr + 0.12, -0.05), (sx * 0.08, wr, -wb / 2 + 0.02), 0.025, b.seg(6, 4)))
    b.leaf("frame", None, *frame)
    fork = [g.bar(head + [sx * 0.09, 0.05, 0], [sx * 0.09, wr, wb / 2 - 0.01], 0.025, b.seg(6, 4)) for sx in (-1, 1)]
    b.leaf("fork", None, *fork)
    eng = [g.place(g.box((0.32, 0.3, 0.38), (b.seg(2), b.seg(2), b.seg(2)), 0.4), (0, wr + 0.2, 0.02))]
    for k in range(2 if b.rng.random() < 0.5 else 1):
        eng.append(g.place(g.cylinder(0.07, 0.22, b.seg(12, 6)), (0, wr + 0.42, 0.08 - 0.12 * k), g.rotation("x", 0.3)))
    fins = b.seg(3, 0)
    for k in range(fins):
        eng.append(g.place(g.box((0.34, 0.012, 0.2)), (0, wr + 0.3 + 0.03 * k, 0.05)))
    b.leaf("engine", None, *eng)
    tank = g.ellipsoid((u(0.14, 0.2), u(0.1, 0.14), u(0.22, 0.3)), b.seg(14, 8))
    b.leaf("gas_tank", None, g.place(tank, (0, hy - 0.02, 0.15)))
    sl = u(0.4, 0.6)
    seat = g.box((0.26, 0.08, sl), (b.seg(2), 1, b.seg(4)), roundness=0.7)
    b.leaf("seat", None, g.place(seat, (0, hy - 0.04 + (0.05 if sport else 0), 0.1 - sl / 2 - 0.1)))
    nex = 2 if b.rng.random() < 0.3 else 1
    for sx in ([0.18] if nex == 1 else [-0.18, 0.18]):
        path = np.array([[0, wr + 0.15, 0.12], [sx, wr + 0.05, -0.1], [sx, wr + 0.12 + (0.15 if sport else 0), -wb / 2 - 0.1]])
        b.leaf("exhaust", None, g.tube(path, 0.04, b.seg(10, 6)), qualifier="L" if sx < 0 else "R")
    bar_w = u(0.3, 0.4)
    hb = np.array([[-bar_w, hy + 0.15, head[2] - 0.05], [-0.08, hy + 0.1, head[2]], [0.08, hy + 0.1, head[2]],
                   [bar_w, hy + 0.15, head[2] - 0.05]])
    grips = [g.place(g.cylinder(0.022, 0.12, b.seg(8, 5)), (sx * (bar_w + 0.04), hy + 0.16, head[2] - 0.06), AXLE_X)
             for sx in (-1, 1)]
    b.leaf("handle", None, g.tube(hb, 0.015, b.seg(6, 4)), *grips)
    if b.present("mudguard"):
        th = np.linspace(0.3, np.pi * 0.8, b.seg(10, 5))
        for z, q in ((wb / 2, "front"),) + (((-wb / 2, "rear"),) if b.rng.random() < 0.6 else ()):
            arc = np.stack([np.zeros_like(th), wr + (wr + 0.05) * np.sin(th), z + (wr + 0.05) * np.cos(th) * (1 if z > 0 else -1)], 1)
            b.leaf("mudguard", None, g.tube(arc, 0.06, b.seg(6, 4)), qualifier=q)
    if b.present("headlamp"):
        b.leaf("headlamp", None, g.place(g.ellipsoid((0.09, 0.09, 0.06), b.seg(10, 6)), head + [0, 0.05, 0.1]))


MOTORBIKE = CategoryGrammar(
    "motorbike", MOTO_PARTS, MOTO_INIT, {"style": {"street": 0.6, "sport": 0.4}},
    build_motorbike, ("motorbike", "motorcycle", "bike", "moto", "Motorrad", "model"), MOTO_SYNONYMS, ("bikestand",),
)
