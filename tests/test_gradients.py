"""Aδ gradients of corpus shaders against independent references:

- the gradient theorem: the sum over pixels of d(R+G+B)/dθ equals the
  derivative of the total of a supersampled render (central differences of
  the box-filtered scene from tests/scenes.py, 64+ samples per pixel);
- per-pixel maps agree in shape and sign with supersampled finite
  differences (paper figure 15: a ring's edges have opposite signs);
- parametric depth order needs random variables (section 7.2);
- plain AD gives zero on Dirac parameters;
- extremes stay finite.
"""

import numpy as np
import pytest

import scenes
from adelta.api import Shader
from adelta.cli import main

W, H = 96, 64
SPP = 10  # 100 samples per pixel


def _load(name):
    return Shader.load(f"corpus/{name}.adsl")


def _supersampled_total_derivative(render_ss, kwargs, key, index, h):
    def total(delta):
        kw = {k: (np.array(v, dtype=float).copy() if isinstance(v, (list, tuple, np.ndarray)) else v)
              for k, v in kwargs.items()}
        if index is None:
            kw[key] = kw[key] + delta
        else:
            kw[key][index] += delta
        return render_ss(W, H, spp=SPP, **kw).astype(np.float64).sum()
    return (total(h) - total(-h)) / (2 * h)


CASES = [
    ("disk", scenes.supersample_disk, dict(center=(0.7, 0.45), radius=0.23, fill=(0.9, 0.2, 0.1), back=(1.0, 1.0, 1.0)),
     [("radius", "radius", None), ("center.x", "center", 0), ("center.y", "center", 1)]),
    ("ring", scenes.supersample_ring, dict(center=(0.75, 0.5), radius=0.25, half_width=0.05,
                                           fill=(0.1, 0.5, 0.9), back=(1.0, 1.0, 1.0)),
     [("radius", "radius", None), ("half_width", "half_width", None), ("center.y", "center", 1)]),
    ("rect", scenes.supersample_rect, dict(center=(0.72, 0.5), half_size=(0.3, 0.15), angle=0.3,
                                           fill=(0.2, 0.6, 0.3), back=(1.0, 1.0, 1.0)),
     [("half_size.x", "half_size", 0), ("angle", "angle", None), ("center.x", "center", 0)]),
]


def _params_for(shader, kwargs):
    vals = {}
    for p in shader.params:
        if p.name in kwargs:
            vals[p.name] = kwargs[p.name]
    return vals


@pytest.mark.parametrize("name,ss,kwargs,comps", CASES, ids=[c[0] for c in CASES])
def test_gradient_theorem_against_supersampled_render(name, ss, kwargs, comps):
    shader = _load(name)
    params = _params_for(shader, kwargs)
    for comp, key, index in comps:
        grad = shader.grad((W, H), comp, params, backend="numpy").astype(np.float64)
        ours = grad.sum()
        want = _supersampled_total_derivative(ss, kwargs, key, index, 2e-3)
        # translations and rotations have a zero total; compare those with
        # the size of the map (its edges' contributions cancel)
        scale = max(abs(want), 0.5 * np.abs(grad).sum())
        assert abs(ours - want) <= 0.05 * scale, (name, comp, ours, want)
        ad = shader.grad((W, H), comp, params, method="ad", backend="numpy")
        assert np.all(ad == 0), (name, comp)


def _blur(a):
    p = np.pad(a, 1)
    return sum(p[1 + dy:1 + dy + a.shape[0], 1 + dx:1 + dx + a.shape[1]] for dy in (-1, 0, 1) for dx in (-1, 0, 1)) / 9


@pytest.mark.parametrize("name,ss,kwargs,comps", CASES, ids=[c[0] for c in CASES])
def test_maps_correlate_with_supersampled_finite_differences(name, ss, kwargs, comps):
    shader = _load(name)
    params = _params_for(shader, kwargs)
    comp, key, index = comps[0]
    ours = shader.grad((W, H), comp, params, backend="numpy").astype(np.float64)
    h = 4e-3

    def img(delta):
        kw = {k: (np.array(v, dtype=float).copy() if isinstance(v, (list, tuple)) else v) for k, v in kwargs.items()}
        if index is None:
            kw[key] = kw[key] + delta
        else:
            kw[key][index] += delta
        return ss(W, H, spp=SPP, **kw).astype(np.float64).sum(axis=-1)
    fd = (img(h) - img(-h)) / (2 * h)
    corr = np.corrcoef(_blur(ours).ravel(), _blur(fd).ravel())[0, 1]
    assert corr > 0.9, (name, corr)


