"""The ray-marching primitive (paper appendix D): forward against analytic
ray casting, silhouette gradients against supersampled renders and against
the analytic scene's Aδ gradients, the GLSL export, random variables."""

import numpy as np
import pytest

from adelta.api import Shader
from adelta.evaluate.reference import box3, supersampled_difference

MARCH = "corpus/raymarch/sphere_march.adsl"
CAST = "corpus/raymarch/sphere_cast.adsl"
FLAT_MARCH = open(MARCH).read().replace(
    "if (h.hit) col = albedo * (0.2 + 0.8 * max(dot(h.normal, light), 0.0));", "if (h.hit) col = albedo;")
S = (64, 64)


def test_forward_matches_analytic_ray_casting():
    m, c = Shader.load(MARCH), Shader.load(CAST)
    a, r = m.render(S, backend="numpy"), c.render(S, backend="numpy")
    differ = np.abs(a - r).max(axis=-1) > 2 / 255
    assert differ.mean() < 0.005
    assert m.program.meta["raymarch_params"] == [0, 1, 2, 3]  # center and radius


def _supersampled_derivative(shader, comp, k=6, h=1e-2):
    base = shader.layout.init_vector()
    i = shader.layout.component(comp)
    e = np.zeros_like(base)
    e[i] = h

    def total(v):
        return shader.render((S[0] * k, S[1] * k), v, backend="opencl").astype(np.float64).sum() / (k * k)
    return (total(base + e) - total(base - e)) / (2 * h)


@pytest.mark.parametrize("comp", ["radius", "center.z", "center.x"])
def test_silhouette_gradient_theorem(comp):
    """Flat shading: the gradient is all silhouette (D.1)."""
    m = Shader.from_source(FLAT_MARCH, "flat.adsl")
    g = m.grad(S, comp, backend="opencl").astype(np.float64)
    want = _supersampled_derivative(m, comp)
    scale = max(abs(want), 0.5 * np.abs(g).sum())
    assert abs(g.sum() - want) <= 0.06 * scale, (comp, g.sum(), want)
    assert np.all(m.grad(S, comp, backend="opencl", method="ad") == 0)


@pytest.mark.parametrize("comp", ["radius", "center.z"])
def test_shaded_gradient_matches_analytic_scene(comp):
    """Silhouette plus shading through the automatic normal: the marched
    scene's gradient equals the analytic ray-cast scene's, and both match a
    supersampled render."""
    m, c = Shader.load(MARCH), Shader.load(CAST)
    size = (96, 96)
    gm = m.grad(size, comp, backend="opencl").astype(np.float64)
    gc = c.grad(size, comp, backend="opencl").astype(np.float64)
    assert abs(gm.sum() - gc.sum()) <= 0.1 * np.abs(gc).sum()
    assert np.corrcoef(gm.ravel(), gc.ravel())[0, 1] > 0.8
    global S
    saved, S = S, size
    try:
        want = _supersampled_derivative(c, comp)
    finally:
        S = saved
    assert abs(gm.sum() - want) <= 0.15 * max(abs(want), 0.5 * np.abs(gm).sum())


def test_opencl_matches_numpy():
    m = Shader.load(MARCH)
    np.testing.assert_allclose(m.render(S, backend="opencl"), m.render(S, backend="numpy"), atol=1e-5)
    g_cl = m.grad(S, "radius", backend="opencl")
    g_np = m.grad(S, "radius", backend="numpy")
    assert abs(g_cl.sum() - g_np.sum()) <= 1e-3 * np.abs(g_np).sum()


def test_random_variables_skip_marched_parameters():
    m = Shader.load(MARCH)
    rv = m.forward_program(random_vars=True)
    assert rv.meta.get("random_vars") == []
    assert np.all(m.default_scales() == 0)


