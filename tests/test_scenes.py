"""Checks of the pure-numpy reference scenes (tests/scenes.py) against
themselves, against the corpus files and against the generated targets.

None of this uses adelta.  The references must be right before adelta's
renders and gradients are compared with them.
"""

from __future__ import annotations

import importlib.util
import math
import re
from pathlib import Path

import numpy as np
import pytest

import scenes

ROOT = Path(__file__).resolve().parent.parent
CORPUS = ROOT / "corpus"

# A non-square size catches width/height mix-ups (uv = fragCoord / height).
W, H = 96, 64

DISK = dict(center=(0.7, 0.5), radius=0.2, fill=(0.9, 0.2, 0.1), back=(0.2, 0.3, 1.0))
RING = dict(center=(0.75, 0.5), radius=0.3, half_width=0.06,
            fill=(0.1, 0.5, 0.9), back=(1.0, 1.0, 1.0))
RECT = dict(center=(0.75, 0.5), half_size=(0.3, 0.15), angle=0.3,
            fill=(0.2, 0.6, 0.3), back=(1.0, 0.9, 0.8))
STAR = dict(center=(0.75, 0.5), radius=0.4, ratio=0.45,
            fill=(1.0, 0.8, 0.1), back=(0.1, 0.1, 0.3))


def dcol(p):
    return float(np.sum(p["fill"]) - np.sum(p["back"]))


def covered_area(img, p):
    """Pixels covered by the shape (fractional), from the image total."""
    back_total = np.sum(p["back"]) * img.shape[0] * img.shape[1]
    return (float(np.sum(img, dtype=np.float64)) - back_total) / dcol(p)


# ------------------------------------------------------------------ conventions

def test_shape_dtype_and_top_row_first():
    p = dict(DISK, center=(0.4, 0.75), radius=0.2)  # disk in the upper part
    img = scenes.render_disk(W, H, **p)
    assert img.shape == (H, W, 3) and img.dtype == np.float32
    rows = np.nonzero(np.any(img[..., 0] > 0.5, axis=1))[0]  # fill has R = 0.9
    # uv.y in [0.55, 0.95] -> fragCoord.y in [35.2, 60.8] -> rows 3 .. 28
    assert rows.min() == 3 and rows.max() == 28
    # disk centre pixel: fragCoord (0.4*64, 0.75*64) = (25.6, 48) -> col 25, row 15/16
    np.testing.assert_array_equal(img[15, 25], np.float32(p["fill"]))
    np.testing.assert_array_equal(img[H - 1, W - 1], np.float32(p["back"]))


def test_pixel_centres():
    u, v = scenes.pixel_uv(4, 2)
    np.testing.assert_allclose(u[0], np.array([0.5, 1.5, 2.5, 3.5]) / 2)
    np.testing.assert_allclose(v[:, 0], np.array([1.5, 0.5]) / 2)  # top row first


def test_comparison_is_strict():
    # A pixel centre exactly on the edge (distance == radius) is outside (<).
    # fragCoord of column 0 is 0.5; center.x = 0.5 / H + radius puts it on the edge
    r = 0.25
    p = dict(DISK, center=(0.5 / H + r, 0.5 / H), radius=r)
    img = scenes.render_disk(W, H, **p)
    np.testing.assert_array_equal(img[H - 1, 0], np.float32(p["back"]))


def test_glsl_mod_matches_definition():
    x = np.array([-7.5, -0.1, 0.0, 0.3, 7.5])
    np.testing.assert_allclose(scenes.glsl_mod(x, 2.0), x - 2.0 * np.floor(x / 2.0))
    assert np.all(scenes.glsl_mod(x, 2.0) >= 0.0)


# ------------------------------------------------------------------ supersampling vs hard

CASES = [
    ("disk", scenes.render_disk, scenes.supersample_disk, DISK),
    ("ring", scenes.render_ring, scenes.supersample_ring, RING),
    ("rect", scenes.render_rect, scenes.supersample_rect, RECT),
    ("star", scenes.render_star, scenes.supersample_star, STAR),
]


@pytest.mark.parametrize("name,hard,soft,p", CASES, ids=[c[0] for c in CASES])
def test_one_sample_supersampling_is_the_hard_render(name, hard, soft, p):
    np.testing.assert_array_equal(soft(W, H, spp=1, **p), hard(W, H, **p))


