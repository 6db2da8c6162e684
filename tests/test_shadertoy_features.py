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


def _neighbour_jump(img: np.ndarray) -> np.ndarray:
    """Per pixel, the largest channel difference to its four neighbours."""
    h, w, _ = img.shape
    p = np.pad(img, ((1, 1), (1, 1), (0, 0)), mode="edge")
    return np.max([np.abs(p[dy:dy + h, dx:dx + w] - img).max(axis=-1)
                   for dy, dx in ((0, 1), (2, 1), (1, 0), (1, 2))], axis=0)


def test_export_renders_the_same_in_gl():
    """The GL driver's transcendental functions are approximate (GLSL ES
    allows it), so a pixel right at an edge may land on the other side:
    differences are allowed at edge pixels only, as jumps no larger than
    the edge's own (measured: 24 of 2304 pixels on llvmpipe of one CPU,
    none on another), and everywhere else the images agree."""
    from adelta.runtime.gl import render_gl
    s = Shader.load(PATH)
    ref = s.render((64, 36), backend="numpy", time=0.7).astype(np.float64)
    gl = render_gl(s, (64, 36), time=0.7)
    diff = np.abs(ref - gl).max(axis=-1)
    differs = diff > 2 / 255
    assert differs.mean() < 0.03
    assert not np.any(differs & (diff > 1.5 * _neighbour_jump(ref) + 2 / 255))


def test_render_command_on_plain_shadertoy(tmp_path):
    assert main(["render", PATH, "--size", "32x18", "--backend", "numpy", "--time", "1.5",
                 "-o", str(tmp_path / "o.png")]) == 0
