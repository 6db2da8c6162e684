"""Tests for adelta.fit: the losses and their adjoints, Adam, the schedule,
restarts, pruning, the outputs of ``adelta fit`` and its command line.

Everything runs on the numpy backend at small sizes (16..64 pixels) so the
whole file stays well under a minute on a loaded two-core machine.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from adelta.api import Shader
from adelta.cli import main
from adelta.diagnostics import AdeltaError
from adelta.fit import FitResult, fit
from adelta.cli.progress import ProgressPrinter
from adelta.fit.command import OUTPUT_FILES, freeze_components
from adelta.translate.fitted import fitted_source
from adelta.fit.loss import L2Loss, PyramidLoss, blur_matrix, gaussian_taps, l2, make_loss
from adelta.fit.optimize import Adam, NonFiniteError, stage_schedule
from adelta.fit.prune import prune_blocks
from adelta.fit.restarts import initial_vectors
from adelta.io.images import read_image
from adelta.io.paramfile import load_params

ROOT = Path(__file__).resolve().parent.parent
DISK = str(ROOT / "corpus" / "disk.adsl")
RINGS = str(ROOT / "corpus" / "olympic_rings.adsl")
TRUE_DISK = json.loads((ROOT / "targets" / "disk.params.json").read_text())
POOR_START = {"center": [0.45, 0.55], "radius": 0.12}


@pytest.fixture(scope="module")
def disk():
    return Shader.load(DISK)


def disk_target(shader, size=(64, 64)):
    return shader.render(size, TRUE_DISK, backend="numpy")


# ------------------------------------------------------------------ losses

def test_l2_loss_is_the_spec_l2_with_its_gradient():
    rng = np.random.default_rng(1)
    t, r, v = rng.random((7, 5, 3)), rng.random((7, 5, 3)), rng.standard_normal((7, 5, 3))
    loss = L2Loss(t)
    value, grad = loss.value_and_grad(r)
    assert value == pytest.approx(np.mean((r - t) ** 2), rel=1e-12)
    assert value == pytest.approx(l2(r, t), rel=1e-12)
    h = 1e-6
    fd = (loss.value(r + h * v) - loss.value(r - h * v)) / (2 * h)
    assert np.sum(grad * v) == pytest.approx(fd, rel=1e-6)


@pytest.mark.parametrize("shape", [(64, 64), (37, 23), (33, 64), (5, 3), (1, 1), (17, 100)])
def test_pyramid_adjoint_dot_product_and_finite_differences(shape):
    rng = np.random.default_rng(sum(shape))
    h, w = shape
    loss = PyramidLoss(rng.random((h, w, 3)))
    x = rng.random((h, w, 3))
    v = rng.standard_normal((h, w, 3))
    for stage in range(loss.n_stages):
        # <A v, g> = <v, A^T g> for the linear pyramid operator A.
        av = loss.terms(v, stage)
        gs = [rng.standard_normal(a.shape) for a in av]
        lhs = sum(float(np.sum(a * g)) for a, g in zip(av, gs))
        rhs = float(np.sum(v * loss.terms_adjoint(gs)))
        assert rhs == pytest.approx(lhs, rel=1e-10, abs=1e-12)
        # and the loss's gradient against central differences
        value, grad = loss.value_and_grad(x, stage)
        assert value == pytest.approx(loss.value(x, stage), rel=1e-12)
        eps = 1e-6
        fd = (loss.value(x + eps * v, stage) - loss.value(x - eps * v, stage)) / (2 * eps)
        assert float(np.sum(grad * v)) == pytest.approx(fd, rel=1e-6, abs=1e-10)


def test_pyramid_structure():
    rng = np.random.default_rng(2)
    t = rng.random((64, 48, 3))
    loss = PyramidLoss(t)
    assert loss.n_stages == 9
    assert loss.level_shapes == [(64, 48, 3), (32, 24, 3), (16, 12, 3), (8, 6, 3), (4, 3, 3)]
    assert [len(loss.terms(t, s)) for s in range(9)] == list(range(1, 10))
    # stage 0 is the coarsest level blurred at sigma 5; the last term full resolution
    assert loss.term_name(0) == "level 4 blurred sigma 5"
    assert loss.term_name(8) == "level 0"
    assert np.array_equal(loss.terms(t)[8], t)
    # kernels: 2*ceil(sigma)+1 taps, normalised; rows of the blur sum to 1 (edges too)
    assert [len(gaussian_taps(s)) for s in (5, 2, 1, 0.5)] == [11, 5, 3, 3]
    assert gaussian_taps(2).sum() == pytest.approx(1.0)
    assert np.allclose(blur_matrix(4, 5.0).sum(axis=1), 1.0)
    # a constant image stays constant through the blurs; equal images: zero loss
    const = np.full((64, 48, 3), 0.3)
    assert all(np.allclose(term, 0.3) for term in loss.terms(const))
    assert loss.value(t, 8) == 0.0
    # each stage adds a nonnegative term
    r = rng.random((64, 48, 3))
    values = [loss.value(r, s) for s in range(9)]
    assert all(b >= a for a, b in zip(values, values[1:]))
    assert isinstance(make_loss("l2", t), L2Loss)
    with pytest.raises(ValueError):
        make_loss("l1", t)


# ------------------------------------------------------------------ Adam, schedule

def test_adam_minimises_a_quadratic():
    a = np.array([1.0, 10.0, 0.1])
    c = np.array([0.3, -0.2, 0.7])
    x = np.zeros(3)
    adam = Adam(3, lr=0.01)
    for _ in range(2000):
        x = adam.step(x, 2 * a * (x - c))
    assert np.allclose(x, c, atol=2e-3)
    # the first step moves each coordinate by lr, whatever the gradient scale
    adam = Adam(2, lr=0.01)
    assert np.allclose(adam.step(np.zeros(2), np.array([1e-3, -1e3])), [-0.01, 0.01])


def test_stage_schedule():
    sched = stage_schedule(2000, 9)
    assert len(sched) == 45
    assert [s for s, _ in sched[:10]] == [0, 1, 2, 3, 4, 5, 6, 7, 8, 0]
    assert sum(b for _, b in sched) == 2000
    assert {b for _, b in sched} <= {44, 45}
    assert sum(b for _, b in stage_schedule(400, 9)) == 400
    assert all(b >= 1 for _, b in stage_schedule(20, 9))
    assert stage_schedule(300, 1) == [(0, 300)]


def test_initial_vectors(disk):
    layout = disk.layout
    base = layout.init_vector()
    frozen = freeze_components(layout, "center.y,fill")
    vs = initial_vectors(layout, base, 4, seed=7, frozen=frozen)
    assert np.array_equal(vs[0], base)
    lo, hi = layout.lo_hi()
    idx = layout.index_of
    for v in vs[1:]:
        assert lo[idx["radius"]] <= v[idx["radius"]] <= hi[idx["radius"]]
        assert v[idx["center.y"]] == base[idx["center.y"]]          # frozen
        assert np.array_equal(v[3:6], base[3:6])                   # fill frozen
        assert np.array_equal(v[6:9], base[6:9])                   # back unbounded
    assert not np.array_equal(vs[1], vs[2])
    again = initial_vectors(layout, base, 4, seed=7, frozen=frozen)
    assert all(np.array_equal(a, b) for a, b in zip(vs, again))
    other = initial_vectors(layout, base, 4, seed=8, frozen=frozen)
    assert not np.array_equal(vs[1], other[1])


def test_freeze_names(disk):
    assert freeze_components(disk.layout, "center, radius") == (0, 1, 2)
    assert freeze_components(disk.layout, ["back.z"]) == (8,)
    with pytest.raises(AdeltaError, match="error: freeze: unknown parameter 'bogus'"):
        freeze_components(disk.layout, "bogus")


# ------------------------------------------------------------------ fitting

def test_disk_fit_recovers_centre_and_radius_and_writes_every_file(disk, tmp_path):
    target = disk_target(disk)
    out = tmp_path / "out"
    result = fit(DISK, target, out, init=POOR_START, iters=400, backend="numpy")
    assert isinstance(result, FitResult)
    assert result.loss < 2e-3
    assert np.allclose(result.params["center"], TRUE_DISK["center"], atol=0.01)
    assert result.params["radius"] == pytest.approx(TRUE_DISK["radius"], abs=0.01)
    assert 0 < result.summary["iterations"] <= 400
    assert result.restarts[0].init_loss > 0.05

    # exactly the spec's files
    assert sorted(os.listdir(out)) == sorted(OUTPUT_FILES)
    vec, warnings = load_params(out / "params.json", disk.layout)
    assert np.array_equal(vec, result.vector)
    assert not warnings
    # fitted.adsl: the source with new initial values, rendering exactly the fit
    fitted = Shader.load(str(out / "fitted.adsl"))
    assert np.array_equal(fitted.layout.init_vector(), vec)
    assert np.array_equal(fitted.render((64, 64), backend="numpy"), disk.render((64, 64), vec))
    src_lines = Path(DISK).read_text().splitlines()
    fit_lines = (out / "fitted.adsl").read_text().splitlines()
    assert len(src_lines) == len(fit_lines)
    changed = [i for i, (a, b) in enumerate(zip(src_lines, fit_lines)) if a != b]
    assert all(fit_lines[i].startswith("param ") for i in changed)
    assert "// no range: unbounded" in (out / "fitted.adsl").read_text()
    # render.png: the fit at the fitting size (8-bit)
    png = read_image(out / "render.png")
    assert png.shape == (64, 64, 3)
    assert np.abs(png - np.clip(result.render, 0, 1)).max() <= 0.5 / 255 + 1e-6
    # loss.csv
    with open(out / "loss.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["restart", "iteration", "seconds", "loss"]
    body = [(int(r), int(i), float(s), float(v)) for r, i, s, v in rows[1:]]
    assert body[0][:2] == (0, 0) and body[0][3] == pytest.approx(result.restarts[0].init_loss)
    assert [b[1] for b in body] == list(range(len(body)))
    assert min(b[3] for b in body) == pytest.approx(result.loss)
    assert all(b[2] >= a[2] for a, b in zip(body, body[1:]))
    # convergence.png is an image
    assert read_image(out / "convergence.png").shape[2] == 3
    # summary.json
    summary = json.loads((out / "summary.json").read_text())
    for key in ("loss", "seconds", "restarts", "method", "ciede2000", "iterations", "size",
                "best_restart", "pruned"):
        assert key in summary
    assert summary["loss"] == pytest.approx(result.loss)
    assert summary["method"] == "adelta" and summary["restarts"] == 1
    assert summary["size"] == [64, 64] and summary["best_restart"] == 0 and summary["pruned"] == []
    assert 0 <= summary["ciede2000"]["mean"] < 5 and summary["ciede2000"]["p95"] >= 0
    # random-variable scales were optimised and stayed >= 0
    assert summary["random_vars"] and all(v >= 0 for v in summary["scales"].values())
    # fitted.glsl: Shadertoy GLSL with the values
    glsl = (out / "fitted.glsl").read_text()
    assert "void mainImage" in glsl and "param " not in glsl
    assert repr(result.params["radius"]) in glsl


def test_plain_ad_does_not_move_dirac_parameters_adelta_does(disk):
    target = disk_target(disk, (32, 32))
    start = disk.values(POOR_START)
    ad = fit(DISK, target, None, init=POOR_START, iters=40, method="ad", loss="l2", backend="numpy")
    assert ad.params["radius"] == start[2]
    assert ad.params["center"] == list(start[:2])
    assert ad.params["fill"] != list(start[3:6])   # colours do have an AD gradient
    ours = fit(DISK, target, None, init=POOR_START, iters=40, method="adelta", loss="l2",
               backend="numpy")
    assert ours.params["radius"] > start[2] + 0.02
    assert ours.loss < ad.loss


@pytest.mark.parametrize("method", ["fd", "spsa"])
def test_zeroth_order_methods_reduce_the_loss(disk, method):
    target = disk_target(disk, (24, 24))
    r = fit(DISK, target, None, init=POOR_START, iters=30, method=method, loss="l2",
            random_vars=False, backend="numpy")
    assert r.loss < 0.7 * r.restarts[0].init_loss
    assert r.summary["step"] == (1e-3 if method == "fd" else 1e-2)


def test_freeze_holds_parameters(disk):
    target = disk_target(disk, (24, 24))
    r = fit(DISK, target, None, init=POOR_START, iters=30, freeze="fill,center.x", loss="l2",
            backend="numpy")
    init = disk.values(POOR_START)
    assert r.params["fill"] == list(init[3:6])
    assert r.params["center"][0] == init[0]
    assert r.params["center"][1] != init[1]
    assert "center.x" not in r.summary["scales"]


def test_same_seed_same_params_json_in_process_and_in_a_pool(disk, tmp_path):
    target = disk_target(disk, (24, 24))
    opts = dict(iters=50, restarts=3, seed=5, backend="numpy")
    a = fit(DISK, target, tmp_path / "a", jobs=1, **opts)
    b = fit(DISK, target, tmp_path / "b", jobs=2, **opts)
    assert (tmp_path / "a" / "params.json").read_bytes() == (tmp_path / "b" / "params.json").read_bytes()
    assert [r.restart for r in b.restarts] == [0, 1, 2]
    assert [r.loss for r in a.restarts] == [r.loss for r in b.restarts]
    with open(tmp_path / "b" / "loss.csv") as fh:
        restarts_in_csv = [line.split(",")[0] for line in fh.readlines()[1:]]
    assert restarts_in_csv == sorted(restarts_in_csv, key=int)
    c = fit(DISK, target, None, seed=6, jobs=1, **{k: v for k, v in opts.items() if k != "seed"})
    assert [r.loss for r in c.restarts][1:] != [r.loss for r in a.restarts][1:]


def test_interrupt_from_a_callback_still_writes_the_best_so_far(disk, tmp_path):
    target = disk_target(disk, (32, 32))
    seen = []

    def callback(event):
        if event.kind == "iteration":
            seen.append(event.iteration)
            if event.iteration == 15:
                raise KeyboardInterrupt

    out = tmp_path / "out"
    r = fit(DISK, target, out, init=POOR_START, iters=400, loss="l2", backend="numpy", progress=callback)
    assert r.interrupted and r.restarts[0].stopped == "interrupted"
    assert r.restarts[0].iterations == 15
    assert sorted(os.listdir(out)) == sorted(OUTPUT_FILES)
    vec, _ = load_params(out / "params.json", disk.layout)
    assert np.array_equal(vec, r.vector)
    assert l2(disk.render((32, 32), vec), target) == pytest.approx(r.loss, rel=1e-6)
    assert json.loads((out / "summary.json").read_text())["interrupted"] is True


def test_time_budget_stops_the_fit(disk, tmp_path):
    target = disk_target(disk, (32, 32))
    t0 = time.monotonic()
    r = fit(DISK, target, tmp_path / "out", iters=10**6, loss="l2", time_budget=0.5, backend="numpy")
    assert time.monotonic() - t0 < 10
    assert r.restarts[0].stopped == "time budget" and not r.interrupted
    assert (tmp_path / "out" / "params.json").exists()


def test_non_finite_render_is_reported_with_the_parameters(tmp_path):
    shader = tmp_path / "nan.adsl"
    shader.write_text("param float a = 0.35 in [0.0, 1.0];\n"
                      "void mainImage(out vec4 fragColor, in vec2 fragCoord) {\n"
                      "    fragColor = vec4(vec3(sqrt(a - 0.3)), 1.0);\n}\n")
    with pytest.raises(NonFiniteError, match=r"restart 0, iteration \d+: the render has NaN.* a = 0\.2") as exc:
        fit(str(shader), np.zeros((8, 8, 3), np.float32), tmp_path / "out", iters=100, loss="l2",
            backend="numpy")
    best = exc.value.result
    assert np.isfinite(best.loss) and best.params["a"] >= 0.3
    vec, _ = load_params(tmp_path / "out" / "params.json", Shader.load(str(shader)).layout)
    assert vec[0] == best.params["a"]


# ------------------------------------------------------------------ pruning, fitted.adsl

PRUNABLE = """\
param vec2  center = vec2(0.5, 0.5) in [0.0, 1.0];
param float radius = 0.25 in [0.02, 0.6];
param vec2  far    = vec2(3.0, 3.0) in [0.0, 1.0];  // pushed out of the image
void mainImage(out vec4 fragColor, in vec2 fragCoord) {
    vec2 uv = fragCoord / iResolution.y;
    vec3 col = vec3(1.0);
    @prunable(main_disk) {
        if (length(uv - center) < radius) col = vec3(0.2, 0.4, 0.8);
    }
    @prunable(offscreen) {
        if (length(uv - far) < 0.1) col = vec3(0.0);
    }
    fragColor = vec4(col, 1.0);
}
"""


def test_pruning_drops_only_blocks_that_do_not_matter(tmp_path):
    path = tmp_path / "pr.adsl"
    path.write_text(PRUNABLE)
    shader = Shader.load(str(path))
    vec = shader.layout.init_vector()
    target = shader.render((24, 24), vec)
    pr = prune_blocks(shader, vec, target, (24, 24))
    assert pr.pruned == ["offscreen"]
    assert pr.loss == pr.base_loss == 0.0
    r = fit(str(path), target, tmp_path / "out", iters=3, backend="numpy")
    assert r.pruned == ["offscreen"]
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["pruned"] == ["offscreen"]
    glsl = (tmp_path / "out" / "fitted.glsl").read_text()
    assert "far" not in glsl.split("void mainImage")[1]
    assert "center" in glsl.split("void mainImage")[1]
    # the fitted source keeps every block (pruning is for the export)
    assert "@prunable(offscreen)" in (tmp_path / "out" / "fitted.adsl").read_text()


def test_fitted_adsl_and_the_glsl_export_spell_a_value_alike(tmp_path):
    """One literal writer: a small value is ``1.0e-06`` in fitted.adsl as in
    the export (fitted.adsl wrote ``1e-06``, a second copy of the writer)."""
    from adelta.translate.glsl_export import export_glsl
    src = "param float k = 0.5 in [0.0, 1.0];\nvoid mainImage(out vec4 o, in vec2 f) { o = vec4(k); }\n"
    s = Shader.from_source(src, str(tmp_path / "k.adsl"))
    vec = np.array([1e-06])
    assert fitted_source(s, vec).splitlines()[0] == "param float k = 1.0e-06 in [0.0, 1.0];"
    assert "1.0e-06" in export_glsl(s, vec)


def test_fitted_source_replaces_literals_in_place(tmp_path):
    shader = Shader.load(RINGS)
    vec = shader.layout.init_vector() + np.linspace(-0.01, 0.01, shader.layout.size)
    text = fitted_source(shader, vec)
    again = Shader.from_source(text, RINGS)
    assert np.array_equal(again.layout.init_vector(), vec)
    for comment in ("// blue", "// yellow (252, 177, 49)", "// red"):
        assert comment in text
    assert text.count("\n") == shader.source.text.count("\n")
    # outside the parameter declarations nothing changes
    body = shader.source.text.split("const int N_RINGS")[1]
    assert text.split("const int N_RINGS")[1] == body
    # splats and expressions become full constructors
    src = ("param vec3 c = vec3(1.0);  // splat\nparam float k = 2.0 * 0.25 in [0.0, 1.0];\n"
           "void mainImage(out vec4 o, in vec2 f) { o = vec4(c * k, 1.0); }\n")
    s = Shader.from_source(src, str(tmp_path / "s.adsl"))
    out = fitted_source(s, np.array([0.1, 0.2, 0.3, 0.75]))
    assert out.splitlines()[0] == "param vec3 c = vec3(0.1, 0.2, 0.3);  // splat"
    assert out.splitlines()[1] == "param float k = 0.75 in [0.0, 1.0];"
    # a byte-order mark and CRLF line ends are kept, and do not shift the columns
    bom = tmp_path / "bom.adsl"
    bom.write_bytes(b"\xef\xbb\xbfparam float r = 0.25 in [0.0, 1.0];\r\nparam vec2 c = vec2(0.5, 0.5);\r\n"
                    b"void mainImage(out vec4 o, in vec2 f) { o = vec4(r, c, 1.0); }\r\n")
    out = fitted_source(Shader.load(str(bom)), np.array([0.3, 0.1, 0.2]))
    assert out == ("\ufeffparam float r = 0.3 in [0.0, 1.0];\r\nparam vec2 c = vec2(0.1, 0.2);\r\n"
                   "void mainImage(out vec4 o, in vec2 f) { o = vec4(r, c, 1.0); }\r\n")


# ------------------------------------------------------------------ command line

def run_cli(argv, capsys):
    rc = main(argv)
    return rc, capsys.readouterr().err


def test_cli_user_errors_exit_2_with_a_clear_message(tmp_path, capsys):
    target = str(ROOT / "targets" / "disk.png")
    out = str(tmp_path / "out")
    rc, err = run_cli(["fit", DISK, str(tmp_path / "missing.png"), "-o", out, "--backend", "numpy"], capsys)
    assert rc == 2 and "missing.png" in err and "no such file" in err
    rc, err = run_cli(["fit", DISK, target, "-o", out, "--size", "64by64", "--backend", "numpy"], capsys)
    assert rc == 2 and "bad size '64by64'" in err
    rc, err = run_cli(["fit", DISK, target, "-o", out, "--freeze", "radius,nope", "--backend", "numpy"],
                      capsys)
    assert rc == 2 and "--freeze: unknown parameter 'nope'" in err
    rc, err = run_cli(["fit", DISK, target, "-o", DISK, "--backend", "numpy"], capsys)
    assert rc == 2 and "refusing" in err
    rc, err = run_cli(["fit", DISK, target, "-o", out, "--iters", "0", "--backend", "numpy"], capsys)
    assert rc == 2 and "--iters" in err
    rc, err = run_cli(["fit", DISK, target, "-o", out, "--rv-scale", "0.05,nope=1", "--backend", "numpy"],
                      capsys)
    assert rc == 2 and "--rv-scale: unknown parameter 'nope'" in err
    rc, err = run_cli(["fit", DISK, target, "-o", out, "--rv-scale", "radius=0", "--backend", "numpy"],
                      capsys)
    assert rc == 2 and "--rv-scale radius must be a positive number" in err
    assert "Traceback" not in err
    assert not os.path.exists(out)  # nothing created before the options were checked


def test_cli_fit_runs_and_sigint_leaves_the_outputs(tmp_path):
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "adelta.cli", "fit", DISK, str(ROOT / "targets" / "disk.png"),
                             "-o", str(out), "--size", "32x32", "--iters", "1000000", "--loss", "l2",
                             "--backend", "numpy"],
                            stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)
    try:
        # The header (after the target's conversion note), then a progress
        # line, which reports iterations already done: interrupt after it.
        lines = []
        while not any(line.startswith("adelta fit: disk.adsl to 32x32") for line in lines):
            lines.append(proc.stderr.readline())
            assert lines[-1], lines
        while "best L2" not in lines[-1]:
            lines.append(proc.stderr.readline())
            assert lines[-1], lines
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert sorted(os.listdir(out)) == sorted(OUTPUT_FILES)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["iterations"] > 0
    assert "(interrupted)" in err


def test_resume_continues_from_the_outdir(tmp_path):
    from adelta.cli import main
    out = tmp_path / "fit"
    assert main(["fit", "corpus/disk.adsl", "targets/disk.png", "--size", "32x32", "--iters", "20",
                 "--backend", "numpy", "--quiet", "-o", str(out)]) == 0
    first = json.loads((out / "summary.json").read_text())["loss"]
    assert main(["fit", "corpus/disk.adsl", "targets/disk.png", "--size", "32x32", "--iters", "20",
                 "--backend", "numpy", "--quiet", "--resume", "-o", str(out)]) == 0
    again = json.loads((out / "summary.json").read_text())["loss"]
    assert again <= first
    assert main(["fit", "corpus/disk.adsl", "targets/disk.png", "--resume", "--quiet",
                 "--backend", "numpy", "-o", str(tmp_path / "empty")]) == 2


def test_random_variable_scale_per_parameter():
    """``--rv-scale 0.05,radius=0.5,center.y=0.2``: the default fraction
    of each Dirac parameter's range, replaced for a whole parameter or one
    component; the colours (not Dirac) get none."""
    from adelta.api import Shader
    from adelta.params import parse_rv_scale
    assert parse_rv_scale(None) == (None, ())
    assert parse_rv_scale(0.1) == (0.1, ())
    default, named = parse_rv_scale("0.05,radius=0.5,center.y=0.2")
    assert default == 0.05 and named == (("radius", 0.5), ("center.y", 0.2))
    assert parse_rv_scale({"radius": 2}) == (None, (("radius", 2.0),))
    for bad in ("radius=nan", "0", "radius=x", "-1"):
        with pytest.raises(ValueError):
            parse_rv_scale(bad)
    shader = Shader.load(DISK)
    scales = shader.default_scales(default, named)
    lo, hi = shader.layout.lo_hi()
    width = hi - lo
    cx, cy, r = (shader.layout.component(n) for n in ("center.x", "center.y", "radius"))
    np.testing.assert_allclose(scales[[cx, cy, r]], [0.05 * width[cx], 0.2 * width[cy], 0.5 * width[r]])
    fill = shader.components_of("fill")
    assert np.all(scales[list(fill)] == 0)


# ------------------------------------------------------------------ issue 20: iterations, steps, ranges

def test_iters_are_honoured_and_no_early_stop_runs_exactly_n(disk):
    """``--iters N`` is not cut short by short stages (the 45-stage schedule
    used to stop a 40-iteration disk fit "converged" after 27), and with
    ``early_stop=False`` exactly N gradient steps run."""
    target = disk_target(disk, (32, 32))
    r = fit(DISK, target, None, init=POOR_START, iters=40, backend="numpy")
    assert r.restarts[0].iterations == 40 and r.restarts[0].stopped == "iterations"
    assert r.summary["per_restart"][0]["stop_rule"] == "iterations: all 40 done"
    exact = fit(DISK, target, None, init=POOR_START, iters=60, loss="l2", early_stop=False,
                backend="numpy")
    assert exact.restarts[0].iterations == 60
    assert list(exact.restarts[0].log_iteration) == list(range(61))


def test_stages_that_end_early_pass_their_iterations_on():
    from adelta.fit.optimize import stage_budget, stage_plan, stale_window
    assert stage_budget(30, 3) == 10 and stage_budget(31, 3) == 11 and stage_budget(5, 9) == 1
    # short runs get fewer, longer stages, ending at the full-resolution stage
    assert stage_plan(40, 9) == [0, 2, 4, 6, 8]
    assert stage_plan(2000, 9) == [k % 9 for k in range(45)]
    assert stage_plan(100, 9) == list(range(9))
    assert stale_window(40) > 40 and stale_window(2000) == 400


def test_converged_means_no_progress_over_a_window(disk):
    """An exact fit stops "converged" only after a window of iterations
    without a lower L2, and the summary says which rule stopped it."""
    from adelta.fit.optimize import stale_window
    target = disk_target(disk, (24, 24))
    r = fit(DISK, target, None, iters=1000, loss="l2", init=TRUE_DISK, backend="numpy")
    rr = r.restarts[0]
    # a window under noise, then one of the noise-free polish it starts
    assert rr.stopped == "converged" and rr.iterations == 2 * stale_window(1000)
    assert "converged" in r.summary["per_restart"][0]["stop_rule"]
    r = fit(DISK, target, None, iters=1000, loss="l2", init=TRUE_DISK, backend="numpy", random_vars=False)
    assert r.restarts[0].stopped == "converged" and r.restarts[0].iterations == stale_window(1000)


BAR = """\
param float cx = 0.5 in [-20.0, 20.0];   // a wide range: a step of 1% of it is 19 pixels
param float hw = 0.05 in [0.01, 0.3];
void mainImage(out vec4 fragColor, in vec2 fragCoord) {
    vec2 uv = fragCoord / iResolution.y;
    fragColor = vec4(vec3(abs(uv.x - cx) < hw ? 0.0 : 1.0), 1.0);
}
"""


def test_edge_motion_measures_pixels(tmp_path):
    from adelta.fit.stepscale import edge_motion
    path = tmp_path / "bar.adsl"
    path.write_text(BAR)
    s = Shader.load(str(path))
    base = s.render((48, 48), {"cx": 0.5})
    for px in (2, 3):
        assert edge_motion(base, s.render((48, 48), {"cx": 0.5 + px / 48})) == pytest.approx(px, rel=0.1)
    # a move past the bar's own width (5 pixels) is still "several pixels"
    assert edge_motion(base, s.render((48, 48), {"cx": 0.5 + 8 / 48})) >= 3
    assert edge_motion(base, s.render((48, 48), {"cx": 0.5 + 0.3 / 48})) <= 1.0
    assert edge_motion(base, base) == 0.0


def test_a_start_near_the_optimum_is_refined_not_thrown_away(tmp_path):
    """Adam's step is 1% of the range: 19 pixels for this bar's centre.  The
    step is capped to about a pixel of edge motion, a step that raises the
    loss sharply is taken back, and a fit never ends worse than it began."""
    path = tmp_path / "bar.adsl"
    path.write_text(BAR)
    s = Shader.load(str(path))
    target = s.render((48, 48), {"cx": 0.5 + 2.0 / 48})   # two pixels away
    # (without random variables: their default scale, 5% of this range, is 96 pixels)
    for loss in ("l2", "multiscale"):
        r = fit(str(path), target, None, iters=40, loss=loss, random_vars=False, backend="numpy")
        rr = r.restarts[0]
        assert r.loss < rr.init_loss
        assert r.params["cx"] == pytest.approx(0.5 + 2.0 / 48, abs=0.5 / 48)
        if loss == "l2":
            from adelta.fit.optimize import REJECT_RISE
            assert rr.log_loss.max() <= (1 + REJECT_RISE) * rr.init_loss + 1e-12
    exact = fit(str(path), s.render((48, 48)), None, iters=20, loss="l2", backend="numpy")
    assert exact.loss <= exact.restarts[0].init_loss == 0.0


RANGED = """\
param float grey = 0.9 in [0.0, 1.0];
param float radius = 0.2 in [0.02, 0.3];
void mainImage(out vec4 fragColor, in vec2 fragCoord) {
    vec2 uv = fragCoord / iResolution.y;
    fragColor = vec4(vec3(length(uv - 0.5) < radius ? 0.0 : grey), 1.0);
}
"""


def test_fitted_values_stay_inside_their_ranges(tmp_path, capsys):
    """Ranges are constraints: a target that wants grey 1.2 gets 1.0, one
    that wants radius 0.4 gets 0.3; a start outside its range is clipped
    into it with a warning."""
    path = tmp_path / "ranged.adsl"
    path.write_text(RANGED)
    uv = (np.stack(np.meshgrid(np.arange(24), np.arange(24)[::-1]), -1) + 0.5) / 24

    def target(grey, radius):
        t = np.full((24, 24, 3), grey, np.float32)
        t[np.linalg.norm(uv - 0.5, axis=-1) < radius] = 0.0
        return t

    for method in ("adelta", "fd"):
        r = fit(str(path), target(1.2, 0.2), None, iters=60, loss="l2", method=method, backend="numpy")
        assert 0.97 < r.params["grey"] <= 1.0
    r = fit(str(path), target(1.0, 0.4), None, iters=60, loss="l2", backend="numpy")
    assert r.params["radius"] == pytest.approx(0.3) and r.params["radius"] <= 0.3
    r = fit(str(path), target(1.0, 0.2), None, iters=3, init={"grey": 1.5, "radius": 0.25}, backend="numpy",
            progress=ProgressPrinter())
    assert "adelta fit: warning: the starting value 1.5 of grey is outside its range" in capsys.readouterr().err
    assert r.params["grey"] <= 1.0


# ------------------------------------------------------------------ issue 20: time budget, nothing to fit

class _FakeClock:
    """``time`` for adelta.fit.optimize whose ``monotonic`` counts calls
    (``tick`` seconds each) and jumps by ``build`` seconds while kernels are
    built: a time budget measured in work, not in wall time."""

    def __init__(self, tick, build):
        self.now, self.tick, self.build = 0.0, tick, build

    def monotonic(self):
        self.now += self.tick
        return self.now

    def perf_counter(self):
        return time.perf_counter()


def _budgeted_fit_with_a_slow(disk, monkeypatch, method: str):
    """A 2 s time budget (a fake clock counting calls) whose ``Problem.method``
    first costs 1000 s: the restart it gives back."""
    import adelta.fit.optimize as optimize
    clock = _FakeClock(tick=0.1, build=1000.0)
    original = getattr(optimize.Problem, method)

    def slow(self, theta):
        clock.now += clock.build   # a long build
        return original(self, theta)

    monkeypatch.setattr(optimize, "_time", clock)
    monkeypatch.setattr("adelta.fit.problem._time", clock)
    monkeypatch.setattr(optimize.Problem, method, slow)
    monkeypatch.setattr("adelta.fit.command._time", clock)
    r = fit(DISK, disk_target(disk, (16, 16)), None, iters=10**6, loss="l2", time_budget=2.0,
            backend="numpy")
    return r.restarts[0]


def test_time_budget_excludes_kernel_builds(disk, monkeypatch):
    rr = _budgeted_fit_with_a_slow(disk, monkeypatch, "warm_up")
    assert rr.stopped == "time budget" and 5 <= rr.iterations <= 20
    assert rr.stop_rule.startswith("time budget")


def test_time_budget_excludes_the_random_variable_analysis_builds(disk, monkeypatch):
    # adelta.sampling builds unit-seed gradient programs at a restart's start:
    # on celtic-sized shaders that took longer than a whole --time-budget
    rr = _budgeted_fit_with_a_slow(disk, monkeypatch, "initial_scales")
    assert rr.stopped == "time budget" and rr.iterations >= 5


def test_a_fit_that_ran_no_iteration_fails_and_writes_nothing(disk, monkeypatch, tmp_path, capsys):
    import adelta.fit.optimize as optimize
    clock = _FakeClock(tick=1000.0, build=0.0)
    monkeypatch.setattr(optimize, "_time", clock)
    monkeypatch.setattr("adelta.fit.problem._time", clock)
    out = tmp_path / "out"
    with pytest.raises(AdeltaError, match="no iteration ran within the time budget of 5 s"):
        fit(DISK, disk_target(disk, (16, 16)), out, iters=100, time_budget=5.0, backend="numpy")
    assert not out.exists()
    rc, err = run_cli(["fit", DISK, str(ROOT / "targets" / "disk.png"), "--size", "16x16", "--time-budget",
                       "5", "--backend", "numpy", "--quiet", "-o", str(out)], capsys)
    assert rc == 2 and "no iteration ran" in err and not (out / "params.json").exists()


def test_a_fit_with_nothing_to_fit_is_an_error(disk, tmp_path):
    target = disk_target(disk, (16, 16))
    with pytest.raises(AdeltaError, match="error: freeze holds every parameter"):
        fit(DISK, target, None, freeze="center,radius,fill,back", backend="numpy")
    plain = tmp_path / "plain.adsl"
    plain.write_text("void mainImage(out vec4 o, in vec2 f) { o = vec4(1.0); }\n")
    with pytest.raises(AdeltaError, match="has no parameters"):
        fit(str(plain), target, None, backend="numpy")


# ------------------------------------------------------------------ issue 20: pruning, resume, progress, figure

DOTTED = """\
param vec2  center = vec2(0.5, 0.5) in [0.0, 1.0];
param float radius = 0.25 in [0.02, 0.6];
void mainImage(out vec4 fragColor, in vec2 fragCoord) {
    vec2 uv = fragCoord / iResolution.y;
    vec3 col = vec3(1.0);
    if (length(uv - center) < radius) col = vec3(0.2, 0.4, 0.8);
    @prunable(dot) {
        if (length(fragCoord - vec2(3.5, 3.5)) < 1.2) col = vec3(0.0);   // not in the target
    }
    fragColor = vec4(col, 1.0);
}
"""


def test_pruned_fit_outputs_describe_the_pruned_shader(tmp_path):
    path = tmp_path / "dotted.adsl"
    path.write_text(DOTTED)
    pruned = Shader.load(str(path), pruned=frozenset({"dot"}))
    target = pruned.render((24, 24))
    out = tmp_path / "out"
    r = fit(str(path), target, out, iters=3, backend="numpy")
    assert r.pruned == ["dot"]
    summary = json.loads((out / "summary.json").read_text())
    final = pruned.render((24, 24), r.vector)
    assert np.array_equal(r.render, final)
    assert np.abs(read_image(out / "render.png") - final).max() <= 0.5 / 255 + 1e-6
    assert summary["loss"] == pytest.approx(l2(final, target)) == pytest.approx(r.loss)
    assert summary["unpruned_loss"] > summary["loss"]


def test_resume_appends_to_the_loss_history(disk, tmp_path):
    out = tmp_path / "fit"

    def stop_at_10(event):
        if event.kind == "iteration" and event.iteration == 10:
            raise KeyboardInterrupt

    first = fit(DISK, str(ROOT / "targets" / "disk.png"), out, size=(24, 24), init=POOR_START, iters=40,
                loss="l2", backend="numpy", progress=stop_at_10)
    assert first.interrupted
    before = (out / "loss.csv").read_text().splitlines()
    assert len(before) == 12
    assert main(["fit", DISK, str(ROOT / "targets" / "disk.png"), "--size", "24x24", "--iters", "40",
                 "--loss", "l2", "--backend", "numpy", "--quiet", "--resume",
                 "-o", str(out)]) == 0
    after = (out / "loss.csv").read_text().splitlines()
    assert after[:12] == before
    rows = [line.split(",") for line in after[1:]]
    assert [int(r[1]) for r in rows] == list(range(41))
    seconds = [float(r[2]) for r in rows]
    assert all(b >= a for a, b in zip(seconds, seconds[1:]))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["iterations"] == 40 and summary["resumed_after"] == 10


def test_progress_says_100_percent_only_when_every_restart_is_done():
    import io
    from adelta.fit.progress import START, Progress, iteration
    stream = io.StringIO()
    printer = ProgressPrinter("fit", stream=stream)
    printer(Progress(START, plan=(100,), time_budget=1e-9, message="disk.adsl"))
    printer(iteration(0, 0, 0.0, 1.0, 1.0))
    printer(iteration(0, 5, 0.1, 0.5, 0.5))
    assert "100%" not in stream.getvalue()
    printer(iteration(0, 5, 0.1, 0.5, 0.5, done=True))
    assert stream.getvalue().splitlines()[-1].startswith("adelta fit: 100% (1/1 restarts done)")


def test_convergence_lines_are_labelled(disk):
    from adelta.fit.outputs import convergence_figure
    r = fit(DISK, disk_target(disk, (16, 16)), None, iters=5, restarts=2, jobs=1, backend="numpy")
    fig = convergence_figure(r.restarts, "t")
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert labels == ["restart 0", "restart 1", "median of 2 restarts"]


# ------------------------------------------------------------------ issue 21: the iterations follow a time budget

class _WorkClock:
    """``time`` for adelta.fit.optimize that stands still except where the
    test advances it (``tick`` seconds per gradient): time counted in work."""

    def __init__(self, tick):
        self.now, self.tick = 0.0, tick

    def monotonic(self):
        return self.now

    def perf_counter(self):
        return self.now


def _fit_on_a_work_clock(disk, monkeypatch, **options):
    import adelta.fit.optimize as optimize
    clock = _WorkClock(tick=0.01)
    gradient = optimize.Problem.gradient

    def counted(self, *args, **kwargs):
        clock.now += clock.tick
        return gradient(self, *args, **kwargs)

    monkeypatch.setattr(optimize, "_time", clock)
    monkeypatch.setattr("adelta.fit.problem._time", clock)
    monkeypatch.setattr(optimize.Problem, "gradient", counted)
    return fit(DISK, disk_target(disk, (16, 16)), None, init=POOR_START, loss="l2", backend="numpy",
               jobs=1, **options)


def test_without_iters_each_restart_runs_its_share_of_the_time_budget(disk, monkeypatch):
    # 3 restarts, one process, 12 s of budget at 0.01 s a gradient: about 400 steps each, and
    # together the whole budget (before issue 21 every restart stopped at the default 400... or
    # the budget's first 400 steps were all restart 0 got, here 1200 in all)
    r = _fit_on_a_work_clock(disk, monkeypatch, restarts=3, time_budget=12.0, early_stop=False)
    its = [x.iterations for x in r.restarts]
    assert all(x.stopped == "time budget" for x in r.restarts)
    assert all(395 <= n <= 401 for n in its), its
    assert sum(its) >= 1190
    r = _fit_on_a_work_clock(disk, monkeypatch, restarts=2, time_budget=30.0, early_stop=False)
    assert [x.iterations for x in r.restarts] == [pytest.approx(1500, abs=5)] * 2
    assert r.summary["iters"] is None


def test_an_explicit_iters_keeps_its_meaning_under_a_time_budget(disk, monkeypatch):
    r = _fit_on_a_work_clock(disk, monkeypatch, restarts=2, iters=30, time_budget=100.0, early_stop=False)
    assert [x.iterations for x in r.restarts] == [30, 30]
    assert all(x.stopped == "iterations" for x in r.restarts)


def test_a_budget_share_spreads_the_time_left_over_the_rounds_to_come():
    from adelta.fit.optimize import budget_share, planned_iterations, stale_window
    # 8 restarts on 2 processes: rounds of 2; the first pair gets a quarter each
    assert budget_share(0, 8, 2, 0.0, 900.0) == 225.0
    assert budget_share(1, 8, 2, 0.0, 900.0) == 225.0
    # restart 2 starts early (restart 0 converged at 100 s): the time it left goes on
    assert budget_share(2, 8, 2, 100.0, 900.0) == pytest.approx(100.0 + 800.0 / 3)
    assert budget_share(7, 8, 1, 890.0, 900.0) == 900.0
    assert budget_share(3, 4, 2, 950.0, 900.0) == 950.0   # past the deadline: nothing
    # "converged" waits 20% of the restart's whole (estimated) length, not of 400
    assert planned_iterations(100, 10.0, 90.0) == 1000
    assert stale_window(planned_iterations(100, 10.0, 90.0)) == 200


def test_pruning_after_a_fit_worse_than_no_block_keeps_the_fit(tmp_path, capsys):
    # the disk drawn where the target (a white canvas) has nothing: every removal lowers the L2,
    # and the old rule ended at an empty picture (FD and SPSA on a knot: a blank "fit")
    path = tmp_path / "pr.adsl"
    path.write_text(PRUNABLE)
    shader = Shader.load(str(path))
    vec = shader.layout.init_vector()
    target = np.ones((24, 24, 3), dtype=np.float32)
    pr = prune_blocks(shader, vec, target, (24, 24))
    assert pr.declined and pr.pruned == []
    assert pr.empty_loss == 0.0 < pr.base_loss == pr.loss
    r = fit(str(path), target, None, iters=1, freeze="center,radius", backend="numpy",
            progress=ProgressPrinter())
    assert r.pruned == [] and r.loss > 0.0
    assert "is worse than the empty picture" in capsys.readouterr().err
    # a fit better than the empty picture is still pruned as before
    pr = prune_blocks(shader, vec, shader.render((24, 24), vec), (24, 24))
    assert not pr.declined and pr.pruned == ["offscreen"]


def test_an_exact_fit_counts_as_converged(tmp_path):
    """A target the shader draws exactly: the L2 keeps halving towards 1e-15,
    which the 0.1% rule alone counts as progress to the end of --iters."""
    shader = Shader.load(DISK)
    target = tmp_path / "t.npy"
    np.save(target, shader.render((32, 32), backend="numpy"))
    vec = shader.layout.init_vector()
    vec[shader.layout.component("radius")] *= 1.1
    init = tmp_path / "init.json"
    init.write_text(json.dumps({"radius": float(vec[shader.layout.component("radius")])}))
    result = fit(DISK, str(target), str(tmp_path / "out"), iters=1000, backend="numpy", init=str(init))
    r = result.restarts[0]
    assert r.loss < 1e-10 and r.stopped == "converged" and r.iterations < 1000
    # the stop says why: an exact fit, not a fall of less than 0.1%
    assert "below 1e-10 (an exact fit)" in r.stop_rule and "fell by less" not in r.stop_rule