@pytest.mark.parametrize("name,hard,soft,p", CASES, ids=[c[0] for c in CASES])
def test_supersampled_mean_approaches_hard_mean(name, hard, soft, p):
    w, h_ = 2 * W, 2 * H
    h = hard(w, h_, **p)
    s = soft(w, h_, spp=32, **p)
    # pixel values stay between the two colours, and only edge pixels are mixed
    lo = np.minimum(p["fill"], p["back"]) - 1e-6
    hi = np.maximum(p["fill"], p["back"]) + 1e-6
    assert np.all((s >= lo) & (s <= hi))
    mixed = np.any(np.abs(s - h) > 1e-6, axis=-1)
    assert 0 < mixed.sum() < 0.25 * w * h_
    # same covered area to 1% (the hard render miscounts a few edge pixels)
    a_hard, a_soft = covered_area(h, p), covered_area(s, p)
    assert abs(a_hard - a_soft) < 0.01 * a_soft
    np.testing.assert_allclose(h.mean(), s.mean(), atol=1e-3)


def test_supersampled_areas_match_geometry():
    cases = [
        (scenes.supersample_disk(W, H, spp=32, **DISK), DISK,
         math.pi * DISK["radius"] ** 2),
        (scenes.supersample_ring(W, H, spp=32, **RING), RING,
         4.0 * math.pi * RING["radius"] * RING["half_width"]),
        (scenes.supersample_rect(W, H, spp=32, **RECT), RECT,
         4.0 * RECT["half_size"][0] * RECT["half_size"][1]),
    ]
    for img, p, uv_area in cases:
        assert covered_area(img, p) == pytest.approx(uv_area * H * H, rel=2e-3)


# ------------------------------------------------------------------ analytic derivatives vs FD

def fd_total(soft, p, key, step, spp=32, comp=None):
    """Central difference of the image total (sum of R+G+B over pixels)."""
    def total(delta):
        q = dict(p)
        if comp is None:
            q[key] = p[key] + delta
        else:
            v = list(p[key])
            v[comp] += delta
            q[key] = tuple(v)
        return float(np.sum(soft(W, H, spp=spp, **q), dtype=np.float64))
    return (total(step) - total(-step)) / (2.0 * step)


def test_disk_area_derivative_matches_fd():
    for r in (0.1, 0.2, 0.3):
        p = dict(DISK, center=(0.75, 0.5), radius=r)
        exact = scenes.analytic_disk_area_derivative(W, H, **p)
        assert exact == pytest.approx(dcol(p) * 2 * math.pi * r * H * H)
        fd = fd_total(scenes.supersample_disk, p, "radius", step=0.02)
        assert fd == pytest.approx(exact, rel=0.01), (r, fd, exact)


def test_disk_area_derivative_independent_of_width():
    p = dict(DISK, center=(0.5, 0.5))
    assert (scenes.analytic_disk_area_derivative(64, 64, **p)
            == scenes.analytic_disk_area_derivative(200, 64, **p))


def test_disk_area_derivative_rejects_clipped_disk():
    with pytest.raises(ValueError):
        scenes.analytic_disk_area_derivative(W, H, **dict(DISK, center=(0.1, 0.5)))


@pytest.mark.parametrize("wrt", ["radius", "half_width"])
def test_ring_area_derivative_matches_fd(wrt):
    exact = scenes.analytic_ring_area_derivative(W, H, wrt=wrt, **RING)
    fd = fd_total(scenes.supersample_ring, RING, wrt, step=0.015)
    assert fd == pytest.approx(exact, rel=0.01)


@pytest.mark.parametrize("wrt,key,comp", [("half_size.x", "half_size", 0),
                                          ("half_size.y", "half_size", 1)])
def test_rect_area_derivative_matches_fd(wrt, key, comp):
    exact = scenes.analytic_rect_area_derivative(W, H, wrt=wrt, **RECT)
    fd = fd_total(scenes.supersample_rect, RECT, key, step=0.015, comp=comp)
    assert fd == pytest.approx(exact, rel=0.01)


@pytest.mark.parametrize("key,comp", [("angle", None), ("center", 0), ("center", 1)])
def test_rect_area_invariant_under_rotation_and_translation(key, comp):
    assert scenes.analytic_rect_area_derivative(
        W, H, wrt=key if comp is None else f"center.{'xy'[comp]}", **RECT) == 0.0
    fd = fd_total(scenes.supersample_rect, RECT, key, step=0.02, comp=comp)
    scale = scenes.analytic_rect_area_derivative(W, H, wrt="half_size.x", **RECT)
    assert abs(fd) < 0.01 * abs(scale)


# ------------------------------------------------------------------ shape identities

def test_star_with_ratio_one_is_the_disk():
    p = dict(STAR, ratio=1.0)
    disk = dict(center=p["center"], radius=p["radius"], fill=p["fill"], back=p["back"])
    star = scenes.render_star(W, H, **p)
    ref = scenes.render_disk(W, H, **disk)
    # mix(r, r, t) == r up to rounding: at most a pixel centre on the edge differs
    assert np.sum(np.any(star != ref, axis=-1)) <= 2


