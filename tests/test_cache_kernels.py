"""The kernel cache (issue 23, item 3): kernels do not depend on parameter
ranges or initial values, so that editing those reuses the cache; a cold
build estimated to be slow is announced once, before it starts, and a
cached one is not.  No timings: the tests count builds and notices, and
the announcement rule counts kernels and characters."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from adelta.api import Shader
from adelta.emit.opencl import emit_source
from adelta.ir.ops import Op
from adelta.runtime import notices
from adelta.runtime.backend import EvalInputs
from adelta.runtime.kernel_cache import NOTICE_SECONDS, BuiltMarks, estimated_build_seconds
from adelta.runtime.opencl import OpenCLRuntime
from adelta.transform.gradient import Wrt

ROOT = Path(__file__).resolve().parents[1]
NOTICE = "building kernels for"
# every corpus shader but the two long ray marches (their gradients take
# seconds each to emit; their parameters are declared as the others')
SHADERS = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "corpus").rglob("*.adsl")
                 if p.stem not in ("tf_logo_march", "siggraph_logo"))
_RANGE = re.compile(r"in \[\s*([-+0-9.e]+)\s*,\s*([-+0-9.e]+)\s*\]")
_FLOAT_INIT = re.compile(r"(param\s+float\s+\w+\s*=\s*)([-+]?[0-9.]+(?:e[-+]?\d+)?)\b")


def edited(text: str) -> str:
    """Every range widened (its low end below zero: a negation to fold) and
    every scalar initial value moved, the code untouched."""
    def widen(m):
        lo, hi = float(m.group(1)), float(m.group(2))
        return f"in [{lo - 0.25 * (hi - lo) - 0.125:.6g}, {hi + 0.5 * (hi - lo):.6g}]"
    out = _FLOAT_INIT.sub(lambda m: m.group(1) + f"{float(m.group(2)) * 0.9 + 0.01:.6g}", _RANGE.sub(widen, text))
    assert out != text
    return out


def kernels(shader: Shader) -> tuple[str, str]:
    every = [Wrt(Op.PARAM, i) for i in range(shader.layout.size)]
    return (emit_source(shader.program, "forward"),
            emit_source(shader.gradient_program(every, "adelta", random_vars=True), "gradient"))


@pytest.mark.parametrize("path", SHADERS)
def test_kernels_do_not_depend_on_parameter_ranges_or_initial_values(path):
    text = (ROOT / path).read_text()
    original, changed = Shader.from_source(text, path), Shader.from_source(edited(text), path)
    assert [p.init for p in original.params] != [p.init for p in changed.params] or \
        [(p.lo, p.hi) for p in original.params] != [(p.lo, p.hi) for p in changed.params]
    assert changed.program.instrs == original.program.instrs
    assert kernels(changed) == kernels(original)


def test_editing_a_range_or_initial_value_builds_no_kernel():
    runtime = OpenCLRuntime()
    path = "corpus/raymarch/sphere_march.adsl"   # an initial value moved its constants before
    text = (ROOT / path).read_text()

    def render(shader):
        inputs = EvalInputs(shader.values(), shader.uniforms(8, 8))
        return runtime.evaluate(shader.program, 8, 8, inputs, outputs=["r", "g", "b"])

    render(Shader.from_source(text, path))
    builds = runtime.builds
    assert builds >= 1
    render(Shader.from_source(edited(text), path))
    assert runtime.builds == builds


@pytest.fixture
def heard():
    """The notices the runtime gives while the test runs."""
    got = []
    notices.listeners.append(got.append)
    yield got
    notices.listeners.remove(got.append)


def _fresh_marks(runtime, where):
    """The runtime, told that nothing is in the on-disk cache yet (PoCL's
    own cache still answers, so the builds are quick)."""
    runtime.built = BuiltMarks(where, runtime.built.identity)
    return runtime


def test_a_slow_cold_build_is_announced_before_it_starts_and_a_cached_one_is_not(tmp_path, heard):
    shader = Shader.load("corpus/disk.adsl")
    inputs = EvalInputs(shader.values(), shader.uniforms(8, 8), seeds={c: np.ones((8, 8)) for c in "rgb"})
    gradient = shader.gradient_program([Wrt(Op.PARAM, i) for i in range(shader.layout.size)], "adelta")
    runtime = _fresh_marks(OpenCLRuntime(), tmp_path)
    runtime.evaluate(shader.program, 8, 8, inputs)          # one small kernel: under the estimate's bar
    assert heard == [] and runtime.builds >= 1
    builds = runtime.builds
    seen_at_notice = []
    heard_before = notices.listeners.copy()
    notices.listeners.append(lambda n: seen_at_notice.append(runtime.builds))
    try:
        runtime.evaluate(gradient, 8, 8, inputs, reduce=True)   # eager and edge kernels: announced
    finally:
        notices.listeners[:] = heard_before
    assert len(heard) == 1 and heard[0].kernels >= 2 and heard[0].estimate_s >= NOTICE_SECONDS
    assert seen_at_notice == [builds]                       # before the first of its builds
    runtime.evaluate(gradient, 8, 8, inputs, reduce=True)
    again = _fresh_marks(OpenCLRuntime(), tmp_path)         # another process, the same cache
    again.evaluate(gradient, 8, 8, inputs, reduce=True)
    assert len(heard) == 1 and again.builds >= 1


def test_the_build_estimate_counts_kernels_and_characters():
    assert estimated_build_seconds([]) == 0
    small, large = "k" * 10_000, "k" * 1_000_000
    assert estimated_build_seconds([small]) < NOTICE_SECONDS <= estimated_build_seconds([large])
    assert estimated_build_seconds([small, small]) >= NOTICE_SECONDS


def _render(cache: Path, *extra) -> subprocess.CompletedProcess:
    env = dict(os.environ, POCL_CACHE_DIR=str(cache), PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "adelta.cli", "render", "corpus/raymarch/sphere_march.adsl",
                           "--size", "8x8", "-o", str(cache.parent / "out.png"), *extra],
                          capture_output=True, text=True, cwd=ROOT, env=env, timeout=600)


def test_render_says_it_is_building_kernels_on_a_cold_cache_only(tmp_path):
    cold = _render(tmp_path / "cache")
    assert cold.returncode == 0, cold.stderr
    assert cold.stderr.count(NOTICE) == 1
    assert "corpus/raymarch/sphere_march.adsl (first time; cached after)" in cold.stderr
    warm = _render(tmp_path / "cache")
    assert warm.returncode == 0 and NOTICE not in warm.stderr
    quiet = _render(tmp_path / "other cache", "--quiet")
    assert quiet.returncode == 0 and NOTICE not in quiet.stderr
