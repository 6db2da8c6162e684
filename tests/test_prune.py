"""Pruning per loop iteration: `@prunable(i)` labels each iteration, a fit
drops the rings the scene does not need, and the export guards the loop."""

import json

import numpy as np

from adelta.api import Shader
from adelta.translate.glsl_export import export_glsl
from adelta.runtime.gl import render_gl

PATH = "corpus/olympic_rings10.adsl"


def test_labels_are_per_iteration():
    s = Shader.load(PATH)
    assert [label for label, _ in s.prunable] == [f"i={k}" for k in range(10)]


def test_export_guards_pruned_iterations_and_renders_the_pruned_scene():
    pruned = {f"i={k}" for k in (5, 6, 7, 8, 9)}
    s = Shader.load(PATH)
    text = export_glsl(s, pruned=pruned)
    assert "if (i != 5 && i != 6 && i != 7 && i != 8 && i != 9) {" in text
    small = Shader.load(PATH, pruned=pruned)
    ref = small.render((96, 48), backend="numpy")
    np.testing.assert_allclose(ref, s.render((96, 48), backend="numpy"))  # spare rings were invisible
    gl = render_gl(text, (96, 48))
    assert (np.abs(gl - ref).max(axis=-1) > 2 / 255).mean() < 0.005


def test_fit_prunes_the_invisible_rings(tmp_path):
    from adelta.cli import main
    out = tmp_path / "fit"
    code = main(["fit", PATH, "targets/olympic_rings.png", "--size", "96x48", "--iters", "10",
                 "--backend", "numpy", "--quiet", "-o", str(out)])
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["pruned"]) >= {f"i={k}" for k in (5, 6, 7, 8, 9)}
    glsl = (out / "fitted.glsl").read_text()
    assert "if (i != 5" in glsl