def test_star_has_five_fold_symmetry_and_a_tip_up():
    p = dict(STAR, center=(0.75, 0.5))
    img = scenes.supersample_star(W, H, spp=8, **p)
    area = covered_area(img, p)
    r, k = p["radius"], p["ratio"]
    # each of 10 half-arms: integral of 0.5*rho(a)^2 over a half segment, rho linear
    seg = 2 * math.pi / 5
    half_arm = 0.5 * (seg / 2) * (r * r + r * k * r + (k * r) ** 2) / 3
    assert area == pytest.approx(10 * half_arm * H * H, rel=0.01)
    # the topmost covered row is the tip straight up: uv.y = 0.5 + r = 0.9
    hard = scenes.render_star(W, H, **p)
    inside = np.all(hard == np.float32(p["fill"]), axis=-1)
    top = np.nonzero(inside.any(axis=1))[0].min()
    assert abs((H - top - 0.5) / H - (0.5 + r)) < 1.5 / H
    cols = np.nonzero(inside[top])[0]
    assert abs((cols.mean() + 0.5) / H - 0.75) < 1.5 / H


def test_rect_quarter_turn_swaps_half_sizes():
    a = scenes.supersample_rect(W, H, spp=8, **dict(RECT, angle=0.0))
    b = scenes.supersample_rect(W, H, spp=8, **dict(RECT, angle=math.pi / 2,
                                                   half_size=RECT["half_size"][::-1]))
    np.testing.assert_allclose(a, b, atol=1e-5)


def test_rect_rotation_is_counter_clockwise():
    # a thin bar along +x, turned by +45 degrees, covers the upper right diagonal
    p = dict(RECT, center=(0.75, 0.5), half_size=(0.4, 0.02), angle=math.pi / 4)
    img = scenes.render_rect(W, H, **p)
    inside = np.all(img == np.float32(p["fill"]), axis=-1)
    # uv (0.75 + 0.2, 0.5 + 0.2) is on the bar; (0.75 + 0.2, 0.5 - 0.2) is not
    col = int(0.95 * H)
    assert inside[H - 1 - int(0.7 * H), col]
    assert not inside[H - 1 - int(0.3 * H), col]


def test_olympic_initial_values_match_target():
    target_path = ROOT / "targets" / "olympic_rings.png"
    import OpenImageIO as oiio  # required: fail, never skip
    inp = oiio.ImageInput.open(str(target_path))
    target = inp.read_image(oiio.FLOAT)
    inp.close()
    p = scenes.CORPUS_INIT["olympic_rings"]
    render = scenes.render_olympic_rings(960, 480, **p)
    assert float(np.mean((render - target) ** 2)) < 2e-3
    # the interlocking is right: no large wrong-colour blob at the crossings
    wrong = np.max(np.abs(render - target), axis=-1) > 0.5
    assert wrong.sum() < 0.01 * wrong.size


def test_celtic_knot_interlocks():
    p = scenes.CORPUS_INIT["celtic_knot"]
    img = scenes.render_celtic_knot(640, 640, **p)
    ink = img[..., 0] < 0.5
    assert 0.05 < ink.mean() < 0.3
    # crossing of ring 0 (top) and ring 1: the outer crossing has ring 0 on
    # top, the inner one ring 1 (ring 0's band hides ring 1 at the former)
    c0, c1 = np.array(p["centers"][0]), np.array(p["centers"][1])
    r = p["radii"][0]
    mid, e = 0.5 * (c0 + c1), (c1 - c0) / np.linalg.norm(c1 - c0)
    n = np.array([-e[1], e[0]])
    h = math.sqrt(r * r - (0.5 * np.linalg.norm(c1 - c0)) ** 2)
    pts = [mid + h * n, mid - h * n]
    outer = max(pts, key=lambda q: np.linalg.norm(q - 0.5))
    inner = min(pts, key=lambda q: np.linalg.norm(q - 0.5))

    def depth(i, q):
        return float(np.dot(p["tilts"][i], q - np.array(p["centers"][i])))
    assert depth(0, outer) > depth(1, outer)
    assert depth(0, inner) < depth(1, inner)


# ------------------------------------------------------------------ corpus files