def test_a_fit_of_a_shader_whose_dirac_parameters_are_all_marched_has_no_random_variables():
    """The fit neither builds the noisy programs nor differentiates scales
    that no program reads (they were counted as random-variable parameters:
    24 dead scale gradients on the SIGGRAPH logo)."""
    from adelta.fit.optimize import FitConfig, Problem
    m = Shader.load(MARCH)
    assert m.dirac_components and m.random_variable_components == []
    problem = Problem(FitConfig(shader_path=MARCH, size=(16, 16), backend="numpy"), m.render((16, 16)))
    assert not problem.random_vars and problem.rv.size == 0
    assert not any(name.startswith("scale") for name in problem.grad_names)
    assert problem.noisy_forward is problem.forward


def test_glsl_export_is_an_ordinary_loop_and_renders_the_same():
    from adelta.translate.glsl_export import export_glsl
    from adelta.runtime.gl import render_gl
    m = Shader.load(MARCH)
    text = export_glsl(m)
    code = "\n".join(line.split("//")[0] for line in text.splitlines())
    assert "raymarch(" not in code and "for (int i = 0; i < 64; i++)" in code
    a = render_gl(m, S)
    differ = np.abs(a - m.render(S, backend="numpy")).max(axis=-1) > 2 / 255
    assert differ.mean() < 0.005


def test_several_marches_and_bad_calls():
    src = """
    param float r = 0.5 in [0.1, 1.0];
    float ball(vec3 p) { return length(p - vec3(0.0, 0.0, 3.0)) - r; }
    float plane(vec3 p) { return p.y + 1.0; }
    void mainImage(out vec4 o, in vec2 f) {
        vec3 rd = normalize(vec3((f - 0.5 * iResolution.xy) / iResolution.y, 1.0));
        RaymarchHit a = raymarch(ball, vec3(0.0), rd, 32);
        RaymarchHit b = raymarch(plane, vec3(0.0), rd, 32, 20.0);
        o = vec4(a.hit ? 1.0 : 0.0, b.hit ? 1.0 : 0.0, a.normal.z, 1.0);
    }"""
    s = Shader.from_source(src, "two.adsl")
    img = s.render((16, 16), backend="numpy")
    assert img[..., 0].max() == 1.0 and img[-1, :, 1].min() == 1.0
    from adelta.diagnostics import AdeltaError
    with pytest.raises(AdeltaError, match="must be a function 'float plane"):
        Shader.from_source(src.replace("float plane(vec3 p)", "float plane(vec2 p)").replace("p.y + 1.0", "p.y"), "bad.adsl")


BOX_FLAT = open("corpus/raymarch/box_march.adsl").read().replace(
    "if (h.hit) col = albedo * (0.4 + 0.6 * abs(h.normal.x));", "if (h.hit) col = albedo;")


@pytest.mark.parametrize("comp", ["size.x", "size.y", "size.z", "center.z"])
def test_crease_silhouette_of_a_box(comp):
    """A box's silhouette is made of creases (two faces meeting, appendix
    D.2): the hit flag's pairwise rule gives the size and depth derivatives
    of a supersampled render within 30% (measured: 0.75-1.21x; before the
    pairwise rule size.z and center.z were 0.53x and 0.33x)."""
    global S
    m = Shader.from_source(BOX_FLAT, "box_flat.adsl")
    size = (96, 96)
    g = m.grad(size, comp, backend="opencl").astype(np.float64)
    saved, S = S, size
    try:
        want = _supersampled_derivative(m, comp, k=10)
    finally:
        S = saved
    assert np.sign(g.sum()) == np.sign(want)
    assert abs(g.sum() - want) <= 0.3 * abs(want), (comp, g.sum(), want)


