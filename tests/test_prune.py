"""Pruning per loop iteration: `@prunable(i)` labels each iteration, a fit
drops the rings the scene does not need, and the export guards the loop."""

import json

import numpy as np

from adelta.api import Shader
from adelta.emit.glsl import export_glsl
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
