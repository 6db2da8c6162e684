"""Tests for adelta.evaluate: the section 7.3 gradient error metric and the
restart benchmark (success times, tables, the Dask path).

Numpy backend, tiny sizes and sample counts: well under a minute.
"""

from __future__ import annotations

import io
import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import threading
from contextlib import redirect_stdout
from pathlib import Path

import numpy as np
import pytest

from adelta.api import Shader
from adelta.cli import main
from adelta.evaluate.bench import (bench, expected_time_closed_form, expected_time_to_success,
                                   median_success_time, parse_variants, success_time, summarise)
from adelta.evaluate.metric import gradient_error, jittered

ROOT = Path(__file__).resolve().parent.parent
DISK = str(ROOT / "corpus" / "disk.adsl")
DISK_PNG = str(ROOT / "targets" / "disk.png")

SMOOTH = """
param float a = 0.6 in [0.0, 1.0];
param float b = 2.0 in [1.0, 3.0];
param vec2  c = vec2(0.3, 0.7) in [0.0, 1.0];
void mainImage(out vec4 fragColor, in vec2 fragCoord) {
    vec2 uv = fragCoord / iResolution.y;
    float r = a * uv.x + sin(b * uv.y) * c.x;
    float g = c.y * uv.x * uv.y + a * a;
    float bl = exp(-b * uv.x) * c.x * c.y;
    fragColor = vec4(r, g, bl, 1.0);
}
"""


@pytest.fixture(scope="module")
def smooth(tmp_path_factory):
    path = tmp_path_factory.mktemp("ev") / "smooth.adsl"
    path.write_text(SMOOTH)
    return str(path)


def _rhs_scale(r):
    return float(np.mean(np.abs(r.rhs)))


def test_jitter_shifts_fragcoord():
    s = Shader.load(DISK)
    from adelta.runtime.backend import EvalInputs
    from adelta.runtime.numpy import evaluate
    prog = jittered(s.program)
    u = dict(s.uniforms(16, 16), adelta_metric_ox=1.0, adelta_metric_oy=0.0)
    shifted = evaluate(prog, 16, 16, EvalInputs(s.values(), u))["r"]
    big = evaluate(s.program, 17, 16, EvalInputs(s.values(), s.uniforms(17, 16) | {"iResolution.y": 16.0}))["r"]
    assert np.array_equal(shifted, big[:, 1:])


def test_metric_smooth_shader_exact_for_ours_small_for_fd(smooth):
    kw = dict(samples_rhs=200, samples_lhs=50, backend="numpy", keep_maps=True, half_length=2e-3)
    ours = gradient_error(smooth, (12, 10), method="adelta", **kw)
    ad = gradient_error(smooth, (12, 10), method="ad", **kw)
    fd = gradient_error(smooth, (12, 10), method="fd", step=1e-3, **kw)
    scale = _rhs_scale(ours)
    assert scale > 1e-4
    assert ours.error < 1e-3 * scale
    assert ad.error < 1e-2 * scale
    assert fd.error < 2e-2 * scale


def test_metric_ours_beats_fd_with_a_large_step_on_the_disk():
    kw = dict(samples_rhs=300, samples_lhs=60, backend="numpy", half_length=2e-3)
    ours = gradient_error(DISK, (24, 24), method="adelta", **kw)
    fd = gradient_error(DISK, (24, 24), method="fd", step=[1e-1], **kw)
    assert ours.error < fd.error
    assert fd.step == 1e-1 and set(fd.errors_by_step) == {1e-1}


