"""The 2D corpus shaders written once against a tiny array namespace, so
that the JAX and Dr.Jit peers run the same formulas (ported from the
``mainImage`` of each ``corpus/*.adsl`` and from ``tests/scenes.py``).

Each ``shade_<name>(ops, u, v, p)`` returns the colour ``(r, g, b)`` at
``uv = fragCoord / iResolution.y``; ``p`` is indexable by the flat
parameter index of ``adelta.params.ParamLayout`` (declaration order, array
elements and vector components in order: ``ring_center[0].x,
ring_center[0].y, ring_center[1].x, ...``), so a peer's parameter vector is
``shader.layout.init_vector()``.

``ops`` provides: ``sqrt abs floor sin cos atan2 maximum`` (elementwise),
``where(cond, a, b)``, ``const(x)`` (a float32 constant), ``logical_and``.

The comparisons are hard, as in the shaders, so plain AD (what JAX and
Dr.Jit do) gives zero gradient for every geometric parameter: these are
speed peers, not method peers.
"""

from __future__ import annotations

PI = 3.14159265          # the literal of corpus/star.adsl
NO_DEPTH = -1.0e4        # "no ring yet" of the ring-compositing shaders


def _sd_ring(ops, u, v, cx, cy, r, w):
    # float sdRing(vec2 p, vec2 c, float r, float w) { return abs(length(p - c) - r) - w; }
    dx, dy = u - cx, v - cy
    return ops.abs(ops.sqrt(dx * dx + dy * dy) - r) - w


def _pick(ops, cond, p, fill, back):
    """cond ? fill : back for the vec3 parameters starting at ``fill`` / ``back``."""
    return tuple(ops.where(cond, p[fill + k], p[back + k]) for k in range(3))


def shade_disk(ops, u, v, p):
    # center(0,1) radius(2) fill(3..5) back(6..8)
    dx, dy = u - p[0], v - p[1]
    inside = ops.sqrt(dx * dx + dy * dy) - p[2] < 0.0
    return _pick(ops, inside, p, 3, 6)


def shade_ring(ops, u, v, p):
    # center(0,1) radius(2) half_width(3) fill(4..6) back(7..9)
    inside = _sd_ring(ops, u, v, p[0], p[1], p[2], p[3]) < 0.0
    return _pick(ops, inside, p, 4, 7)


def shade_rect(ops, u, v, p):
    # center(0,1) half_size(2,3) angle(4) fill(5..7) back(8..10)
    a = -p[4]                                  # rotate2d(-angle) = mat2(c, s, -s, c)
    ca, sa = ops.cos(a), ops.sin(a)
    px, py = u - p[0], v - p[1]
    qx = ca * px - sa * py
    qy = sa * px + ca * py
    d = ops.maximum(ops.abs(qx) - p[2], ops.abs(qy) - p[3])
    return _pick(ops, d < 0.0, p, 5, 8)


def shade_star(ops, u, v, p):
    # center(0,1) radius(2) ratio(3) fill(4..6) back(7..9)
    dx, dy = u - p[0], v - p[1]
    a = ops.atan2(dy, dx) - ops.const(0.5 * PI)
    seg = ops.const(2.0 * PI / 5.0)
    m = a - seg * ops.floor(a / seg)            # GLSL mod
    t = ops.abs(ops.const(2.0) * m / seg - ops.const(1.0))
    inner = p[3] * p[2]
    bound = inner * (ops.const(1.0) - t) + p[2] * t   # mix(ratio * r, r, t)
    inside = ops.sqrt(dx * dx + dy * dy) < bound
    return _pick(ops, inside, p, 4, 7)


def shade_olympic_rings(ops, u, v, p, n=5):
    # ring_center(0..9) ring_radius(10..14) ring_half_width(15..19)
    # ring_color(20..34) ring_tilt(35..39)
    col = [ops.const(1.0)] * 3
    best = ops.const(NO_DEPTH)
    for i in range(n):
        cx, cy = p[2 * i], p[2 * i + 1]
        d = _sd_ring(ops, u, v, cx, cy, p[2 * n + i], p[3 * n + i])
        z = p[7 * n + i] * (u - cx)
        hit = ops.logical_and(d < 0.0, z > best)
        best = ops.where(hit, z, best)
        col = [ops.where(hit, p[4 * n + 3 * i + k], col[k]) for k in range(3)]
    return tuple(col)


def shade_celtic_knot(ops, u, v, p, n=10):
    # ring_center(0..19) ring_radius(20..29) ring_tilt(30..49)
    # band_half_width(50) stroke_width(51)
    best = ops.const(NO_DEPTH)
    front = ops.const(-1.0)
    for i in range(n):
        cx, cy = p[2 * i], p[2 * i + 1]
        d = _sd_ring(ops, u, v, cx, cy, p[2 * n + i], p[5 * n])
        z = p[3 * n + 2 * i] * (u - cx) + p[3 * n + 2 * i + 1] * (v - cy)
        hit = ops.logical_and(d < 0.0, z > best)
        best = ops.where(hit, z, best)
        front = ops.where(hit, d, front)
    ink = front > -p[5 * n + 1]
    c = ops.where(ink, ops.const(0.0), ops.const(1.0))
    return c, c, c


# corpus file stem -> (transcription, number of parameter components)
SHADERS = {
    "disk": (shade_disk, 9),
    "ellipse_circle": (shade_disk, 9),
    "ring": (shade_ring, 10),
    "ellipse_ring": (shade_ring, 10),
    "rect": (shade_rect, 11),
    "star": (shade_star, 10),
    "olympic_rings": (shade_olympic_rings, 40),
    "celtic_knot": (shade_celtic_knot, 52),
}
