"""``adelta metric`` (issue 20, item 11): non-finite parameters are errors,
--json is strict JSON with a standard error, progress goes to stderr
(--quiet silences it), the standard error shrinks with more samples.

Numpy backend, tiny sizes and sample counts.
"""

from __future__ import annotations

import io
import subprocess
import sys
import json
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np
import pytest

from adelta.cli import main
from adelta.evaluate.metric import DEFAULT_SAMPLES_LHS, DEFAULT_SAMPLES_RHS, gradient_error

ROOT = Path(__file__).resolve().parent.parent
DISK = str(ROOT / "corpus" / "disk.adsl")
HELDOUT_DISK = str(ROOT / "benchmarks" / "heldout" / "disk.adsl")
TINY = ["--size", "12x12", "--samples-rhs", "24", "--samples-lhs", "6", "--backend", "numpy"]


def run(argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


def strict_json(text: str):
    def reject(name):
        raise ValueError(f"not JSON: {name}")
    return json.loads(text, parse_constant=reject)


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity", "1e999"])
def test_metric_non_finite_params_are_an_error_naming_the_key(tmp_path, literal):
    params = tmp_path / "p.json"
    params.write_text('{"radius": %s}' % literal)
    for extra in ([], ["--json"]):
        code, out, err = run(["metric", DISK, "--params", str(params)] + TINY + extra)
        assert code == 2, (code, out, err)
        assert out == ""
        assert err.startswith(f"{params}: error: parameter 'radius'"), err
        assert "Traceback" not in err


def test_metric_api_rejects_non_finite_parameters():
    from adelta.diagnostics import AdeltaError
    with pytest.raises(AdeltaError, match="radius"):
        gradient_error(DISK, (8, 8), params={"radius": float("nan")}, samples_rhs=2, samples_lhs=2,
                       backend="numpy")


def test_metric_of_a_shader_that_renders_nan_is_an_error_not_nan(tmp_path):
    shader = tmp_path / "nan.adsl"
    shader.write_text("param float r = 0.5 in [0.0, 1.0];\n"
                      "void mainImage(out vec4 fragColor, in vec2 fragCoord) {\n"
                      "  float v = fragCoord.x < 4.0 ? sqrt(-r) : r;\n"
                      "  fragColor = vec4(v, v, v, 1.0);\n}\n")
    for extra in ([], ["--json"]):
        code, out, err = run(["metric", str(shader)] + TINY + extra)
        assert code == 2, (code, out, err)
        assert out == "" and "nan" not in out.lower()
        assert "not finite" in err and "pixels" in err, err


def test_metric_json_is_strict_and_has_a_standard_error():
    code, out, err = run(["metric", DISK] + TINY + ["--method", "fd", "--step", "1e-1,1e-2", "--json",
                                                    "--quiet"])
    assert code == 0, err
    data = strict_json(out)
    assert data["error"] > 0
    assert data["standard_error"] > 0
    assert set(data["standard_errors_by_step"]) == {"0.1", "0.01"}
    assert all(v > 0 for v in data["standard_errors_by_step"].values())
    assert err == ""  # --quiet


def test_metric_human_output_shows_the_standard_error():
    code, out, err = run(["metric", DISK] + TINY + ["--quiet"])
    assert code == 0, err
    assert out.startswith("method adelta: error ") and "+-" in out and "standard error" in out, out


def test_metric_prints_progress_on_stderr_unless_quiet():
    code, out, err = run(["metric", DISK] + TINY + ["--json"])
    assert code == 0
    strict_json(out)
    lines = [ln for ln in err.splitlines() if ln.startswith("adelta metric:")]
    assert any(" rhs " in ln for ln in lines) and any(" lhs " in ln for ln in lines), err
    assert lines[-1].startswith("adelta metric: lhs 100%"), lines


def test_metric_standard_error_shrinks_with_more_samples():
    kw = dict(method="adelta", backend="numpy", seed=3)
    few = gradient_error(DISK, (16, 16), samples_rhs=40, samples_lhs=10, **kw)
    many = gradient_error(DISK, (16, 16), samples_rhs=640, samples_lhs=160, **kw)
    assert few.standard_error is not None and many.standard_error is not None
    # 16x the samples: about a quarter of the standard error
    assert many.standard_error < 0.5 * few.standard_error, (few.standard_error, many.standard_error)


def test_metric_one_sample_has_no_standard_error_and_says_so():
    r = gradient_error(DISK, (8, 8), samples_rhs=1, samples_lhs=1, backend="numpy")
    assert r.standard_error is None
    data = r.to_json()
    json.dumps(data, allow_nan=False)
    assert data["standard_error"] is None


def test_metric_defaults_are_the_documented_ones():
    """The command's defaults are the module's (not the paper's 100000 /
    10000, which run for many minutes with no result)."""
    from adelta.cli.parser import build_parser
    args = build_parser().parse_args(["metric", DISK, "--size", "8x8"])
    assert args.samples_rhs is None and args.samples_lhs is None
    assert (DEFAULT_SAMPLES_RHS, DEFAULT_SAMPLES_LHS) == (8000, 800)


def test_metric_ranks_ours_below_fd_on_the_heldout_disk_beyond_the_standard_errors():
    """On a disk not used while developing (benchmarks/heldout/disk.adsl),
    ours is below FD at its default step by more than two standard errors
    of each, at small counts (the defaults are checked at 64x64 in
    docs/results.md)."""
    kw = dict(backend="numpy", samples_rhs=300, samples_lhs=60, seed=0)
    ours = gradient_error(HELDOUT_DISK, (24, 24), method="adelta", **kw)
    fd = gradient_error(HELDOUT_DISK, (24, 24), method="fd", **kw)
    assert ours.error + 2 * ours.standard_error < fd.error - 2 * fd.standard_error, (ours, fd)


def test_metric_with_random_variables_measures_the_gradient_of_the_noise_averaged_image():
    """--random-vars: both sides average over the random variables' noise,
    so the rv gradient matches its own right-hand side far better than the
    sharp image's, and the sharp gradient does not match the blurred RHS
    (at a scale of 0.3 of each range the two images differ visibly).
    The scales used are reported."""
    kw = dict(samples_rhs=400, samples_lhs=80, backend="numpy", keep_maps=True)
    sharp = gradient_error(DISK, (32, 32), **kw)
    noisy = gradient_error(DISK, (32, 32), random_vars=True, rv_scale=0.3, **kw)
    assert noisy.rv_scales and set(noisy.rv_scales) == {"center.x", "center.y", "radius"}
    assert sharp.rv_scales is None and "rv_scales" not in sharp.to_json()
    assert noisy.error < 0.75 * np.abs(noisy.lhs - sharp.rhs).mean()
    assert noisy.error < 0.75 * np.abs(sharp.lhs - noisy.rhs).mean()


@pytest.mark.parametrize("command", ["grad", "metric"])
def test_rv_scale_without_random_vars_is_refused(command, tmp_path):
    """An option that would change nothing is an error, not ignored."""
    extra = ["--param", "radius", "-o", str(tmp_path / "g.npy")] if command == "grad" else []
    r = subprocess.run([sys.executable, "-m", "adelta.cli", command, str(DISK), "--size", "8x8",
                        "--rv-scale", "0.1", *extra], capture_output=True, text=True)
    assert r.returncode == 2 and "add --random-vars" in r.stderr and "Traceback" not in r.stderr