def test_metric_json_output(capsys):
    rc = main(["metric", DISK, "--size", "12x12", "--method", "fd", "--step", "1e-1,1e-2",
               "--samples-rhs", "20", "--samples-lhs", "5", "--backend", "numpy", "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("method", "error", "seconds", "rhs_seconds", "lhs_seconds", "samples_rhs", "samples_lhs",
                "step", "errors_by_step"):
        assert key in out
    assert out["method"] == "fd" and out["samples_rhs"] == 20 and out["samples_lhs"] == 5
    assert set(out["errors_by_step"]) == {"0.1", "0.01"}
    assert out["error"] == min(out["errors_by_step"].values())


def test_success_and_expected_times_on_hand_made_logs():
    secs = [0.0, 1.0, 2.0, 3.0]
    assert success_time(secs, [5.0, 3.0, 1.0, 4.0], 2.0) == 2.0
    assert success_time(secs, [5.0, 3.0, 2.5, 2.1], 2.0) is None
    assert success_time(secs, [1.0, 9.0, 9.0, 9.0], 2.0) == 0.0  # running minimum
    assert median_success_time([1.0, None, 3.0, 2.0]) == 2.0
    assert median_success_time([None, None]) == math.inf
    # every restart succeeds at the same time: exactly that time
    assert expected_time_to_success([2.0, 2.0], [5.0, 7.0], trials=100) == 2.0
    # none succeeds
    assert expected_time_to_success([None], [3.0]) == math.inf
    # one of two succeeds at 1 s, the other runs 5 s: 5 * (1-p)/p + 1 = 6
    assert expected_time_closed_form([1.0, None], [2.0, 5.0]) == 6.0
    est = expected_time_to_success([1.0, None], [2.0, 5.0], trials=20000, seed=3)
    assert abs(est - 6.0) < 0.25
    assert est == expected_time_to_success([1.0, None], [2.0, 5.0], trials=20000, seed=3)  # fixed seed


def test_summarise_threshold_and_columns():
    def run(losses):
        return {"loss": min(losses), "seconds": float(len(losses) - 1), "iterations": len(losses) - 1,
                "log_seconds": [float(i) for i in range(len(losses))], "log_loss": losses}
    vlist = parse_variants("ours,fd", [1e-1, 1e-2], [])
    runs = {"ours": [run([1.0, 0.3, 0.1]), run([1.0, 0.9, 0.8])],
            "fd@0.1": [run([1.0, 0.5, 0.4]), run([1.0, 0.9, 0.15])],
            "fd@0.01": [run([1.0, 0.9, 0.9]), run([1.0, 0.9, 0.9])]}
    t = summarise(runs, vlist, resamples=100)
    assert t["L_min"] == 0.1 and t["threshold"] == 0.2
    assert t["variants"]["ours"]["success_times"] == [2.0, None]
    assert t["columns"]["FD*"]["variant"] == "fd@0.1"
    assert t["columns"]["FD*"]["median_success_time"] == 2.0
    assert t["columns"]["Ours"]["median_success_time"] == 2.0


def test_bench_on_the_disk_writes_the_tables(tmp_path):
    r = bench(DISK, DISK_PNG, tmp_path / "b", size="32x32", restarts=2, iters=6, variants="ours,fd@1e-2",
              backend="numpy", jobs=1, resamples=200)
    for name in ("table.md", "table.json", "convergence.png"):
        assert (tmp_path / "b" / name).stat().st_size > 0
    data = json.loads((tmp_path / "b" / "table.json").read_text())
    assert set(data["variants"]) == {"ours", "fd@0.01"}
    assert data["restarts"] == 2 and data["size"] == [32, 32]
    assert len(data["runs"]["ours"]) == 2
    md = (tmp_path / "b" / "table.md").read_text()
    assert "Scale: 32x32" in md and "FD*" in md
    assert r.table["threshold"] == 2 * r.table["L_min"]


def test_bench_command_line(tmp_path, capsys):
    rc = main(["bench", DISK, DISK_PNG, "--size", "16x16", "--restarts", "1", "--iters", "3",
               "--variants", "ours_norv", "--backend", "numpy", "--jobs", "1", "--quiet",
               "-o", str(tmp_path / "c")])
    assert rc == 0
    assert (tmp_path / "c" / "table.md").exists()


def test_bench_on_a_dask_local_cluster(tmp_path):
    import distributed  # a test dependency: fail, never skip
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp", host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        r = bench(DISK, DISK_PNG, tmp_path / "d", size="16x16", restarts=2, iters=3, variants="ours",
                  backend="numpy", dask=cluster.scheduler_address, resamples=50)
    assert len(r.runs["ours"]) == 2
    assert (tmp_path / "d" / "table.json").exists()
    assert all(run["iterations"] == 3 for run in r.runs["ours"])


def test_axis_program_matches_the_gradient_transform():
    from adelta.runtime.backend import EvalInputs
    from adelta.runtime.numpy import evaluate
    from adelta.evaluate.metric import adelta_program_with_axis
    from adelta.ir.ops import Op
    from adelta.transform.gradient import Wrt
    s = Shader.load(DISK)
    wrt = [Wrt(Op.PARAM, i) for i in range(s.layout.size)]
    ones = {c: np.ones((16, 20), np.float32) for c in "rgb"}
    inputs = EvalInputs(s.values(), s.uniforms(20, 16), seeds=ones)
    ref = evaluate(s.gradient_program(wrt, "adelta"), 20, 16, inputs)
    got = evaluate(adelta_program_with_axis(s.program, wrt), 20, 16, inputs)
    for w in wrt:
        assert np.array_equal(ref[w.name], got[w.name])
    assert set(np.unique(got["axis"])) <= {0.0, 1.0, 2.0}
    assert (got["axis"] != 2.0).any()