# corpus file -> {param name in the .adsl file: keyword of the render_* function}
PARAM_KEYS = {
    "disk": {k: k for k in ("center", "radius", "fill", "back")},
    "ellipse_circle": {k: k for k in ("center", "radius", "fill", "back")},
    "ring": {k: k for k in ("center", "radius", "half_width", "fill", "back")},
    "ellipse_ring": {k: k for k in ("center", "radius", "half_width", "fill", "back")},
    "rect": {k: k for k in ("center", "half_size", "angle", "fill", "back")},
    "star": {k: k for k in ("center", "radius", "ratio", "fill", "back")},
    "olympic_rings": {"ring_center": "centers", "ring_radius": "radii",
                      "ring_half_width": "half_widths", "ring_color": "colors",
                      "ring_tilt": "tilts"},
    "celtic_knot": {"ring_center": "centers", "ring_radius": "radii",
                    "ring_tilt": "tilts", "band_half_width": "band_half_width",
                    "stroke_width": "stroke_width"},
}
PARAM_COUNTS = {"olympic_rings": 40, "celtic_knot": 52}

_PARAM_RE = re.compile(
    r"\bparam\s+(\w+)\s+(\w+)\s*(\[\s*\d+\s*\])?\s*=\s*(.*?)"
    r"(\s+in\s*\[\s*([-+\d.eE]+)\s*,\s*([-+\d.eE]+)\s*\])?\s*;", re.S)
_TOKEN_RE = re.compile(r"\s*(?:([A-Za-z_]\w*)|([-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?)|(.))")
_VEC_SIZES = {"float": 1, "vec2": 2, "vec3": 3, "vec4": 4}


def strip_comments(src):
    src = re.sub(r"/\*.*?\*/", " ", src, flags=re.S)
    return re.sub(r"//[^\n]*", "", src)


def eval_constructor(text):
    """Flatten a GLSL constant initialiser (numbers, vecN(...), T[n](...))."""
    toks = [m for m in _TOKEN_RE.findall(text) if any(m)]
    pos = 0

    def expr():
        nonlocal pos
        ident, num, punct = toks[pos]
        pos += 1
        if num:
            return [float(num)]
        if punct == "-":
            return [-x for x in expr()]
        assert ident in _VEC_SIZES, f"unexpected {toks[pos - 1]}"
        is_array = False
        if toks[pos][2] == "[":
            pos += 3  # '[' n ']'
            is_array = True
        assert toks[pos][2] == "("
        pos += 1
        vals = []
        while True:
            vals += expr()
            sep = toks[pos][2]
            pos += 1
            if sep == ")":
                break
            assert sep == ","
        if not is_array and len(vals) == 1:
            vals = vals * _VEC_SIZES[ident]
        return vals
    vals = expr()
    assert pos == len(toks), f"trailing tokens in {text!r}"
    return vals


def corpus_params(name):
    src = strip_comments((CORPUS / f"{name}.adsl").read_text())
    out = {}
    for m in _PARAM_RE.finditer(src):
        typ, pname, arr, init, rng, lo, hi = m.groups()
        n = _VEC_SIZES[typ] * (int(arr.strip("[] ")) if arr else 1)
        vals = eval_constructor(init)
        assert len(vals) == n, (name, pname, len(vals), n)
        out[pname] = (vals, (float(lo), float(hi)) if rng else None)
    assert len(out) == src.count("param "), f"unparsed param in {name}"
    return out


def flat(x):
    return [float(v) for v in np.asarray(x, dtype=np.float64).reshape(-1)]


@pytest.mark.parametrize("name", sorted(PARAM_KEYS))
def test_corpus_initial_values_match_references(name):
    params = corpus_params(name)
    keys = PARAM_KEYS[name]
    assert set(params) == set(keys)
    init = scenes.CORPUS_INIT[name]
    assert set(init) == set(keys.values())
    for pname, (vals, rng) in params.items():
        assert vals == pytest.approx(flat(init[keys[pname]]), abs=1e-12), pname
        if rng is not None:
            assert rng[0] < rng[1]
            assert all(rng[0] <= v <= rng[1] for v in vals), (pname, rng)
    if name in PARAM_COUNTS:
        assert sum(len(v) for v, _ in params.values()) == PARAM_COUNTS[name]


def test_every_corpus_file_has_a_header():
    for path in sorted(CORPUS.glob("*.adsl")) + sorted(CORPUS.glob("*.glsl")):
        head = path.read_text().splitlines()[0]
        assert head.startswith(f"// {path.name}:"), path.name


