"""One row order and one evaluator (issue 22, Deliver item 2).

Pictures (``Shader.render``'s images, gradient maps and seeds, fit targets,
the metric's maps) are top row first; backends work bottom row first; the
two meet only in ``adelta.runtime.backend.to_image``/``from_image``, and
every evaluation above the backends goes through the evaluator that
``Shader.evaluator`` gives (``adelta.runtime.evaluator``).
"""

from __future__ import annotations

import sys

import numpy as np
import pytest

from adelta.api import Shader
from adelta.fit.config import FitConfig
from adelta.fit.problem import Problem
from adelta.runtime import evaluator as evaluator_module
from adelta.runtime.backend import from_image, get_backend, to_image

# red in the bottom quarter of the picture (fragCoord.y grows upwards), green
# rising towards the top: nothing about it is symmetric top to bottom
BOTTOM_RED = """
param float k = 0.5 in [0.0, 1.0];
void mainImage(out vec4 c, in vec2 f) {
    float y = f.y / iResolution.y;
    c = vec4(y < 0.25 ? 1.0 : 0.0, k * y, 0.0, 1.0);
}
"""

# a disk whose centre's height decides the picture's top/bottom balance
DISK = """
param vec2 center = vec2(0.5, 0.5) in [0.0, 1.0];
param float radius = 0.2 in [0.05, 0.45];
void mainImage(out vec4 c, in vec2 f) {
    vec2 uv = f / iResolution.y;
    c = vec4(vec3(length(uv - center) < radius ? 1.0 : 0.0), 1.0);
}
"""


@pytest.mark.parametrize("backend, fp64", [("numpy", False), ("numpy", True), ("opencl", False),
                                           ("opencl", True), ("gl", False)])
def test_render_top_row_is_top_of_picture(backend, fp64):
    img = np.asarray(Shader.from_source(BOTTOM_RED).render((8, 12), backend=backend, fp64=fp64))
    assert img.shape == (12, 8, 3)
    assert np.all(img[-3:, :, 0] == 1.0) and np.all(img[:9, :, 0] == 0.0)   # red: the bottom quarter
    assert img[0, 0, 1] > img[-1, 0, 1]                                      # green grows upwards


def test_opencl_render_is_a_view_of_the_kernel_planes():
    """The flip and interleave cost no copy on the render hot path."""
    img = Shader.from_source(BOTTOM_RED).render((16, 8), backend="opencl")
    assert img.dtype == np.float32 and img.base is not None and not img.flags.owndata
    assert img.strides[0] < 0   # the rows of the bottom-first planes, read backwards


@pytest.mark.parametrize("method", ["adelta", "ad", "fd"])
def test_grad_maps_and_seeds_are_top_row_first(method):
    s = Shader.from_source(BOTTOM_RED)
    w, h = 6, 10
    g = s.grad((w, h), "k", method=method)      # d(R+G+B)/dk = y, largest at the top
    assert g[0, 0] > g[-1, 0] > 0
    seeds = {c: np.zeros((h, w)) for c in "rgb"}
    seeds["g"][0] = 1.0                          # the top row only
    top = s.grad((w, h), "k", method=method, seeds=seeds)
    assert np.all(top[1:] == 0) and np.allclose(top[0], g[0], rtol=1e-3)


def test_row_order_pair_round_trips():
    rng = np.random.default_rng(0)
    picture = rng.standard_normal((5, 4, 3))
    planes = from_image(picture, dtype=np.float64)
    assert np.array_equal(planes[0][0], picture[-1, :, 0])   # a plane's row 0 is the picture's bottom
    assert np.array_equal(to_image(planes), picture)
    assert np.array_equal(to_image(from_image(picture[:, :, 1], dtype=np.float64)), picture[:, :, 1])


def _asymmetric_target(size):
    s = Shader.from_source(DISK)
    truth = {"center": [0.45, 0.7], "radius": 0.18}
    return s, truth, np.asarray(s.render(size, truth), dtype=np.float64)


def test_fit_target_orientation_agrees_with_render(tmp_path):
    size = (24, 24)
    path = tmp_path / "disk.adsl"
    path.write_text(DISK)
    s, truth, target = _asymmetric_target(size)
    cfg = FitConfig(shader_path=str(path), size=size, backend="numpy", random_vars=False, loss="l2")
    theta = s.values(truth)
    assert Problem(cfg, target).l2.value(Problem(cfg, target).render(theta)) < 1e-12
    flipped = Problem(cfg, target[::-1].copy())
    assert flipped.l2.value(flipped.render(theta)) > 1e-2
    # the seeds reach the pixels they belong to: below the target's disk the
    # gradient pulls the centre up, as the loss's own difference does
    problem = Problem(cfg, target)
    low = s.values({"center": [0.45, 0.55], "radius": 0.18})
    g = problem.gradient(low, np.zeros(s.layout.size), 0, 0, 0, np.random.default_rng(0), (0, 0))
    j = list(problem.free).index(s.layout.component("center.y"))
    up = low.copy()
    up[s.layout.component("center.y")] += 0.02
    assert g[j] < 0 and problem.l2.value(problem.render(up)) < problem.l2.value(problem.render(low))


@pytest.fixture
def backend_callers(monkeypatch):
    """The modules that call a backend's ``evaluate``, per call."""
    callers: list[str] = []
    for name in ("numpy", "opencl"):
        backend = get_backend(name)
        original = type(backend).evaluate

        def spy(self, *args, _original=original, **kw):
            callers.append(sys._getframe(1).f_globals.get("__name__"))
            return _original(self, *args, **kw)

        monkeypatch.setattr(type(backend), "evaluate", spy)
    return callers


def test_problem_evaluates_through_the_evaluator(tmp_path, backend_callers):
    size = (16, 16)
    path = tmp_path / "disk.adsl"
    path.write_text(DISK)
    s, truth, target = _asymmetric_target(size)
    for method, noisy in (("adelta", True), ("adelta", False), ("fd", False)):
        problem = Problem(FitConfig(shader_path=str(path), size=size, backend="numpy", random_vars=noisy,
                                    method=method), target)
        theta = s.layout.init_vector()
        scales = problem.initial_scales(theta)   # adelta.sampling's measures
        problem.render(theta)
        problem.render(theta, scales, 1, 2)
        problem.gradient(theta, scales, 0, 0, 0, np.random.default_rng(0), (0, 0))
    assert backend_callers and set(backend_callers) == {evaluator_module.__name__}


def test_metric_and_shader_evaluate_through_the_evaluator(backend_callers):
    from adelta.evaluate.metric import gradient_error
    from adelta.evaluate.reference import supersampled_difference
    s = Shader.from_source(DISK)
    for method in ("adelta", "ad", "fd", "spsa"):
        gradient_error(s, (12, 12), method=method, samples_rhs=2, samples_lhs=2, backend="opencl")
    s.render((8, 8), backend="opencl")
    s.grad((8, 8), "radius")
    s.grad((8, 8), "radius", random_vars=True)
    s.grad((8, 8), "radius", method="fd")
    supersampled_difference(s, "radius", (4, 4), k=2, jitter=2, backend="numpy")
    assert backend_callers and set(backend_callers) == {evaluator_module.__name__}