def test_forced_axis_gradients_agree_with_the_chosen_axis_where_it_is_chosen():
    """``gradient_program(..., axis=...)`` uses one axis's kernels at every
    pixel (the metric's LHS evaluates both and combines them by the rule's
    own choice, made before the jitter): where the per-pixel rule picks x
    the x-forced map equals its gradient, where it picks y the y-forced
    one, so the combination is the rule's map.  Alone a forced axis is
    worse (edges near-parallel to it): the disk's radius total is 6.7% low
    with x or y only at 64x64."""
    from adelta.runtime.backend import EvalInputs
    from adelta.runtime.numpy import evaluate
    from adelta.ir.ops import Op
    from adelta.transform.gradient import Wrt, gradient_program
    shader = Shader.load("corpus/disk.adsl")
    wrt = [Wrt(Op.PARAM, shader.layout.component("radius"))]
    w = h = 64
    seeds = {c: np.ones((h, w)) for c in "rgb"}
    inputs = EvalInputs(shader.values(), shader.uniforms(w, h), seeds=seeds)
    chosen = evaluate(gradient_program(shader.program, wrt, axis_output=True), w, h, inputs, dtype=np.float64)
    forced = {a: evaluate(gradient_program(shader.program, wrt, axis=a), w, h, inputs,
                          dtype=np.float64)[wrt[0].name] for a in "xy"}
    axis = chosen["axis"]
    assert (axis == 1.0).any() and (axis == 0.0).any()
    combined = np.where(axis == 1.0, forced["x"], np.where(axis == 0.0, forced["y"], 0.5 * (forced["x"] + forced["y"])))
    np.testing.assert_allclose(combined, chosen[wrt[0].name], rtol=1e-9, atol=1e-9)
    assert not np.allclose(forced["x"], chosen[wrt[0].name])
    with pytest.raises(ValueError):
        gradient_program(shader.program, wrt, axis="z")


@pytest.mark.parametrize("jobs,signum", [(1, signal.SIGINT), (2, signal.SIGINT), (2, signal.SIGTERM)])
def test_interrupted_bench_writes_the_finished_restarts(tmp_path, jobs, signum):
    """Issue 20 item 2: Ctrl-C (or SIGTERM) once restarts have finished (a
    progress line says so) exits 130 with the tables and the plot of the
    finished restarts, marked partial; the pool's workers do not run on."""
    out = tmp_path / "b"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "adelta.cli", "bench", DISK, DISK_PNG, "--size", "16x16",
                             "--restarts", "100", "--iters", "100", "--variants", "ours_norv", "--backend", "numpy",
                             "--jobs", str(jobs), "--resamples", "50", "-o", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)
    lines = []
    guard = threading.Timer(300, proc.kill)  # a hang guard only
    guard.start()
    try:
        for line in proc.stderr:
            lines.append(line)
            done = re.search(r"\((\d+)/100 restarts done\)", line)
            if done and int(done.group(1)) >= 1:
                break
        proc.send_signal(signum)
        stdout, err = proc.communicate(timeout=120)
    finally:
        guard.cancel()
        if proc.poll() is None:
            proc.kill()
    err = "".join(lines) + err
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted after" in err
    data = json.loads((out / "table.json").read_text())
    assert data["partial"] is True and 1 <= data["finished_restarts"] < data["planned_restarts"] == 100
    assert len(data["runs"]["ours_norv"]) == data["finished_restarts"]
    assert all(r["stopped"] != "interrupted" for r in data["runs"]["ours_norv"])
    assert "partial" in (out / "table.md").read_text() and "partial" in stdout
    assert (out / "convergence.png").stat().st_size > 0


def test_bench_with_an_unreachable_dask_scheduler_is_a_plain_error(tmp_path, capsys):
    """Issue 20 item 4: a closed port is an error naming the address (exit
    2), not an internal error after distributed's 30 s default."""
    with socket.socket() as sock:  # a port nothing listens on once closed
        sock.bind(("127.0.0.1", 0))
        address = f"tcp://127.0.0.1:{sock.getsockname()[1]}"
    rc = main(["bench", DISK, DISK_PNG, "--size", "16x16", "--restarts", "1", "--iters", "1", "--variants", "ours",
               "--backend", "numpy", "--dask", address, "-o", str(tmp_path / "d")])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert f"cannot reach the Dask scheduler at '{address}'" in err and "Traceback" not in err
    assert "internal error" not in err
    assert not (tmp_path / "d").exists()


def test_metric_of_a_ray_marched_shader():
    """The metric's jittered program is a rebuilt one, as the random
    variables' is: a fixed camera's ray origin lost its tags there too
    (issue 20 item 1's cause) and the metric crashed on every ray-marched
    corpus shader."""
    r = gradient_error(str(ROOT / "corpus" / "raymarch" / "sphere_march.adsl"), (16, 16), method="adelta",
                       samples_rhs=8, samples_lhs=2, backend="numpy")
    assert math.isfinite(r.error)