@pytest.mark.parametrize("comp", ["yaw", "center.x", "size.x"])
def test_interior_crease_of_a_shaded_box(comp):
    """Two visible faces of a box meet at an interior crease, where the
    shading (through the automatic normal) jumps (appendix D.2, D.3): the
    gradient map correlates with an 8x8-supersampled central difference,
    and away from the silhouette (the crease and the faces) its sum matches
    (measured: corr 0.94-0.98, interior sums 0.76-0.98x; without crease
    terms yaw's correlation was 0.66)."""
    s = Shader.from_source(open("corpus/raymarch/box_march.adsl").read(), "box_march.adsl")
    size = (96, 96)
    fd = supersampled_difference(s, comp, size, k=8, h=0.04)
    g = s.grad(size, comp, backend="opencl").astype(np.float64)
    background = s.render(size, s.layout.init_vector(), backend="opencl")[..., 0] == 1.0
    padded = np.pad(background, 1, constant_values=True)
    interior = ~np.any([padded[i:i + size[1], j:j + size[0]] for i in range(3) for j in range(3)], axis=0)
    corr = np.corrcoef(box3(fd).ravel(), box3(g).ravel())[0, 1]
    assert corr > 0.9, (comp, corr)
    assert abs(g[interior].sum() - fd[interior].sum()) <= 0.3 * abs(fd[interior].sum()), \
        (comp, g[interior].sum(), fd[interior].sum())


# A held-out shape (not in the corpus): a tilted torus under a perspective
# camera, flat shaded, so that the gradient is all silhouette.
TORUS = """
param vec3 center = vec3(0.1, -0.05, 4.0) in [-2.0, 6.0];
param vec2 radii = vec2(0.9, 0.3) in [0.05, 1.5];
param float tilt = 0.6 in [-1.5, 1.5];
param vec3 albedo = vec3(0.8, 0.4, 0.2) in [0.0, 1.0];

float sdTorus(vec3 p) {
    vec3 q = p - center;
    float c = cos(tilt), s = sin(tilt);
    q.yz = mat2(c, s, -s, c) * q.yz;
    vec2 t = vec2(length(q.xz) - radii.x, q.y);
    return length(t) - radii.y;
}

void mainImage(out vec4 fragColor, in vec2 fragCoord) {
    vec2 uv = (fragCoord - 0.5 * iResolution.xy) / iResolution.y;
    vec3 rd = normalize(vec3(uv, 1.5));
    RaymarchHit h = raymarch(sdTorus, vec3(0.0), rd, 96);
    vec3 col = vec3(1.0);
    if (h.hit) col = albedo;
    fragColor = vec4(col, 1.0);
}
"""


@pytest.mark.parametrize("comp", ["radii.x", "radii.y", "center.x", "center.z", "tilt"])
def test_held_out_torus_silhouette_against_supersampled_renders(comp):
    """The paired silhouette rule on a shape the rules were not tuned on:
    the gradient map correlates with a 4x4-supersampled central difference
    (3x3 box-blurred, both) and, where the total is not a cancellation of
    opposite edges, matches its sum (measured: corr 0.96-0.98, sums
    0.96-1.01x; center.x 0.86x)."""
    s = Shader.from_source(TORUS, "torus.adsl")
    size = (96, 96)
    fd = supersampled_difference(s, comp, size, k=4, h=1e-2)
    g = s.grad(size, comp, backend="opencl").astype(np.float64)
    corr = np.corrcoef(box3(fd).ravel(), box3(g).ravel())[0, 1]
    assert corr > 0.9, (comp, corr)
    if comp != "center.x":
        assert abs(g.sum() - fd.sum()) <= 0.1 * abs(fd.sum()), (comp, g.sum(), fd.sum())


def test_normal_components_live_together():
    """The crease gate reads the whole shading normal: a shader that uses
    one component keeps the other two (dead-code elimination keeps a tagged
    vector's components together)."""
    s = Shader.from_source(open("corpus/raymarch/box_march.adsl").read(), "box_march.adsl")
    tags = [ins.attr[1] for ins in s.forward_program(False).instrs
            if isinstance(ins.attr, tuple) and len(ins.attr) == 2 and ins.attr[0] == "tag"
            and isinstance(ins.attr[1], tuple) and len(ins.attr[1]) == 3 and ins.attr[1][1] == "n"]
    assert sorted(t[2] for t in tags) == [0, 1, 2]


RAYMARCHED = sorted(str(p) for p in __import__("pathlib").Path("corpus/raymarch").glob("*.adsl")
                    if "raymarch(" in p.read_text())  # not sphere_cast.adsl: analytic ray casting