def test_pruned_export_keeps_the_arrays_whole_as_the_header_says(tmp_path):
    """The header of olympic_rings10.adsl: the dropped rings' array entries
    stay declared (arrays ten long); render.png is the pruned shader's."""
    from adelta.cli import main
    from adelta.io.images import read_image
    header = open(PATH).read().split("param ")[0]
    assert "stay ten long" in header
    out = tmp_path / "fit"
    assert main(["fit", PATH, "targets/olympic_rings.png", "--size", "96x48", "--iters", "5",
                 "--backend", "numpy", "--quiet", "-o", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    glsl = (out / "fitted.glsl").read_text()
    for decl in ("vec2 ring_center[10]", "float ring_radius[10]", "vec3 ring_color[10]"):
        assert f"const {decl}" in glsl
    params = json.loads((out / "params.json").read_text())
    pruned = Shader.load(PATH, pruned=frozenset(summary["pruned"]))
    final = pruned.render((96, 48), params, backend="numpy")
    assert np.abs(read_image(out / "render.png") - np.clip(final, 0, 1)).max() <= 0.5 / 255 + 1e-6


SPARE = """
param vec2 center = vec2(0.4, 0.45) in [0.0, 1.0];
param float radius = 0.2 in [0.05, 0.5];
param vec2 spare = vec2(0.8, 0.8) in [0.0, 1.0];
void mainImage(out vec4 fragColor, in vec2 fragCoord) {
    vec2 uv = fragCoord / iResolution.y;
    vec3 col = vec3(1.0);
    @prunable(main_disk) {
        if (length(uv - center) < radius) col = vec3(0.2, 0.4, 0.8);
    }
    @prunable(spare_disk) {
        if (length(uv - spare) < 0.12) col = vec3(0.2, 0.4, 0.8);
    }
    fragColor = vec4(col, 1.0);
}
"""


def _disc_target(n, c=(0.5, 0.5), r=0.25, ss=4):
    ys, xs = np.mgrid[0:n * ss, 0:n * ss]
    u, v = (xs + 0.5) / ss / n, 1.0 - (ys + 0.5) / ss / n
    img = np.ones((n * ss, n * ss, 3))
    img[np.hypot(u - c[0], v - c[1]) < r] = (0.2, 0.4, 0.8)
    return img.reshape(n, ss, n, ss, 3).mean(axis=(1, 3)).astype(np.float32)


def test_a_spare_block_leaves_the_fit_during_it_not_only_after(tmp_path):
    # issue 21, deliverable 2: a visible spare disc where the target has none is dropped
    # between cycles of stages, and the later stages fit the pruned shader
    from adelta.fit import fit
    from adelta.fit.optimize import FitConfig, Problem, optimise_restart
    path = tmp_path / "spare.adsl"
    path.write_text(SPARE)
    target = _disc_target(32)
    iters = 160   # two cycles of 9 stages of about 9 iterations: a check after the first
    problem = Problem(FitConfig(shader_path=str(path), size=(32, 32), iters=iters, backend="numpy",
                                early_stop=False), target)
    fitted_with = []
    gradient = problem.gradient

    def spy(*args):
        fitted_with.append(problem.pruned)
        return gradient(*args)

    problem.gradient = spy
    r = optimise_restart(problem, 0, Shader.load(str(path)).layout.init_vector())
    assert r.pruned == ("spare_disk",)
    assert fitted_with[0] == frozenset() and fitted_with[-1] == frozenset({"spare_disk"})
    assert 0 < fitted_with.count(frozenset({"spare_disk"})) < iters
    full = Shader.load(str(path))
    from adelta.fit.loss import l2
    assert r.loss < l2(full.render((32, 32), r.theta), target)   # its loss is the pruned shader's
    # the log holds the point pruning made (the best may be that point): loss.csv and
    # convergence.png reach the restart's best
    assert r.log_loss.min() == r.loss
    dropped = int(np.nonzero(np.diff(r.log_iteration) == 0)[0][0]) + 1   # the pruned point's row
    assert 0 < r.log_iteration[dropped] < iters
    res = fit(str(path), target, tmp_path / "out", iters=iters, backend="numpy")
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["pruned_during_fit"] == ["spare_disk"] and res.pruned == ["spare_disk"]
    assert summary["loss"] == res.loss <= summary["unpruned_loss"]


def test_pruning_during_a_fit_drops_the_spare_rings_first_and_keeps_the_fitted_ones():
    # the spare rings, drawn where the target has none, go; the six fitted ones stay
    from adelta.fit.optimize import FitConfig, Problem
    path = "corpus/celtic_knot.adsl"
    s = Shader.load(path)
    six = frozenset(f"i={k}" for k in range(6, 10))
    truth = s.layout.init_vector()
    target = Shader.load(path, pruned=six).render((96, 96), truth)
    vec = truth.copy()
    for i in range(6, 10):   # the spare rings drawn where the target has none
        vec[s.layout.component(f"ring_center[{i}].y")] = 0.5
    problem = Problem(FitConfig(shader_path=path, size=(96, 96), backend="numpy"), target)
    assert sorted(problem.prune(vec)) == sorted(six)
    assert problem.prune(vec) == []


def test_a_switchable_shader_drops_a_block_by_its_uniform_as_pruning_does():
    from adelta.runtime.backend import EvalInputs
    from adelta.sema.lower import PRUNED_UNIFORM
    from adelta.api import get_backend
    s = Shader.load(PATH, switchable=True)
    vec = s.layout.init_vector()
    vec[s.layout.component("ring_center[5].y")] = 0.5   # a spare ring moved into the picture
    u = s.uniforms(96, 48)
    for labels in (frozenset(), frozenset({"i=5"}), frozenset({"i=0", "i=5"})):
        flags = dict(u, **{PRUNED_UNIFORM + x: 1.0 for x in labels})
        out = get_backend("numpy").evaluate(s.program, 96, 48, EvalInputs(params=vec, uniforms=flags))
        img = np.stack([out[c] for c in "rgb"], axis=-1)[::-1]
        ref = Shader.load(PATH, pruned=labels).render((96, 48), vec, backend="numpy")
        np.testing.assert_allclose(img, ref, atol=1e-6)
    assert not np.allclose(Shader.load(PATH).render((96, 48), vec, backend="numpy"),
                           Shader.load(PATH, pruned={"i=5"}).render((96, 48), vec, backend="numpy"))