# Mesa (llvmpipe, EGL) renders the corpus as GLSL ES 3.00 with each `param`
# turned into a `const` and each annotation (`@prunable(i)`) removed: an independent check that the .adsl sources and the
# numpy references compute the same images, pixel for pixel.
GL_CASES = [
    ("disk", scenes.render_disk, 256, 256),
    ("disk", scenes.render_disk, 97, 61),
    ("ring", scenes.render_ring, 256, 256),
    ("rect", scenes.render_rect, 200, 120),
    ("star", scenes.render_star, 301, 199),
    ("ellipse_circle", scenes.render_disk, 256, 256),
    ("ellipse_ring", scenes.render_ring, 256, 256),
    ("olympic_rings", scenes.render_olympic_rings, 960, 480),
    ("celtic_knot", scenes.render_celtic_knot, 640, 640),
]

_ANNOTATION_RE = re.compile(r"@\w+(\([^)]*\))?")
_GL_VS = "#version 300 es\nin vec2 pos;\nvoid main() { gl_Position = vec4(pos, 0.0, 1.0); }\n"
_GL_HEAD = ("#version 300 es\nprecision highp float;\nprecision highp int;\n"
            "uniform vec3 iResolution;\nuniform float iTime;\nuniform int iFrame;\n"
            "uniform vec4 iMouse;\nout vec4 adelta_out;\n#line 1\n")
_GL_TAIL = ("\nvoid main() { vec4 c = vec4(0.0); mainImage(c, gl_FragCoord.xy);"
            " adelta_out = c; }\n")


@pytest.fixture(scope="module")
def gl_render():
    import moderngl  # required (EGL): fail, never skip
    ctx = moderngl.create_standalone_context(backend="egl")

    def render(path, width, height):
        src = _PARAM_RE.sub(lambda m: f"const {m.group(1)} {m.group(2)}"
                            f"{m.group(3) or ''} = {m.group(4)};", path.read_text())
        src = _ANNOTATION_RE.sub("", src)   # adsl-only, like param
        prog = ctx.program(vertex_shader=_GL_VS,
                           fragment_shader=_GL_HEAD + src + _GL_TAIL)
        if "iResolution" in prog:
            prog["iResolution"].value = (float(width), float(height), 1.0)
        vbo = ctx.buffer(np.array([-1, -1, 3, -1, -1, 3], "f4").tobytes())
        vao = ctx.vertex_array(prog, [(vbo, "2f", "pos")])
        fbo = ctx.framebuffer(color_attachments=[ctx.texture((width, height), 4, dtype="f4")])
        fbo.use()
        ctx.viewport = (0, 0, width, height)
        vao.render(moderngl.TRIANGLES)
        data = np.frombuffer(fbo.read(components=4, dtype="f4"), "f4")
        for obj in (vao, vbo, prog, fbo):
            obj.release()
        return data.reshape(height, width, 4)[::-1, :, :3]  # GL rows are bottom-up

    yield render
    ctx.release()


@pytest.mark.parametrize("name,fn,width,height", GL_CASES,
                         ids=[f"{c[0]}-{c[2]}x{c[3]}" for c in GL_CASES])
def test_corpus_matches_reference_through_gl(gl_render, name, fn, width, height):
    gl = gl_render(CORPUS / f"{name}.adsl", width, height)
    ref = fn(width, height, dtype=np.float32, **scenes.CORPUS_INIT[name])
    differing = np.any(np.abs(gl - ref) > 1e-6, axis=-1)
    # float32 rounding can flip a pixel centre lying on an edge; allow a few
    assert differing.sum() <= 3, differing.sum()


def test_plain_shadertoy_shader_compiles_as_glsl_es(gl_render):
    img = gl_render(CORPUS / "shadertoy_plain.glsl", 160, 90)
    assert np.all(np.isfinite(img)) and img.std() > 0.01


# ------------------------------------------------------------------ targets

def _load_make_targets():
    spec = importlib.util.spec_from_file_location(
        "adelta_make_targets", ROOT / "scripts" / "make_targets.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_targets_are_up_to_date():
    assert _load_make_targets().main(["--check"]) == 0


def test_disk_target_is_exactly_the_shader_at_true_params():
    mt = _load_make_targets()
    img = mt.read_png(ROOT / "targets" / "disk.png").astype(np.float32) / 255.0
    ref = scenes.render_disk(256, 256, **mt.DISK_TRUE)
    np.testing.assert_allclose(img, ref, atol=1e-6)
    init = scenes.render_disk(256, 256, **scenes.CORPUS_INIT["disk"])
    assert float(np.mean((init - img) ** 2)) > 0.01  # the fit has work to do


def test_ring_target_is_exactly_the_shader_at_true_params():
    mt = _load_make_targets()
    img = mt.read_png(ROOT / "targets" / "ring.png").astype(np.float32) / 255.0
    ref = scenes.render_ring(256, 256, **mt.RING_TRUE)
    np.testing.assert_allclose(img, ref, atol=1e-6)
