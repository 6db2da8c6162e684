"""Issue 21, deliverable 1: every Dirac parameter's discontinuities are
sampled by default (adelta.sampling).  Shaders written for these tests
(tests/data/two_squares_depth.adsl), targets drawn by a rasteriser here;
numpy backend, small sizes, counts not timings."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from adelta.api import DEFAULT_RV_SCALE, Shader
from adelta.cli import main
from adelta.cli.progress import ProgressPrinter
from adelta.fit import fit
from adelta.sampling import initial_scales, sampled_components

ROOT = Path(__file__).resolve().parent.parent
SQUARES = str(ROOT / "tests" / "data" / "two_squares_depth.adsl")
DISK = str(ROOT / "corpus" / "disk.adsl")


def squares_target(w, h, c1=(0.42, 0.45), c2=(0.58, 0.55), front1=True, ss=4):
    """Two half-width-0.2 squares, 4x4 supersampled, top row first."""
    ys, xs = np.mgrid[0:h * ss, 0:w * ss]
    u, v = (xs + 0.5) / ss / h, (ys + 0.5) / ss / h
    in1 = np.maximum(abs(u - c1[0]), abs(v - c1[1])) < 0.2
    in2 = np.maximum(abs(u - c2[0]), abs(v - c2[1])) < 0.2
    img = np.ones((h * ss, w * ss, 3))
    a, b = np.array([0.9, 0.2, 0.1]), np.array([0.1, 0.3, 0.9])
    if front1:
        img[in2], img[in1] = b, a
    else:
        img[in1], img[in2] = a, b
    return img.reshape(h, ss, w, ss, 3).mean(axis=(1, 3))[::-1].astype(np.float32)


def test_grad_random_vars_of_a_depth_order_is_non_zero_by_default(tmp_path, capsys):
    out = tmp_path / "g.npy"
    assert main(["grad", SQUARES, "--size", "48x48", "--param", "z1", "--random-vars",
                 "--backend", "numpy", "-o", str(out)]) == 0
    assert np.abs(np.load(out)).sum() > 1.0
    # the old default (5% of the range) leaves it at exactly 0: what the automatic choice fixes
    assert main(["grad", SQUARES, "--size", "48x48", "--param", "z1", "--random-vars", "--rv-scale", "0.05",
                 "--backend", "numpy", "-o", str(out)]) == 0
    assert np.abs(np.load(out)).sum() == 0.0


def test_info_says_which_parameters_the_grid_samples(capsys):
    assert main(["info", SQUARES, "--size", "64x64", "--json"]) == 0
    rows = {r["name"]: r for r in json.loads(capsys.readouterr().out)["params"]}
    assert rows["z1"]["sampled"] is False and rows["z2"]["sampled"] is False
    assert rows["c1"]["sampled"] is True and rows["c2"]["sampled"] is True
    assert rows["col1"]["sampled"] is None
    assert main(["info", SQUARES, "--json"]) == 0   # no size: no analysis, no field
    assert "sampled" not in json.loads(capsys.readouterr().out)["params"][0]


def test_unsampled_depth_gets_a_large_scale_and_a_sampled_radius_a_small_one():
    sq = Shader.load(SQUARES)
    scales = initial_scales(sq, (48, 48), sq.values(None))
    z1, c1x = sq.layout.component("z1"), sq.layout.component("c1.x")
    assert scales[z1] >= 0.4 * 2   # past the 0.4 margin to a flip, both ways
    assert scales[c1x] == DEFAULT_RV_SCALE
    disk = Shader.load(DISK)
    found = sampled_components(disk, (48, 48), disk.values(None))
    assert all(found.values())
    ds = initial_scales(disk, (48, 48), disk.values(None))
    width = disk.range_widths()
    for i in found:
        assert ds[i] <= DEFAULT_RV_SCALE * width[i] + 1e-12
    # overrides: a global S replaces the rule, NAME=S one component
    assert initial_scales(sq, (48, 48), sq.values(None), 0.05)[z1] == 0.05
    assert initial_scales(sq, (48, 48), sq.values(None), None, (("z1", 0.3),))[z1] == 0.3


def test_fit_from_the_wrong_depth_order_puts_the_right_square_in_front(tmp_path):
    target = tmp_path / "t.npy"
    np.save(target, squares_target(32, 32))
    err = io.StringIO()
    result = fit(SQUARES, str(target), str(tmp_path / "out"), iters=150, backend="numpy",
                 progress=ProgressPrinter("fit", quiet=True, stream=err))
    best = min(result.restarts, key=lambda r: r.loss)
    sq = Shader.load(SQUARES)
    z1, z2 = sq.layout.component("z1"), sq.layout.component("z2")
    assert best.theta[z1] > best.theta[z2]
    assert best.loss < 0.2 * best.init_loss
    assert "no gradient" not in err.getvalue()


def test_fit_warns_naming_a_parameter_with_no_gradient_in_the_first_stage(tmp_path):
    target = tmp_path / "t.npy"
    np.save(target, squares_target(24, 24))
    err = io.StringIO()
    fit(SQUARES, str(target), str(tmp_path / "out"), iters=20, backend="numpy",
        progress=ProgressPrinter("fit", quiet=True, stream=err),
        rv_scale=0.05)
    assert "warning: z1 got no gradient in the first stage" in err.getvalue()
    assert "warning: z2 got no gradient" in err.getvalue()
    assert "c1.x got no gradient" not in err.getvalue()


def test_random_variable_scales_decay_to_zero_so_the_final_fit_is_noise_free():
    # paper 7.2: the scales end so small that the noise is not perceived.  The depth
    # scales start large (the grid does not sample z1 > z2); before the decay they
    # stayed about the range width to the end, biasing the colours' fit.
    from adelta.fit.optimize import FitConfig, Problem, optimise_restart
    iters = 60
    cfg = FitConfig(shader_path=SQUARES, size=(24, 24), iters=iters, backend="numpy", early_stop=False)
    problem = Problem(cfg, squares_target(24, 24))
    problem.warm_up(Shader.load(SQUARES).layout.init_vector())   # its own gradient call, once
    seen = []
    gradient = problem.gradient

    def spy(theta, scales, *args):
        seen.append(np.array(scales))
        return gradient(theta, scales, *args)

    problem.gradient = spy
    sq = Shader.load(SQUARES)
    r = optimise_restart(problem, 0, sq.layout.init_vector())
    assert r.iterations == iters == len(seen)
    z1 = sq.layout.component("z1")
    assert seen[0][z1] > 0.2                      # large at the start: the flip is reachable
    tail = seen[-iters // 5:]
    assert all(not s.any() for s in tail)   # the last fifth is fitted without noise
    ceiling = [s[z1] for s in seen]
    assert all(b <= a + 1e-12 for a, b in zip(ceiling, ceiling[1:]))   # never grows back


def test_a_fit_that_converges_under_noise_polishes_without_it():
    # "converged" with noise still on starts the noise-free polish instead of stopping:
    # a target the file's values draw exactly, so that nothing improves from the start
    from adelta.fit.optimize import FitConfig, Problem, optimise_restart, stale_window
    sq = Shader.load(SQUARES)
    iters = 1000
    cfg = FitConfig(shader_path=SQUARES, size=(16, 16), iters=iters, backend="numpy")
    problem = Problem(cfg, sq.render((16, 16)))
    problem.warm_up(sq.layout.init_vector())
    seen = []
    gradient = problem.gradient

    def spy(theta, scales, *args):
        seen.append(bool(np.any(scales)))
        return gradient(theta, scales, *args)

    problem.gradient = spy
    r = optimise_restart(problem, 0, sq.layout.init_vector())
    assert r.stopped == "converged" and r.iterations < iters // 2
    noisy = seen.index(False)   # the polish starts when the noisy fit has converged ...
    assert stale_window(iters) <= noisy < iters // 2
    assert not any(seen[noisy:])   # ... and stays noise-free
    assert len(seen) - noisy >= stale_window(iters)   # converged again, without noise


def test_plain_ad_fit_says_once_that_ad_ignores_discontinuities(tmp_path):
    """--method ad leaves every edge without a gradient by design: one line
    names the method that differentiates them, not a --rv-scale per component."""
    target = tmp_path / "t.npy"
    np.save(target, squares_target(24, 24))
    err = io.StringIO()
    fit(SQUARES, str(target), str(tmp_path / "out"), iters=10, backend="numpy",
        progress=ProgressPrinter("fit", quiet=True, stream=err),
        method="ad")
    text = err.getvalue()
    assert text.count("got no gradient") == 1
    assert "plain AD (--method ad)" in text and "--rv-scale" not in text


def test_fd_fit_warning_speaks_of_its_step_not_of_branches(tmp_path):
    target = tmp_path / "t.npy"
    np.save(target, squares_target(24, 24))
    err = io.StringIO()
    fit(SQUARES, str(target), str(tmp_path / "out"), iters=6, backend="numpy",
        progress=ProgressPrinter("fit", quiet=True, stream=err),
        method="fd", rv_scale=0.05)
    text = err.getvalue()
    assert "warning: z1 got no gradient" in text
    assert "try a larger --step" in text and "branch changed" not in text
