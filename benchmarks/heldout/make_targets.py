"""Held-out targets: scenes drawn outside adelta, with their true geometry.

    python benchmarks/heldout/make_targets.py [OUTDIR]

writes, for every scene of ``SCENES``, ``OUTDIR/<name>.png`` (640x640,
8-bit RGB, antialiased) and ``OUTDIR/<name>.json`` (the true parameters in
the units of the scene's shader, ``benchmarks/heldout/<shader>.adsl``, and
the depth orders the picture specifies).  OUTDIR defaults to
``benchmarks/heldout/targets``.  The output is deterministic: the same
bytes on every run.

No pixel comes from adelta: the 2D scenes are drawn with Pillow
(``ImageDraw`` arcs and rectangles, 4x4 supersampled and box-filtered down
by ``Image.reduce``), the ray-marched one by an analytic ray caster written
here in numpy (ray-sphere and ray-slab intersections, 3x3 supersampled).
The shaders were written beside this script to be able to draw these
pictures at some parameter values, with ranges a user would declare; their
file values are not the true ones.  Coordinates: ``uv = fragCoord /
iResolution.y`` (origin bottom left), as in the shaders.

Depth orders, per scene (``orders`` in the JSON): each names the object
that must be in front at a place of the picture; ``count_orders`` checks a
render against them (``benchmarks/bench_heldout.py`` on fitted renders,
``tests/test_heldout.py`` on the targets themselves and on flipped ones).

``celtic6``   six equal rings on a hexagon, each a white band outlined by
              black strokes 10 px wide, 12 crossings, over and under
              alternating along every ring.  No plane depth per ring
              (``corpus/celtic_knot.adsl``'s model, whose ten rings could
              not leave the canvas either) can weave that: the 12
              crossing-point inequalities have a Farkas certificate
              (``plane_weave_certificate``), so ``celtic6.adsl``'s depth
              adds a second harmonic of the angle about the ring.
``knot6``     six equal stroked rings on a hexagon (a flat-topped one, of
              other sizes than celtic6's), 12 crossings, strokes 10 px,
              for ``corpus/celtic_knot.adsl`` (ten rings, plane depths; the
              issue's "Done means" scene): the weave is one that planes
              can realise: every pair interlocks, the even ring over at
              the outer crossing and the odd one at the inner (along each
              ring: over, over, under, under), and the true tilts are
              solved for with a margin over every crossing's region
              (``_plane_tilts``).  Its true
              parameters are the six rings plus four spare ones pruned
              (``pruned`` in the JSON: the labels of their ``@prunable``
              blocks).
``knot5``     five stroked rings on a pentagon (radius 0.16, half-width
              0.024, strokes 6 px), 10 crossings, for
              ``corpus/celtic_knot.adsl`` too (its five spare rings
              pruned): a weave chosen among those planes can realise, not
              a rule (``KNOT5_OUTER_OVER``: at each pair's outer crossing
              the ring named is over, the other at the inner one).  Drawn
              for the flip search's development (issue 21), so that
              ``knot6`` stays the final check.
``squares``   two overlapping squares, A (orange) in front of B (teal);
              the shader's file values have B in front.
``olympic3``  three interlocking coloured rings, smaller and closer than
              ``corpus/olympic_rings.adsl``'s, in a square, 4 crossings.
``occlusion`` a sphere partly in front of a box, lit by one directional
              light; the shader ray-marches ``min(sdSphere, sdBox)``.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

HERE = Path(__file__).resolve().parent
SIZE = 640          # every target is SIZE x SIZE
SS = 4              # Pillow supersampling (per axis)
RAY_SS = 3          # ray caster supersampling (per axis)


# ---------------------------------------------------------------- geometry

def circle_crossings(c1, r1, c2, r2):
    """The two intersection points of two circles (uv units)."""
    c1, c2 = np.asarray(c1, float), np.asarray(c2, float)
    d = float(np.linalg.norm(c2 - c1))
    a = (r1 * r1 - r2 * r2 + d * d) / (2 * d)
    h = math.sqrt(max(r1 * r1 - a * a, 0.0))
    e = (c2 - c1) / d
    m = c1 + a * e
    n = np.array([-e[1], e[0]])
    return m + h * n, m - h * n


def _angle(p, c):
    return math.atan2(p[1] - c[1], p[0] - c[0])


# ---------------------------------------------------------------- Pillow drawing

def _canvas():
    big = SIZE * SS
    img = Image.new("RGB", (big, big), (255, 255, 255))
    return img, ImageDraw.Draw(img)


def _px(u):
    """A length in uv units -> supersampled pixels."""
    return u * SIZE * SS


def _bbox(c, radius):
    """Pillow bounding box of a circle around uv point c (y flipped)."""
    x, y = _px(c[0]), _px(1.0 - c[1])
    r = _px(radius)
    return [x - r, y - r, x + r, y + r]


def _ring_arc(draw, c, r, w, stroke, band_rgb, stroke_rgb, a0=None, a1=None):
    """A ring of mid-line radius r and half-width w: a band of band_rgb,
    with stroke_rgb lines ``stroke`` wide along both edges (stroke 0: a
    plain band).  a0..a1 (radians, counter-clockwise in uv) draws an arc of
    it only.  Pillow measures angles clockwise in degrees, y down."""
    if a0 is None:
        start, end = 0.0, 360.0
    else:
        start, end = -math.degrees(a1), -math.degrees(a0)
    outer = stroke_rgb if stroke > 0 else band_rgb
    draw.arc(_bbox(c, r + w), start, end, fill=outer, width=int(round(_px(2 * w))))
    if stroke > 0:
        draw.arc(_bbox(c, r + w - stroke), start, end, fill=band_rgb,
                 width=int(round(_px(2 * (w - stroke)))))


def draw_rings(rings, crossings, w, stroke, stroke_rgb=(0, 0, 0), spread=0.5):
    """Every ring whole, in order, then at each crossing the arc of the ring
    that is over, ``spread`` radians either side of the crossing, again:
    the over/under order of each crossing is the one given, whatever the
    drawing order.  rings: [(centre, radius, rgb)], crossings:
    [{"point", "over", "under"}]."""
    img, draw = _canvas()
    for c, r, rgb in rings:
        _ring_arc(draw, c, r, w, stroke, rgb, stroke_rgb)
    for x in crossings:
        c, r, rgb = rings[x["over"]]
        a = _angle(x["point"], c)
        _ring_arc(draw, c, r, w, stroke, rgb, stroke_rgb, a - spread, a + spread)
    return img.reduce(SS)


# ---------------------------------------------------------------- scenes

def _drawn(crossings, flip):
    """The crossings as drawn: flip swaps over and under at every one."""
    return [dict(x, over=x["under"], under=x["over"]) for x in crossings] if flip else crossings


def celtic6_geometry():
    """Six rings of radius 0.165 on a hexagon of circumradius 0.27 around
    the centre; ring i over ring i+1 at their outer crossing, under it at
    the inner one, which alternates over and under along every ring.
    Returns (centres, crossings, (radius, half-width, stroke))."""
    n, big_r, r, w, stroke = 6, 0.27, 0.165, 0.035, 10.0 / SIZE
    centres = [(0.5 + big_r * math.cos(math.pi / 2 + 2 * math.pi * i / n),
                0.5 + big_r * math.sin(math.pi / 2 + 2 * math.pi * i / n)) for i in range(n)]
    crossings = []
    for i in range(n):
        j = (i + 1) % n
        p, q = circle_crossings(centres[i], r, centres[j], r)
        outer, inner = (p, q) if np.linalg.norm(p - 0.5) > np.linalg.norm(q - 0.5) else (q, p)
        crossings.append({"point": outer, "over": i, "under": j})
        crossings.append({"point": inner, "over": j, "under": i})
    return centres, crossings, (r, w, stroke)


def celtic6(flip=False):
    centres, crossings, (r, w, stroke) = celtic6_geometry()
    n = len(centres)
    img = draw_rings([(c, r, (255, 255, 255)) for c in centres], _drawn(crossings, flip), w, stroke)
    waves = _weave_waves(centres, crossings, r, w)
    params = {"ring_center": [list(c) for c in centres], "ring_radius": [r] * n,
              "ring_wave": waves, "band_half_width": w, "stroke_width": stroke}
    orders = [{"kind": "strokes", "point": list(x["point"]), "over": x["over"], "under": x["under"]}
              for x in crossings]
    geometry = {"centers": [list(c) for c in centres], "radius": r, "half_width": w, "stroke": stroke}
    return img, params, orders, geometry


def _wave_dir(p, c):
    d = np.asarray(p, float) - np.asarray(c, float)
    d /= np.linalg.norm(d)
    return np.array([d[0], d[1], d[0] * d[0] - d[1] * d[1], 2 * d[0] * d[1]])


def _crossing_region(x, centres, radius, half_width):
    """Points of a grid around the crossing point, inside both bands."""
    k = np.linspace(-1.0, 1.0, 9) * half_width
    p = np.asarray(x["point"], float) + np.stack(np.meshgrid(k, k), -1).reshape(-1, 2)
    a, b = np.asarray(centres[x["over"]]), np.asarray(centres[x["under"]])
    inside = ((np.abs(np.linalg.norm(p - a, axis=1) - radius) < half_width)
              & (np.abs(np.linalg.norm(p - b, axis=1) - radius) < half_width))
    return p[inside]


def _weave_waves(centres, crossings, radius, half_width, margin=0.1):
    """Wave vectors for celtic6.adsl's depth z_i = dot(wave_i, (cos a,
    sin a, cos 2a, sin 2a)) that put the specified ring over at every
    crossing, on a grid of points within a band's half-width of it: linear
    inequalities, solved by a deterministic ascent in [-1, 1]."""
    n = len(centres)
    rows = []
    for x in crossings:
        for p in _crossing_region(x, centres, radius, half_width):
            row = np.zeros(4 * n)
            row[4 * x["over"]:4 * x["over"] + 4] += _wave_dir(p, centres[x["over"]])
            row[4 * x["under"]:4 * x["under"] + 4] -= _wave_dir(p, centres[x["under"]])
            rows.append(row)
    a = np.array(rows)
    v = np.zeros(4 * n)
    for _ in range(20000):   # ascent on a soft minimum of the margins, v in [-1, 1]
        m = a @ v
        weight = np.exp(-(m - m.min()) * 50.0)
        v = np.clip(v + 0.01 * (a.T @ weight) / weight.sum(), -1.0, 1.0)
    if (a @ v).min() < margin:
        raise RuntimeError("no wave vectors weave these crossings")
    return [[round(float(c), 4) for c in v[4 * i:4 * i + 4]] for i in range(n)]


def plane_weave_certificate():
    """Why a plane per ring cannot weave celtic6: with z_i = t_i . (uv -
    c_i), "over beats under at crossing k" is row_k . t > 0 (t the six
    tilts stacked).  Returns (y, residual): weights y >= 0 (one for every
    outer crossing, another for every inner one, by symmetry) with y . rows
    = 0 up to ``residual``; such y means no t satisfies every row
    (Farkas' lemma)."""
    centres, crossings, _ = celtic6_geometry()
    cs = np.asarray(centres, float)
    rows = []
    for o in crossings:
        row = np.zeros(2 * len(cs))
        p = np.asarray(o["point"], float)
        row[2 * o["over"]:2 * o["over"] + 2] += p - cs[o["over"]]
        row[2 * o["under"]:2 * o["under"] + 2] -= p - cs[o["under"]]
        rows.append(row)
    rows = np.array(rows)
    outer, inner = rows[0::2].sum(axis=0), rows[1::2].sum(axis=0)
    # a * outer + b * inner = 0 with a + b = 1
    m = np.stack([outer, inner], axis=1)
    ab, *_ = np.linalg.lstsq(np.vstack([m, [1.0, 1.0]]), np.r_[np.zeros(len(outer)), 1.0], rcond=None)
    y = np.tile(ab, len(cs))
    return y, float(np.abs(y @ rows).max())


def ring_polygon(n, big_r, r, w, stroke_px, first_angle, outer_over):
    """``n`` rings of radius ``r`` (half-width ``w``, strokes ``stroke_px``
    px) on a regular polygon of circumradius ``big_r`` around the centre,
    the first at ``first_angle``, counter-clockwise; pair (i, i+1) crosses
    with ring ``outer_over[i]`` over at the outer crossing and the other
    ring over at the inner one.  Returns (centres, crossings, (radius,
    half-width, stroke))."""
    stroke = stroke_px / SIZE
    angles = [first_angle + 2 * math.pi * i / n for i in range(n)]
    centres = [(0.5 + big_r * math.cos(a), 0.5 + big_r * math.sin(a)) for a in angles]
    crossings = []
    for i in range(n):
        j = (i + 1) % n
        p, q = circle_crossings(centres[i], r, centres[j], r)
        outer, inner = (p, q) if np.linalg.norm(p - 0.5) > np.linalg.norm(q - 0.5) else (q, p)
        over = outer_over[i]
        under = j if over == i else i
        crossings.append({"point": outer, "over": over, "under": under})
        crossings.append({"point": inner, "over": under, "under": over})
    return centres, crossings, (r, w, stroke)


def knot6_geometry():
    """Six rings of radius 0.185 (half-width 0.03, strokes 10 px) on a
    hexagon of circumradius 0.26, the first to the right; at each pair's
    outer crossing the even ring is over, at the inner one the odd ring
    (every pair interlocks)."""
    return ring_polygon(6, 0.26, 0.185, 0.03, 10.0, 0.0, [i if i % 2 == 0 else (i + 1) % 6 for i in range(6)])


KNOT5_OUTER_OVER = (0, 2, 2, 3, 0)   # pair (i, i+1): the ring over at its outer crossing


def knot5_geometry():
    """Five rings of radius 0.16 (half-width 0.024, strokes 6 px) on a
    pentagon of circumradius 0.22, the first at the top, with
    ``KNOT5_OUTER_OVER``."""
    return ring_polygon(5, 0.22, 0.16, 0.024, 6.0, math.pi / 2, KNOT5_OUTER_OVER)


def _plane_tilts(centres, crossings, radius, half_width, margin=0.01):
    """Tilts t_i in [-1, 1]^2 for corpus/celtic_knot.adsl's depth z_i =
    t_i . (uv - c_i) that put the specified ring over at every crossing, on
    a grid of points within a band's half-width of it (the same ascent as
    ``_weave_waves``)."""
    n = len(centres)
    rows = []
    for x in crossings:
        for p in _crossing_region(x, centres, radius, half_width):
            row = np.zeros(2 * n)
            row[2 * x["over"]:2 * x["over"] + 2] += p - np.asarray(centres[x["over"]])
            row[2 * x["under"]:2 * x["under"] + 2] -= p - np.asarray(centres[x["under"]])
            rows.append(row)
    a = np.array(rows)
    v = np.zeros(2 * n)
    for _ in range(20000):
        m = a @ v
        weight = np.exp(-(m - m.min()) * 300.0)
        v = np.clip(v + 0.003 * (a.T @ weight) / weight.sum(), -1.0, 1.0)
    if (a @ v).min() < margin:
        raise RuntimeError("no plane tilts weave these crossings")
    return [[round(float(c), 4) for c in v[2 * i:2 * i + 2]] for i in range(n)]


def ring_knot(geometry, flip=False):
    """A knot target of ``ring_polygon``'s geometry for
    corpus/celtic_knot.adsl (ten rings: the spare ones pruned, any values)."""
    centres, crossings, (r, w, stroke) = geometry
    tilts = _plane_tilts(centres, crossings, r, w)
    img = draw_rings([(c, r, (255, 255, 255)) for c in centres], _drawn(crossings, flip), w, stroke)
    spare = 10 - len(centres)
    params = {"ring_center": [list(c) for c in centres] + [[0.5, 0.5]] * spare,
              "ring_radius": [r] * len(centres) + [0.1] * spare,
              "ring_tilt": [list(t) for t in tilts] + [[0.0, 0.0]] * spare,
              "band_half_width": w, "stroke_width": stroke}
    orders = [{"kind": "strokes", "point": list(x["point"]), "over": x["over"], "under": x["under"]}
              for x in crossings]
    geometry = {"centers": [list(c) for c in centres], "radius": r, "half_width": w, "stroke": stroke}
    return img, params, orders, geometry


def knot6(flip=False):
    return ring_knot(knot6_geometry(), flip)


def knot5(flip=False):
    return ring_knot(knot5_geometry(), flip)


SQ_A = (240, 140, 30)
SQ_B = (30, 150, 150)


def squares(flip=False):
    """Square A (orange, centre (0.42, 0.45), half-size 0.2) in front of
    square B (teal, centre (0.6, 0.6), half-size 0.18), on light grey."""
    back = (235, 235, 225)
    img, draw = _canvas()
    draw.rectangle([0, 0, SIZE * SS, SIZE * SS], fill=back)
    a, ha, b, hb = (0.42, 0.45), 0.2, (0.6, 0.6), 0.18
    order = ((a, ha, SQ_A), (b, hb, SQ_B)) if flip else ((b, hb, SQ_B), (a, ha, SQ_A))
    for (c, h, rgb) in order:   # the last one drawn is in front: A (B with flip)
        draw.rectangle([_px(c[0] - h), _px(1 - c[1] - h), _px(c[0] + h) - 1, _px(1 - c[1] + h) - 1],
                       fill=rgb)
    img = img.reduce(SS)
    params = {"center_a": list(a), "half_a": ha, "color_a": [v / 255 for v in SQ_A],
              "center_b": list(b), "half_b": hb, "color_b": [v / 255 for v in SQ_B],
              "depth_a": 0.7, "depth_b": 0.3, "back": [v / 255 for v in back]}
    # the overlap: x in [0.42, 0.62], y in [0.42, 0.65]
    overlap = [max(a[0] - ha, b[0] - hb), max(a[1] - ha, b[1] - hb),
               min(a[0] + ha, b[0] + hb), min(a[1] + ha, b[1] + hb)]
    orders = [{"kind": "colour", "box": overlap, "front": [v / 255 for v in SQ_A],
               "behind": [v / 255 for v in SQ_B]}]
    return img, params, orders, {}


OLY = [(0, 129, 200), (250, 180, 40), (20, 20, 20)]


def olympic3(flip=False):
    """Blue, yellow and black rings of radius 0.185 (half-width 0.02),
    centres 0.28 apart in x, the middle one 0.18 lower; at each pair's
    right-hand crossing the upper ring (blue, black) is over, at the
    left-hand one the lower (yellow)."""
    centres = [(0.22, 0.6), (0.5, 0.42), (0.78, 0.6)]
    r, w = 0.185, 0.02
    crossings = []
    for i in range(2):
        p, q = circle_crossings(centres[i], r, centres[i + 1], r)
        right, left = (p, q) if p[0] > q[0] else (q, p)
        up, low = (i, i + 1) if i == 0 else (i + 1, i)
        crossings.append({"point": right, "over": up, "under": low})
        crossings.append({"point": left, "over": low, "under": up})
    img = draw_rings([(c, r, rgb) for c, rgb in zip(centres, OLY)], _drawn(crossings, flip), w, 0.0,
                     spread=0.45)
    params = {"ring_center": [list(c) for c in centres], "ring_radius": [r] * 3,
              "ring_half_width": [w] * 3, "ring_color": [[v / 255 for v in c] for c in OLY],
              "ring_tilt": [0.6, -0.6, 0.6]}
    orders = [{"kind": "colour", "disc": [float(x["point"][0]), float(x["point"][1]), 0.6 * w],
               "front": [v / 255 for v in OLY[x["over"]]],
               "behind": [v / 255 for v in OLY[x["under"]]]} for x in crossings]
    return img, params, orders, {}


SPHERE = dict(center=(-0.25, -0.1, 3.2), radius=0.55, albedo=(0.9, 0.35, 0.2))
BOX = dict(center=(0.3, 0.15, 4.0), half=(0.6, 0.5, 0.5), albedo=(0.2, 0.45, 0.9))
LIGHT = (0.4, 0.7, -0.6)
RM_BACK = (0.95, 0.95, 0.92)


def cast(uv, sphere=SPHERE, box=BOX):
    """The analytic ray caster: pinhole at the origin looking down +z, ray
    direction normalize(uv, 1); nearest of the sphere and the axis-aligned
    box; colour albedo * (0.25 + 0.75 max(n.l, 0)).  Returns (rgb, which):
    which is 0 background, 1 sphere, 2 box."""
    rd = np.concatenate([uv, np.ones(uv.shape[:-1] + (1,))], axis=-1)
    rd /= np.linalg.norm(rd, axis=-1, keepdims=True)
    # sphere: |t rd - c|^2 = r^2
    c = np.array(sphere["center"])
    b = rd @ c
    disc = b * b - (c @ c - sphere["radius"] ** 2)
    ts = b - np.sqrt(np.maximum(disc, 0))
    ts = np.where((disc >= 0) & (ts > 0), ts, np.inf)
    # box: slabs
    lo = np.array(box["center"]) - box["half"]
    hi = np.array(box["center"]) + box["half"]
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = lo / rd, hi / rd
    tn = np.minimum(t1, t2)
    tnear, tfar = tn.max(-1), np.maximum(t1, t2).min(-1)
    tb = np.where((tnear <= tfar) & (tfar > 0), tnear, np.inf)
    face = tn.argmax(-1)
    which = np.where(np.isinf(ts) & np.isinf(tb), 0, np.where(ts < tb, 1, 2))
    pos = np.where((ts < tb)[..., None], ts[..., None], tb[..., None]) * rd
    n_s = (pos - c) / sphere["radius"]
    n_b = np.zeros_like(pos)
    np.put_along_axis(n_b, face[..., None], 1.0, axis=-1)
    n_b *= np.sign(pos - np.array(box["center"]))
    n = np.where((which == 1)[..., None], n_s, n_b)
    light = np.array(LIGHT) / np.linalg.norm(LIGHT)
    shade = 0.25 + 0.75 * np.maximum(n @ light, 0.0)
    alb = np.where((which == 1)[..., None], sphere["albedo"], box["albedo"])
    rgb = np.where((which == 0)[..., None], RM_BACK, alb * shade[..., None])
    return rgb, which


def _pixel_uv(n, ss):
    """Sample uv of an n x n image (top row first), ss x ss per pixel at the
    stratum centres, with the shader's uv = (fragCoord - 0.5 res) / res.y."""
    k = (np.arange(n * ss) + 0.5) / ss
    x, y = np.meshgrid(k, n - k)
    return np.stack([(x - 0.5 * n) / n, (y - 0.5 * n) / n], axis=-1)


def occlusion():
    uv = _pixel_uv(SIZE, RAY_SS)
    rgb, which = cast(uv)
    img = rgb.reshape(SIZE, RAY_SS, SIZE, RAY_SS, 3).mean(axis=(1, 3))
    img = Image.fromarray(np.clip(np.round(img * 255), 0, 255).astype(np.uint8), "RGB")
    params = {"sphere_center": list(SPHERE["center"]), "sphere_radius": SPHERE["radius"],
              "sphere_albedo": list(SPHERE["albedo"]), "box_center": list(BOX["center"]),
              "box_half": list(BOX["half"]), "box_albedo": list(BOX["albedo"])}
    # where both objects are on the ray (the sphere in front): the
    # occlusion; a render is right there where it is redder than blue
    orders = [{"kind": "occlusion", "front": "sphere"}]
    return img, params, orders, {}


# the size at which the benchmark renders a fitted shader to count its orders
CHECK_SIZE = {"occlusion": 128}

SCENES = {   # name -> (drawing, shader: a file name here, or a path from the repository root)
    "celtic6": (celtic6, "celtic6.adsl"),
    "knot6": (knot6, "corpus/celtic_knot.adsl"),
    "knot5": (knot5, "corpus/celtic_knot.adsl"),
    "squares": (squares, "squares.adsl"),
    "olympic3": (olympic3, "olympic3.adsl"),
    "occlusion": (occlusion, "occlusion.adsl"),
}


PRUNED = {"knot6": ["i=6", "i=7", "i=8", "i=9"], "knot5": ["i=5", "i=6", "i=7", "i=8", "i=9"]}   # the @prunable blocks the true picture drops


def shader_path(shader: str) -> Path:
    """A truth JSON's ``shader``: a file of this folder, or (with a /) a
    path from the repository root."""
    return HERE.parent.parent / shader if "/" in shader else HERE / shader


# ---------------------------------------------------------------- checking orders

def _sample(img, pts):
    """Nearest-pixel colours of an HxWx3 image (top row first, square) at
    uv points (bottom-left origin, uv = fragCoord / height)."""
    h, w = img.shape[:2]
    pts = np.asarray(pts, float).reshape(-1, 2)
    col = np.clip(np.floor(pts[:, 0] * h).astype(int), 0, w - 1)
    row = np.clip(np.floor((1 - pts[:, 1]) * h).astype(int), 0, h - 1)
    return img[row, col]


def _stroke_score(img, geometry, a, b, p):
    """Ink along ring a's two stroke lines inside ring b's white band, minus
    ink along b's stroke lines inside a's band: positive when a is over at
    crossing p (its strokes run through), negative when b is."""
    cs = [np.asarray(c, float) for c in geometry["centers"]]
    r, w, s = geometry["radius"], geometry["half_width"], geometry["stroke"]
    px = 1.0 / img.shape[0]
    ink = []
    for me, other in ((a, b), (b, a)):
        base = _angle(p, cs[me])
        ang = base + np.linspace(-0.6, 0.6, 241)
        vals = []
        for rad in (r - w + s / 2, r + w - s / 2):
            pts = cs[me] + rad * np.stack([np.cos(ang), np.sin(ang)], -1)
            inside = np.abs(np.linalg.norm(pts - cs[other], axis=1) - r) < w - s - 1.5 * px
            if inside.any():
                vals.append(1.0 - _sample(img, pts[inside]).mean(axis=1))
        ink.append(np.concatenate(vals).mean() if vals else 0.0)
    return float(ink[0] - ink[1])


def count_orders(img, truth, threshold=0.25):
    """How many of ``truth["orders"]`` the HxWx3 image (top row first,
    values in [0, 1]) shows right: (right, total)."""
    img = np.asarray(img, np.float64)
    right = 0
    for o in truth["orders"]:
        if o["kind"] == "strokes":
            s = _stroke_score(img, truth["geometry"], o["over"], o["under"], o["point"])
            right += s > threshold
        elif o["kind"] in ("colour",):
            n = img.shape[0]
            k = (np.arange(n) + 0.5) / n
            u, v = np.meshgrid(k, k)
            pts = np.stack([u.ravel(), v.ravel()], -1)
            if "box" in o:
                x0, y0, x1, y1 = o["box"]
                m = (pts[:, 0] > x0) & (pts[:, 0] < x1) & (pts[:, 1] > y0) & (pts[:, 1] < y1)
            else:
                cx, cy, rad = o["disc"]
                m = np.hypot(pts[:, 0] - cx, pts[:, 1] - cy) < max(rad, 0.75 / n)
            got = _sample(img, pts[m]).mean(axis=0)
            right += np.sum((got - o["front"]) ** 2) < np.sum((got - o["behind"]) ** 2)
        elif o["kind"] == "occlusion":
            n = img.shape[0]
            uv = _pixel_uv(n, 1)
            both = _both_hit(uv)
            if both.any():
                got = img[both].mean(axis=0)
                right += (got[0] > got[2]) == (o["front"] == "sphere")
        else:
            raise ValueError(f"unknown order kind {o['kind']!r}")
    return int(right), len(truth["orders"])


def _both_hit(uv):
    """Pixels whose ray meets both the sphere and the box."""
    away = (0.0, 0.0, -100.0)
    _, w_s = cast(uv, box=dict(BOX, center=away))
    _, w_b = cast(uv, sphere=dict(SPHERE, center=away))
    return (w_s > 0) & (w_b > 0)


# ---------------------------------------------------------------- writing

def make(name, flip=False):
    """(PIL image, truth dict) of one scene.  ``flip`` (the 2D scenes)
    draws every depth order the other way round, the truth unchanged: a
    picture whose orders are all wrong, for checking ``count_orders``."""
    fn, shader = SCENES[name]
    img, params, orders, geometry = fn(flip=True) if flip else fn()
    truth = {"scene": name, "shader": shader, "size": [SIZE, SIZE],
             "check_size": CHECK_SIZE.get(name, SIZE // 2), "params": _plain(params),
             "orders": _plain(orders), "geometry": _plain(geometry)}
    if name in PRUNED:
        truth["pruned"] = PRUNED[name]
    return img, truth


def _plain(x):
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple, np.ndarray)):
        return [_plain(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return round(float(x), 6)
    if isinstance(x, np.integer):
        return int(x)
    return x


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    out = Path(argv[0]) if argv else HERE / "targets"
    out.mkdir(parents=True, exist_ok=True)
    for name in SCENES:
        img, truth = make(name)
        tmp = out / f".{name}.png.tmp"
        img.save(tmp, format="PNG")
        tmp.replace(out / f"{name}.png")
        tmp = out / f".{name}.json.tmp"
        tmp.write_text(json.dumps(truth, indent=1) + "\n")
        tmp.replace(out / f"{name}.json")
        print(out / f"{name}.png")


if __name__ == "__main__":
    main()
