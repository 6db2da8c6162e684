"""Independent pure-numpy reference renderers for the corpus shaders.

Nothing here imports adelta.  Each ``render_*`` function transcribes the
``mainImage`` of one ``corpus/*.adsl`` file formula for formula (same
helper functions, same comparison direction, same colours, same tie
breaking), so that tests can compare adelta's renders with these pixel for
pixel, and each ``supersample_*`` function box-filters the same scene over
the pixel footprint, for gradient tests.

Conventions (those of Shadertoy and of ``adelta render ... -o x.npy``):

* The result is an ``(height, width, 3)`` float32 array, **top row first**.
* Pixel ``(row j, column i)`` of the result is the shader evaluated at
  ``fragCoord = (i + 0.5, height - 1 - j + 0.5)``: pixel centres at
  ``k + 0.5``, origin at the bottom left, so row 0 is the top of the image.
* Every shader uses ``uv = fragCoord / iResolution.y``: one uv unit is
  ``height`` pixels in both directions and uv.x runs over
  ``[0, width / height]``.
* Hard renders evaluate at pixel centres only (one sample, as the shader
  does).  They compute in float64 by default; pass ``dtype=np.float32`` to
  mimic a float32 kernel.  A pixel whose centre lies within rounding error
  of an edge may still differ between precisions (and between libm
  implementations of sin/cos/atan); compare with a small tolerance on the
  *count* of differing pixels, not zero.
* ``supersample_*(..., spp)`` averages the shader over ``spp x spp``
  stratified samples per pixel at the stratum centres
  ``(i + (a + 0.5) / spp, ...)``, ``a = 0 .. spp-1``: a box filter over the
  pixel, i.e. the fractional coverage of each pixel mixing the two colours.
  Deterministic (no jitter).

The ``CORPUS_INIT`` dictionary holds each corpus shader's initial parameter
values; ``tests/test_scenes.py`` checks it against the ``param`` lines of
the ``.adsl`` files, so ``render_disk(W, H, **CORPUS_INIT["disk"])`` is the
reference for ``adelta render corpus/disk.adsl``.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "CORPUS_INIT",
    "pixel_uv",
    "glsl_mod",
    "render_disk", "supersample_disk", "analytic_disk_area_derivative",
    "render_ring", "supersample_ring", "analytic_ring_area_derivative",
    "render_rect", "supersample_rect", "analytic_rect_area_derivative",
    "render_star", "supersample_star",
    "render_ellipse", "supersample_ellipse",
    "render_ellipse_outline", "supersample_ellipse_outline",
    "render_olympic_rings", "supersample_olympic_rings",
    "render_celtic_knot", "supersample_celtic_knot",
]

# The literal the corpus shaders use for pi (star.adsl, shadertoy_plain.glsl).
PI = 3.14159265

# Number of star points: the constant N_POINTS in corpus/star.adsl.
STAR_POINTS = 5.0

# Fixed colours of corpus/celtic_knot.adsl and corpus/olympic_rings.adsl.
CELTIC_INK = (0.0, 0.0, 0.0)
CELTIC_PAPER = (1.0, 1.0, 1.0)
OLYMPIC_BACKGROUND = (1.0, 1.0, 1.0)

# Sentinel depth "no ring yet" used by the ring-compositing shaders.
NO_DEPTH = -1.0e4


# --------------------------------------------------------------- corpus initial values

def _wreath(n, radius_of_wreath, centre=(0.5, 0.5), phase=0.5 * math.pi):
    """Centres of ``n`` points evenly spaced on a circle (rounded to 4 d.p.
    as written in celtic_knot.adsl) and their outward unit directions."""
    centres, radial = [], []
    for k in range(n):
        phi = phase + 2.0 * math.pi * k / n
        c, s = math.cos(phi), math.sin(phi)
        centres.append((round(centre[0] + radius_of_wreath * c, 4),
                        round(centre[1] + radius_of_wreath * s, 4)))
        radial.append((c, s))
    return centres, radial


def _celtic_init():
    centres, radial = _wreath(10, 0.3)
    tilts = []
    for k, (c, s) in enumerate(radial):
        sign = 1.0 if k % 2 == 0 else -1.0
        tilts.append((round(sign * c, 4), round(sign * s, 4)))
    return {
        "centers": centres,
        "radii": [0.13] * 10,
        "tilts": tilts,
        "band_half_width": 0.03,
        "stroke_width": 0.008,
    }


CORPUS_INIT = {
    # name of the corpus file -> keyword arguments of the render_* function
    "disk": dict(center=(0.5, 0.5), radius=0.25,
                 fill=(0.9, 0.2, 0.1), back=(1.0, 1.0, 1.0)),
    "ring": dict(center=(0.5, 0.5), radius=0.25, half_width=0.05,
                 fill=(0.1, 0.5, 0.9), back=(1.0, 1.0, 1.0)),
    "rect": dict(center=(0.5, 0.5), half_size=(0.3, 0.15), angle=0.3,
                 fill=(0.2, 0.6, 0.3), back=(1.0, 1.0, 1.0)),
    "star": dict(center=(0.5, 0.5), radius=0.35, ratio=0.45,
                 fill=(1.0, 0.8, 0.1), back=(0.1, 0.1, 0.3)),
    "ellipse_circle": dict(center=(0.45, 0.55), radius=0.2,
                           fill=(0.5, 0.5, 0.5), back=(1.0, 1.0, 1.0)),
    "ellipse_ring": dict(center=(0.45, 0.55), radius=0.2, half_width=0.05,
                         fill=(0.5, 0.5, 0.5), back=(1.0, 1.0, 1.0)),
    "olympic_rings": dict(
        centers=[(0.3158, 0.6467), (0.6579, 0.3543), (1.0, 0.6467),
                 (1.3421, 0.3543), (1.6842, 0.6467)],
        radii=[0.288] * 5,
        half_widths=[0.0278] * 5,
        colors=[(0.0, 0.5059, 0.7843),    # blue   (0, 129, 200)
                (0.9882, 0.6941, 0.1922),  # yellow (252, 177, 49)
                (0.0, 0.0, 0.0),           # black
                (0.0, 0.651, 0.3176),      # green  (0, 166, 81)
                (0.9333, 0.2, 0.3059)],    # red    (238, 51, 78)
        tilts=[0.5, -0.5, 0.5, -0.5, 0.5],
    ),
    "celtic_knot": _celtic_init(),
}


# --------------------------------------------------------------- sampling machinery

def pixel_uv(width, height, offset=(0.5, 0.5), dtype=np.float64):
    """uv = fragCoord / height at every pixel, arrays of shape (height, width),
    top row first.  ``offset`` is the sample position inside the pixel
    ((0.5, 0.5) is the centre, as Shadertoy)."""
    dtype = np.dtype(dtype)
    i = np.arange(width, dtype=dtype)
    j = np.arange(height, dtype=dtype)
    frag_x = i + dtype.type(offset[0])
    frag_y = (dtype.type(height - 1) - j) + dtype.type(offset[1])
    fx, fy = np.meshgrid(frag_x, frag_y)  # (height, width)
    h = dtype.type(height)
    return fx / h, fy / h


def _hard(shade, width, height, dtype=np.float64):
    u, v = pixel_uv(width, height, dtype=dtype)
    return np.ascontiguousarray(shade(u, v, dtype), dtype=np.float32)


def _supersample(shade, width, height, spp):
    spp = int(spp)
    if spp < 1:
        raise ValueError("spp must be >= 1")
    acc = np.zeros((height, width, 3), dtype=np.float64)
    for a in range(spp):
        for b in range(spp):
            off = ((a + 0.5) / spp, (b + 0.5) / spp)
            u, v = pixel_uv(width, height, offset=off)
            acc += shade(u, v, np.float64)
    return (acc / (spp * spp)).astype(np.float32)


def _vec(x, n, dtype):
    arr = np.asarray(x, dtype=dtype).reshape(-1)
    if arr.size == 1:
        arr = np.repeat(arr, n)
    if arr.size != n:
        raise ValueError(f"expected {n} components, got {arr.size}")
    return arr


def _select(cond, fill, back, dtype):
    """cond ? fill : back, per pixel, giving (H, W, 3)."""
    f = _vec(fill, 3, dtype)
    b = _vec(back, 3, dtype)
    return np.where(cond[..., None], f, b)


def glsl_mod(x, y):
    """GLSL mod: x - y * floor(x / y) (not numpy's fmod / remainder)."""
    return x - y * np.floor(x / y)


# --------------------------------------------------------------- disk (corpus/disk.adsl)

def _disk_shader(center, radius, fill, back):
    def shade(u, v, dtype):
        c = _vec(center, 2, dtype)
        r = np.dtype(dtype).type(radius)
        # float disk(vec2 p, vec2 c, float r) { return length(p - c) - r; }
        d = np.sqrt((u - c[0]) ** 2 + (v - c[1]) ** 2) - r
        return _select(d < 0.0, fill, back, dtype)
    return shade


def render_disk(width, height, center, radius, fill, back, dtype=np.float64):
    """corpus/disk.adsl: ``length(uv - center) - radius < 0.0 ? fill : back``.
    Returns (height, width, 3) float32, top row first."""
    return _hard(_disk_shader(center, radius, fill, back), width, height, dtype)


def supersample_disk(width, height, center, radius, fill, back, spp):
    """Box-filtered disk scene: spp x spp stratified samples per pixel."""
    return _supersample(_disk_shader(center, radius, fill, back), width, height, spp)


def _check_inside(width, height, xmin, xmax, ymin, ymax, what):
    if xmin < 0.0 or ymin < 0.0 or xmax > width / height or ymax > 1.0:
        raise ValueError(f"{what} must lie entirely inside the image for the "
                         "analytic derivative")


def analytic_disk_area_derivative(width, height, center, radius, fill, back):
    """d/d(radius) of the sum over all pixels of R+G+B of the (box-filtered)
    disk scene, for a disk entirely inside the image.

    In pixel units the disk has radius ``radius * H`` (uv = fragCoord / H, so
    one uv unit is H pixels in x and in y), hence area
    ``A = pi * radius^2 * H^2`` pixels.  With exact (area) coverage, the image
    total is ``sum(back) * W * H + (sum(fill) - sum(back)) * A``, so

        d total / d radius = (sum(fill) - sum(back)) * 2 * pi * radius * H^2.

    The width W does not appear.  The hard (point-sampled) render is
    piecewise constant in ``radius``; this is the derivative of its pixel
    pre-filtered (box) version, which is what Adelta's gradient estimates.
    Raises ValueError if the disk crosses the image border.
    """
    cx, cy = float(center[0]), float(center[1])
    r = float(radius)
    _check_inside(width, height, cx - r, cx + r, cy - r, cy + r, "the disk")
    dcol = float(np.sum(_vec(fill, 3, np.float64)) - np.sum(_vec(back, 3, np.float64)))
    return dcol * 2.0 * math.pi * r * height ** 2


# --------------------------------------------------------------- ring (corpus/ring.adsl)

def _sd_ring(u, v, c, r, w):
    # float sdRing(vec2 p, vec2 c, float r, float w) { return abs(length(p - c) - r) - w; }
    return np.abs(np.sqrt((u - c[0]) ** 2 + (v - c[1]) ** 2) - r) - w


def _ring_shader(center, radius, half_width, fill, back):
    def shade(u, v, dtype):
        t = np.dtype(dtype).type
        c = _vec(center, 2, dtype)
        d = _sd_ring(u, v, c, t(radius), t(half_width))
        return _select(d < 0.0, fill, back, dtype)
    return shade


def render_ring(width, height, center, radius, half_width, fill, back,
                dtype=np.float64):
    """corpus/ring.adsl: ``sdRing(uv, center, radius, half_width) < 0.0 ?
    fill : back`` with ``sdRing = abs(length(p - c) - r) - w``: the annulus
    of radii ``radius -/+ half_width``."""
    return _hard(_ring_shader(center, radius, half_width, fill, back),
                 width, height, dtype)


def supersample_ring(width, height, center, radius, half_width, fill, back, spp):
    """Box-filtered ring scene: spp x spp stratified samples per pixel."""
    return _supersample(_ring_shader(center, radius, half_width, fill, back),
                        width, height, spp)


def analytic_ring_area_derivative(width, height, center, radius, half_width,
                                  fill, back, wrt="radius"):
    """d/d(wrt) of the sum over pixels of R+G+B of the box-filtered ring scene
    (``wrt`` is ``"radius"`` or ``"half_width"``), ring inside the image and
    ``half_width < radius``.

    The annulus between radii ``r - w`` and ``r + w`` has area
    ``pi((r + w)^2 - (r - w)^2) = 4 pi r w`` in uv units, ``4 pi r w H^2``
    pixels, so d/dr = dcol * 4 pi w H^2 and d/dw = dcol * 4 pi r H^2 with
    ``dcol = sum(fill) - sum(back)``.  (The outer edge gains 2 pi (r+w) and
    the inner edge loses 2 pi (r-w) per unit of r.)
    """
    cx, cy = float(center[0]), float(center[1])
    r, w = float(radius), float(half_width)
    if not 0.0 < w < r:
        raise ValueError("need 0 < half_width < radius")
    ro = r + w
    _check_inside(width, height, cx - ro, cx + ro, cy - ro, cy + ro, "the ring")
    dcol = float(np.sum(_vec(fill, 3, np.float64)) - np.sum(_vec(back, 3, np.float64)))
    if wrt == "radius":
        return dcol * 4.0 * math.pi * w * height ** 2
    if wrt == "half_width":
        return dcol * 4.0 * math.pi * r * height ** 2
    raise ValueError("wrt must be 'radius' or 'half_width'")


# --------------------------------------------------------------- rect (corpus/rect.adsl)

def _rect_local(u, v, c, angle, dtype):
    """q = rotate2d(-angle) * (p - c) with rotate2d(a) = mat2(c, s, -s, c)
    (GLSL column-major: columns (cos a, sin a) and (-sin a, cos a), the
    counter-clockwise rotation by a)."""
    t = np.dtype(dtype).type
    a = -t(angle)
    ca, sa = np.cos(a), np.sin(a)
    px, py = u - c[0], v - c[1]
    # mat2 * vec2 = col0 * p.x + col1 * p.y
    qx = ca * px - sa * py
    qy = sa * px + ca * py
    return qx, qy


def _rect_shader(center, half_size, angle, fill, back):
    def shade(u, v, dtype):
        c = _vec(center, 2, dtype)
        h = _vec(half_size, 2, dtype)
        qx, qy = _rect_local(u, v, c, angle, dtype)
        # float sdBox(vec2 p, vec2 h) { vec2 d = abs(p) - h; return max(d.x, d.y); }
        d = np.maximum(np.abs(qx) - h[0], np.abs(qy) - h[1])
        return _select(d < 0.0, fill, back, dtype)
    return shade


def render_rect(width, height, center, half_size, angle, fill, back,
                dtype=np.float64):
    """corpus/rect.adsl: the rectangle ``|q.x| < half_size.x and |q.y| <
    half_size.y`` (as ``max(abs(q) - half_size) < 0.0``) in the frame
    ``q = rotate2d(-angle) * (uv - center)``; ``angle`` in radians,
    counter-clockwise (y up)."""
    return _hard(_rect_shader(center, half_size, angle, fill, back),
                 width, height, dtype)


def supersample_rect(width, height, center, half_size, angle, fill, back, spp):
    """Box-filtered rectangle scene: spp x spp stratified samples per pixel."""
    return _supersample(_rect_shader(center, half_size, angle, fill, back),
                        width, height, spp)


def analytic_rect_area_derivative(width, height, center, half_size, angle,
                                  fill, back, wrt="half_size.x"):
    """d/d(wrt) of the sum over pixels of R+G+B of the box-filtered rectangle
    scene, ``wrt`` in ``half_size.x``, ``half_size.y``, ``angle``,
    ``center.x``, ``center.y``; rectangle inside the image.

    Area ``4 hx hy`` uv units = ``4 hx hy H^2`` pixels: d/dhx = dcol 4 hy H^2,
    d/dhy = dcol 4 hx H^2; rotation and translation keep the area, so the
    derivatives with respect to angle and center are 0.
    """
    cx, cy = float(center[0]), float(center[1])
    hx, hy = float(half_size[0]), float(half_size[1])
    ca, sa = abs(math.cos(angle)), abs(math.sin(angle))
    ex, ey = hx * ca + hy * sa, hx * sa + hy * ca  # half extents of the bounding box
    _check_inside(width, height, cx - ex, cx + ex, cy - ey, cy + ey, "the rectangle")
    dcol = float(np.sum(_vec(fill, 3, np.float64)) - np.sum(_vec(back, 3, np.float64)))
    if wrt == "half_size.x":
        return dcol * 4.0 * hy * height ** 2
    if wrt == "half_size.y":
        return dcol * 4.0 * hx * height ** 2
    if wrt in ("angle", "center.x", "center.y"):
        return 0.0
    raise ValueError(f"unknown wrt {wrt!r}")


# --------------------------------------------------------------- star (corpus/star.adsl)

def _star_shader(center, radius, ratio, fill, back, points=STAR_POINTS):
    def shade(u, v, dtype):
        t = np.dtype(dtype).type
        c = _vec(center, 2, dtype)
        pi = t(PI)
        dx, dy = u - c[0], v - c[1]
        # float a = atan(d.y, d.x) - 0.5 * PI;      // 0 towards +y: a tip points up
        a = np.arctan2(dy, dx) - t(0.5) * pi
        # float starBoundary(float a, float r, float ratio)
        seg = t(2.0) * pi / t(points)
        tt = np.abs(t(2.0) * glsl_mod(a, seg) / seg - t(1.0))   # 1 at a tip, 0 between
        r_in = t(ratio) * t(radius)
        # mix(x, y, k) = x * (1 - k) + y * k  with x = ratio * r, y = r
        bound = r_in * (t(1.0) - tt) + t(radius) * tt
        inside = np.sqrt(dx * dx + dy * dy) < bound
        return _select(inside, fill, back, dtype)
    return shade


def render_star(width, height, center, radius, ratio, fill, back,
                dtype=np.float64):
    """corpus/star.adsl: a 5-pointed star, inside when
    ``length(d) < mix(ratio * radius, radius, abs(2 mod(a, seg)/seg - 1))``
    with ``d = uv - center``, ``a = atan(d.y, d.x) - PI/2``,
    ``seg = 2 PI / 5``: tips (distance ``radius``) at angles
    ``PI/2 + k seg`` (one points straight up), notches (distance
    ``ratio * radius``) halfway between, the boundary radius linear in the
    angle in between.  ``ratio = 1`` gives the disk of ``radius``."""
    return _hard(_star_shader(center, radius, ratio, fill, back), width, height, dtype)


def supersample_star(width, height, center, radius, ratio, fill, back, spp):
    """Box-filtered star scene: spp x spp stratified samples per pixel."""
    return _supersample(_star_shader(center, radius, ratio, fill, back),
                        width, height, spp)


# --------------------------------------------------------------- ellipse (targets only)

def _ellipse_value(u, v, center, axes, angle):
    """(x/a)^2 + (y/b)^2 in the ellipse's frame; < 1 inside."""
    ca, sa = math.cos(angle), math.sin(angle)
    px, py = u - center[0], v - center[1]
    x = ca * px + sa * py      # rotate by -angle
    y = -sa * px + ca * py
    return (x / axes[0]) ** 2 + (y / axes[1]) ** 2


def _ellipse_shader(center, axes, angle, fill, back):
    def shade(u, v, dtype):
        inside = _ellipse_value(u, v, center, axes, angle) < 1.0
        return _select(inside, fill, back, dtype)
    return shade


def render_ellipse(width, height, center, axes, angle, fill, back):
    """A filled ellipse, semi-axes ``axes = (a, b)`` (uv units) along
    directions rotated by ``angle`` (radians, counter-clockwise)."""
    return _hard(_ellipse_shader(center, axes, angle, fill, back), width, height)


def supersample_ellipse(width, height, center, axes, angle, fill, back, spp):
    """Box-filtered filled ellipse (the section 8.1.2 circle target)."""
    return _supersample(_ellipse_shader(center, axes, angle, fill, back),
                        width, height, spp)


def _ellipse_outline_shader(center, axes, angle, half_width, fill, back):
    outer = (axes[0] + half_width, axes[1] + half_width)
    inner = (axes[0] - half_width, axes[1] - half_width)

    def shade(u, v, dtype):
        inside = ((_ellipse_value(u, v, center, outer, angle) < 1.0)
                  & ~(_ellipse_value(u, v, center, inner, angle) < 1.0))
        return _select(inside, fill, back, dtype)
    return shade


def render_ellipse_outline(width, height, center, axes, angle, half_width,
                           fill, back):
    """A stroked ellipse: the band between the ellipses of semi-axes
    ``axes - half_width`` and ``axes + half_width``, background inside."""
    return _hard(_ellipse_outline_shader(center, axes, angle, half_width, fill, back),
                 width, height)


def supersample_ellipse_outline(width, height, center, axes, angle, half_width,
                                fill, back, spp):
    """Box-filtered stroked ellipse (the section 8.1.2 ring target)."""
    return _supersample(
        _ellipse_outline_shader(center, axes, angle, half_width, fill, back),
        width, height, spp)


# --------------------------------------------------------------- olympic rings

def _olympic_shader(centers, radii, half_widths, colors, tilts,
                    back=OLYMPIC_BACKGROUND):
    def shade(u, v, dtype):
        t = np.dtype(dtype).type
        col = np.broadcast_to(_vec(back, 3, dtype), u.shape + (3,)).copy()
        best = np.full(u.shape, t(NO_DEPTH), dtype=dtype)
        for i in range(len(centers)):
            c = _vec(centers[i], 2, dtype)
            # float ringDepth(vec2 p, vec2 c, float tilt) { return tilt * (p.x - c.x); }
            z = t(tilts[i]) * (u - c[0])
            d = _sd_ring(u, v, c, t(radii[i]), t(half_widths[i]))
            hit = (d < 0.0) & (z > best)
            best = np.where(hit, z, best)
            col = np.where(hit[..., None], _vec(colors[i], 3, dtype), col)
        return col
    return shade


def render_olympic_rings(width, height, centers, radii, half_widths, colors,
                         tilts, back=OLYMPIC_BACKGROUND, dtype=np.float64):
    """corpus/olympic_rings.adsl: rings composited by depth.  Ring i covers
    ``sdRing(uv, centers[i], radii[i], half_widths[i]) < 0.0`` and has depth
    ``tilts[i] * (uv.x - centers[i].x)`` (turned about the vertical axis
    through its centre); at each pixel the covering ring of largest depth
    wins (strictly larger: on a tie the earlier ring stays), white where none
    covers."""
    return _hard(_olympic_shader(centers, radii, half_widths, colors, tilts, back),
                 width, height, dtype)


def supersample_olympic_rings(width, height, centers, radii, half_widths,
                              colors, tilts, spp, back=OLYMPIC_BACKGROUND):
    return _supersample(_olympic_shader(centers, radii, half_widths, colors, tilts, back),
                        width, height, spp)


# --------------------------------------------------------------- celtic knot

def _celtic_shader(centers, radii, tilts, band_half_width, stroke_width):
    def shade(u, v, dtype):
        t = np.dtype(dtype).type
        best = np.full(u.shape, t(NO_DEPTH), dtype=dtype)
        # sdRing of the front ring; -1.0 ("deep inside a white band") where no
        # ring covers, so that one comparison decides ink or paper.
        front = np.full(u.shape, t(-1.0), dtype=dtype)
        for i in range(len(centers)):
            c = _vec(centers[i], 2, dtype)
            tl = _vec(tilts[i], 2, dtype)
            # depth: dot(ring_tilt[i], uv - ring_center[i])
            z = tl[0] * (u - c[0]) + tl[1] * (v - c[1])
            d = _sd_ring(u, v, c, t(radii[i]), t(band_half_width))
            hit = (d < 0.0) & (z > best)
            best = np.where(hit, z, best)
            front = np.where(hit, d, front)
        # ink within stroke_width of the front band's edges
        ink = front > -t(stroke_width)
        return _select(ink, CELTIC_INK, CELTIC_PAPER, dtype)
    return shade


def render_celtic_knot(width, height, centers, radii, tilts, band_half_width,
                       stroke_width, dtype=np.float64):
    """corpus/celtic_knot.adsl: rings drawn as white bands of half-width
    ``band_half_width`` with black strokes ``stroke_width`` wide along both
    edges, on white.  Ring i's depth is ``dot(tilts[i], uv - centers[i])``;
    the covering ring of largest depth (strictly) wins, so its white band
    hides the rings behind it and the pattern interlocks parametrically."""
    return _hard(_celtic_shader(centers, radii, tilts, band_half_width, stroke_width),
                 width, height, dtype)


def supersample_celtic_knot(width, height, centers, radii, tilts,
                            band_half_width, stroke_width, spp):
    return _supersample(_celtic_shader(centers, radii, tilts, band_half_width,
                                       stroke_width), width, height, spp)
