"""The TensorFlow-logo scenes (paper section 8.2): 4 boxes ray-marched
(corpus/raymarch/tf_logo_march.adsl) and ray-cast (corpus/tf_logo_cast.adsl),
and the SIGGRAPH-logo ray-marched shader (more in tests/test_siggraph_logo.py)."""

import numpy as np
import pytest

from adelta.api import Shader

MARCH = "corpus/raymarch/tf_logo_march.adsl"
CAST = "corpus/tf_logo_cast.adsl"
SIGGRAPH = "corpus/raymarch/siggraph_logo.adsl"
TOL = 2 / 255


def _differ(a, b):
    """Fraction of pixels whose largest channel difference exceeds 2/255."""
    return (np.abs(a.astype(np.float64) - b.astype(np.float64)).max(axis=-1) > TOL).mean()


@pytest.fixture(scope="module")
def shaders():
    return {MARCH: Shader.load(MARCH), CAST: Shader.load(CAST)}


@pytest.mark.parametrize("path", [MARCH, CAST])
def test_numpy_and_opencl_agree(shaders, path):
    s = shaders[path]
    a = s.render((64, 64), backend="numpy")
    b = s.render((64, 64), backend="opencl")
    assert np.all(np.isfinite(a)) and np.all(np.isfinite(b))
    assert _differ(a, b) <= 0.01
    # the logo is there: white background and some coloured pixels
    assert 0.2 < (a.min(axis=-1) < 0.9).mean() < 0.8


def test_marched_and_cast_scenes_agree(shaders):
    a = shaders[MARCH].render((96, 96), backend="opencl")
    b = shaders[CAST].render((96, 96), backend="opencl")
    assert _differ(a, b) <= 0.02


def _supersampled_derivative(shader, comp, size, k=4, h=2e-2):
    """Central difference of the box-downsampled total of a render at k x size."""
    base = shader.layout.init_vector()
    e = np.zeros_like(base)
    e[shader.layout.component(comp)] = h

    def total(v):
        img = shader.render((size[0] * k, size[1] * k), v, backend="opencl").astype(np.float64)
        img = img.reshape(size[1], k, size[0], k, -1).mean(axis=(1, 3))
        return img.sum()
    return (total(base + e) - total(base - e)) / (2 * h)


@pytest.mark.parametrize("path", [CAST, MARCH])
def test_box_size_gradient_sign(shaders, path):
    """Lengthening the F's top bar (s1.x) covers white background with
    orange: the total gradient is negative, as a supersampled finite
    difference says."""
    s, size, comp = shaders[path], (64, 64), "s1.x"
    g = s.grad(size, comp, backend="opencl").astype(np.float64)
    assert np.all(np.isfinite(g))
    want = _supersampled_derivative(s, comp, size)
    assert want < 0
    assert np.sign(g.sum()) == np.sign(want), (g.sum(), want)


def test_siggraph_logo_renders_finite():
    s = Shader.load(SIGGRAPH)
    img = s.render((64, 64), backend="opencl")
    assert np.all(np.isfinite(img))
    hit = img.min(axis=-1) < 0.95
    assert 0.1 < hit.mean() < 0.9