@pytest.mark.parametrize("path", RAYMARCHED)
def test_grad_command_with_random_variables_on_each_ray_marched_shader(path, tmp_path):
    """`adelta grad --random-vars` on every ray-marched corpus shader (issue
    20 item 1: a fixed camera's ray origin is a constant, whose tags the
    random-variable rewrite folded away, and the gradient transform found
    no ray origin).  Their Dirac parameters all move the march, so none
    takes a random variable (D.4): the map is the noise-free one."""
    from adelta.cli import main
    s = Shader.load(path)
    comp = s.layout.component_names[s.dirac_components[0]]
    out = tmp_path / "g.npy"
    assert main(["grad", path, "--size", "16x16", "--param", comp, "--random-vars", "--backend", "numpy",
                 "-o", str(out)]) == 0
    g = np.load(out)
    assert np.isfinite(g).all() and np.any(g != 0)
    np.testing.assert_array_equal(g, s.grad((16, 16), comp, backend="numpy"))


# sphere_march with a noisy parameter the march does not read: a disc in the
# background, whose radius takes a random variable
SPOT_MARCH = open(MARCH).read().replace(
    "param vec3  back", "param float spot = 0.25 in [0.05, 0.6];\nparam vec3  back").replace(
    "vec3 col = back;", "vec3 col = length(uv - vec2(0.3, 0.2)) < spot ? vec3(0.9) : back;")


def test_random_variable_gradient_of_a_ray_marched_shader():
    """With a random variable on the background disc's radius, the mean over
    noise draws of the image's total gradient matches the central
    difference of the noisy render with the same draws (measured:
    3985 +- 100 against 4151 +- 260 over 32 draws); the marched radius,
    which takes no random variable, keeps its noise-free gradient where the
    scale is small."""
    from adelta.api import get_backend
    from adelta.runtime.backend import EvalInputs
    s = Shader.from_source(SPOT_MARCH, "spot_march.adsl")
    spot, radius = s.layout.component("spot"), s.layout.component("radius")
    assert s.program.meta["raymarch_params"] == [0, 1, 2, 3] and spot in s.dirac_components
    size, be, base = (48, 48), get_backend("opencl"), s.layout.init_vector()
    noisy = s.forward_program(True)
    scales = s.default_scales(0.05)
    assert scales[spot] > 0 and scales[radius] == 0

    def total(v, seed):
        out = be.evaluate(noisy, *size, EvalInputs(v, s.uniforms(*size), scales=scales, seed=seed, iteration=0),
                          dtype=np.float64)
        return sum(out[c].sum() for c in "rgb")

    h = 2e-3
    e = np.zeros_like(base)
    e[spot] = h
    draws = range(32)
    ours = [s.grad(size, "spot", backend="opencl", random_vars=True, seed=k).astype(np.float64).sum() for k in draws]
    fd = [(total(base + e, k) - total(base - e, k)) / (2 * h) for k in draws]
    err = 3 * np.hypot(np.std(ours), np.std(fd)) / np.sqrt(len(draws))
    assert abs(np.mean(ours) - np.mean(fd)) <= err + 0.05 * abs(np.mean(fd)), (np.mean(ours), np.mean(fd), err)
    small = s.grad(size, "radius", backend="opencl", random_vars=True, rv_scale=1e-4)
    np.testing.assert_allclose(small.sum(), s.grad(size, "radius", backend="opencl").sum(), rtol=1e-3)


def test_rewritten_programs_keep_every_ray_march_tag():
    """The cause of issue 20 item 1: re-emitting a program (the
    random-variable rewrite, ``passes.rebuild``) folded a tag of a constant
    (the fixed camera's ray origin) into the constant itself."""
    from adelta.ir.passes import rebuild

    def tags(program):
        return sorted(ins.attr[1] for ins in program.instrs
                      if isinstance(ins.attr, tuple) and len(ins.attr) == 2 and ins.attr[0] == "tag")
    s = Shader.load(MARCH)
    assert tags(rebuild(s.program)) == tags(s.forward_program(True)) == tags(s.program)
    assert sum(t[1] == "ro" for t in tags(s.program)) == 3