def test_ring_edges_have_opposite_signs():
    shader = _load("ring")
    params = {"center": [0.75, 0.5], "radius": 0.25, "half_width": 0.05}
    g = shader.grad((W, H), "radius", params, backend="numpy")[::-1]  # bottom row first
    x, y = np.meshgrid((np.arange(W) + 0.5) / H, (np.arange(H) + 0.5) / H)
    d = np.hypot(x - 0.75, y - 0.5)
    outer = g[np.abs(d - 0.30) < 1.0 / H]
    inner = g[np.abs(d - 0.20) < 1.0 / H]
    # fill (sum 1.5) is darker than the white back (sum 3): growing the ring
    # turns back into fill at the outer edge and fill into back at the inner edge
    assert outer.sum() < 0 < inner.sum()


DEPTH = """
param float z1 = 0.6 in [0.0, 1.0];
param float z2 = 0.5 in [0.0, 1.0];
void mainImage(out vec4 fragColor, in vec2 fragCoord) {
    vec2 uv = fragCoord / iResolution.y;
    bool a = length(uv - vec2(0.4, 0.5)) < 0.3;
    bool b = length(uv - vec2(0.8, 0.5)) < 0.3;
    vec3 col = vec3(1.0);
    if (a && (!b || z1 > z2)) col = vec3(1.0, 0.0, 0.0);
    else if (b) col = vec3(0.0, 0.0, 1.0);
    fragColor = vec4(col, 1.0);
}
"""


def test_parametric_depth_needs_random_variables():
    shader = Shader.from_source(DEPTH, "depth.adsl")
    assert {p["name"]: p["dirac"] for p in shader.info()} == {"z1": True, "z2": True}
    plain = shader.grad((W, H), "z1", backend="numpy")
    assert np.all(plain == 0)
    # red and blue have the same R+G+B, so look at the red channel through a seed
    seeds = {"r": np.ones((H, W)), "g": np.zeros((H, W)), "b": np.zeros((H, W))}
    assert np.all(shader.grad((W, H), "z1", backend="numpy", seeds=seeds) == 0)
    red = shader.grad((W, H), "z1", backend="numpy", random_vars=True, seed=3, rv_scale=0.5, seeds=seeds)
    assert np.count_nonzero(red) > 20
    assert red.sum() > 0  # a larger z1 brings the red disk in front
    again = shader.grad((W, H), "z1", backend="numpy", random_vars=True, seed=3, rv_scale=0.5, seeds=seeds)
    np.testing.assert_array_equal(red, again)


@pytest.mark.parametrize("radius", [1e-6, 1e-3, 0.02, 0.6, 1e6])
@pytest.mark.parametrize("fp64", [False, True])
def test_extremes_are_finite(radius, fp64):
    shader = _load("disk")
    for comp in ("radius", "center.x"):
        for method in ("adelta", "ad", "fd"):
            g = shader.grad((24, 16), comp, {"radius": radius}, method=method, backend="numpy", fp64=fp64)
            assert np.all(np.isfinite(g)), (radius, comp, method)


def test_pixel_centres_exactly_on_edges_and_guard_threshold():
    # a rectangle edge through pixel centres: uv.x = 8.5 / 16 exactly
    src = """
    param float e = 0.53125 in [0.0, 1.0];
    param float k = 1.0 in [0.0, 2.0];
    void mainImage(out vec4 fragColor, in vec2 fragCoord) {
        vec2 uv = fragCoord / iResolution.y;
        float v = uv.x > e ? 1.0 : 0.0;
        float w = sqrt(v * k + 1e-4 * uv.y);   // composition across the edge, near the 1e-4 guard
        fragColor = vec4(v, w, log(max(v, 0.0)), 1.0);
    }"""
    shader = Shader.from_source(src, "edge.adsl")
    for comp in ("e", "k"):
        for fp64 in (False, True):
            g = shader.grad((32, 16), comp, backend="numpy", fp64=fp64)
            assert np.all(np.isfinite(g))


