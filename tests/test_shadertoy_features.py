"""A plain Shadertoy shader using every construct of the spec's list of
what real Shadertoy code uses: compiles, renders the same on the numpy
and OpenCL backends, and its GLSL export renders the same in moderngl."""

import numpy as np

from adelta.api import Shader
from adelta.cli import main

PATH = "tests/data/shadertoy_features.glsl"


def test_compiles_and_backends_agree():
    s = Shader.load(PATH)
    assert s.params == []
    ref = s.render((64, 36), backend="numpy", time=0.7)
    cl = s.render((64, 36), backend="opencl", time=0.7)
    assert np.all(np.isfinite(ref))
    assert (np.abs(ref - cl).max(axis=-1) > 2 / 255).mean() < 0.01


def test_export_renders_the_same_in_gl():
    from adelta.runtime.gl import render_gl
    s = Shader.load(PATH)
    ref = s.render((64, 36), backend="numpy", time=0.7)
    gl = render_gl(s, (64, 36), time=0.7)
    assert (np.abs(ref - gl).max(axis=-1) > 2 / 255).mean() < 0.01


def test_render_command_on_plain_shadertoy(tmp_path):
    assert main(["render", PATH, "--size", "32x18", "--backend", "numpy", "--time", "1.5",
                 "-o", str(tmp_path / "o.png")]) == 0