def test_every_corpus_shader_gradient_is_finite_at_range_ends():
    for name in ("disk", "ring", "rect", "star", "olympic_rings", "celtic_knot"):
        shader = _load(name)
        lo, hi = shader.layout.lo_hi()
        init = shader.layout.init_vector()
        for end in (lo, hi):
            vec = np.where(np.isnan(end), init, end)
            comp = shader.layout.component_names[0]
            g = shader.grad((24, 16), comp, vec, backend="numpy")
            assert np.all(np.isfinite(g)), name


def test_grad_command_writes_top_row_first(tmp_path):
    out = tmp_path / "g.npy"
    code = main(["grad", "corpus/disk.adsl", "--size", "48x32", "--param", "center.y",
                 "--backend", "numpy", "-o", str(out)])
    assert code == 0
    g = np.load(out)
    assert g.shape == (32, 48) and g.dtype == np.float32
    fd = Shader.load("corpus/disk.adsl").grad((48, 32), "center.y", method="fd", step=0.03, backend="numpy")
    # moving the disk up: the top edge (near row 0) gains fill, the bottom loses it
    assert np.corrcoef(_blur(g.astype(float)).ravel(), _blur(fd.astype(float)).ravel())[0, 1] > 0.5
    png = tmp_path / "g.png"
    assert main(["grad", "corpus/disk.adsl", "--size", "48x32", "--param", "radius",
                 "--backend", "numpy", "-o", str(png)]) == 0
    assert png.stat().st_size > 0


@pytest.mark.parametrize("backend", ["numpy", "opencl"])
def test_grad_without_seeds_equals_seeds_of_one(backend):
    """``Shader.grad`` folds the seeds of d(R+G+B) into its program; the map
    is the one seeded with planes of ones."""
    from adelta.api import Shader
    s = Shader.load("corpus/olympic_rings.adsl")
    size = (61, 37)
    ones = {c: np.ones((size[1], size[0]), np.float32) for c in "rgb"}
    for comp in ("ring_center[1].x", "ring_radius[2]", "ring_color[0].y"):
        a = s.grad(size, comp, backend=backend)
        b = s.grad(size, comp, backend=backend, seeds=ones)
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-6)
        assert np.count_nonzero(a) > 0


@pytest.mark.parametrize("name", ["olympic_rings", "tf_logo_cast"])
def test_axis_specialised_program_equals_the_full_one_where_jumps_lie_along_one_axis(name):
    """The lazy flag keeps the axes apart (``axis_flags``): where only the x
    kernels (only the y kernels) may sample a live jump, the program with
    its axis choice fixed to that axis (``axis_specialised``: the other
    axis's flip tests and neighbours folded away) gives the full program's
    gradient bit for bit; elsewhere it may not."""
    from adelta.runtime.backend import EvalInputs
    from adelta.runtime.numpy import evaluate
    from adelta.emit.opencl import lazy_selects
    from adelta.ir.ops import Op
    from adelta.ir.passes import eliminate_dead_code
    from adelta.ir.program import Program
    from adelta.transform.gradient import Wrt, axis_flags, axis_specialised
    shader = _load(name)
    full = shader.gradient_program([Wrt(Op.PARAM, i) for i in range(shader.layout.size)])
    flag, _ = lazy_selects(full, full.outputs)
    sampled_x, sampled_y = axis_flags(full, flag)
    flags = eliminate_dead_code(Program(list(full.instrs), list(full.spans),
                                        [("sx", sampled_x), ("sy", sampled_y)], {}, dict(full.meta)))
    w, h = 96, 64
    seeds = {c: np.ones((h, w), np.float32) for c in "rgb"}
    inputs = EvalInputs(shader.values(), shader.uniforms(w, h), seeds=seeds)
    axes = evaluate(flags, w, h, inputs)
    x_only = axes["sx"].astype(bool) & ~axes["sy"].astype(bool)
    y_only = axes["sy"].astype(bool) & ~axes["sx"].astype(bool)
    assert x_only.sum() > 20 and y_only.sum() > 20
    got = evaluate(full, w, h, inputs)
    differs = False
    for axis, where in (("x", x_only), ("y", y_only)):
        one = axis_specialised(full, axis)
        assert len(one.instrs) < 0.8 * len(full.instrs)
        mine = evaluate(one, w, h, inputs)
        for out, _ in full.outputs:
            np.testing.assert_array_equal(mine[out][where], got[out][where], err_msg=f"{axis} {out}")
            differs |= bool(np.any(mine[out][~where] != got[out][~where]))
    assert differs   # the specialisation is not the identity
