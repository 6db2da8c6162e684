"""A fuzzed front end (issue "Robustness").

(a) Every well-typed program from ``strategies.programs()`` compiles, its
    IR verifies, and it renders finite values on the numpy backend in fp32
    and fp64; the two agree on every pixel where every discontinuous
    operation (comparisons, floor, fract, ..., the branch cut of atan) takes
    the same decision in both precisions ("away from discontinuities").
(b) Its Aδ gradient program (``Shader.grad``, numpy backend) verifies and
    is finite, for every parameter component, in fp32 and fp64; so is
    plain AD.
(c) Every mutated corpus file either compiles or fails through
    ``adelta.cli.main(["info", path])`` with exit status 2, a first stderr
    line ``PATH:LINE:COL: error: `` with LINE:COL inside the file (and the
    caret line showing that source line), or ``PATH: error: `` for a
    whole-file problem; never exit 1, never a traceback, never an uncaught
    exception.
(d) The OpenCL backend (PoCL, required: nothing is skipped) renders
    generated programs as the numpy backend does, to fp32 tolerance, on
    pixels where the two take the same discontinuous decisions.

Fast and stable: a few hundred examples in all, ``derandomize=True``,
``deadline=None``.
"""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import strategies as S
from adelta.api import Shader
from adelta.cli import main
from adelta.runtime.backend import EvalInputs
from adelta.runtime.numpy import evaluate
from adelta.ir.ops import DISCONTINUOUS, Op
from adelta.ir.program import Program
from adelta.ir.verify import verify

FUZZ = dict(deadline=None, derandomize=True, database=None,
            suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


# ---------------------------------------------------------------- helpers

def with_decisions(program: Program) -> tuple[Program, list[str]]:
    """``program`` with one extra output per discontinuous instruction (and
    per atan2, whose branch cut is a jump of 2 pi): the decisions a pixel
    takes."""
    extra = [(f"_d{k}", k) for k, ins in enumerate(program.instrs)
             if ins.op in DISCONTINUOUS or ins.op is Op.ATAN2]
    prog = Program(instrs=program.instrs, spans=program.spans, outputs=list(program.outputs) + extra,
                   names=program.names, meta=program.meta)
    return prog, [n for n, _ in extra]


def same_decisions(a: dict, b: dict, names: list[str]) -> np.ndarray:
    """Per pixel: every discontinuous operation decided alike in ``a`` and
    ``b`` (atan2 values within 1 of each other: on the same side of the cut)."""
    shape = next(iter(a.values())).shape
    ok = np.ones(shape, bool)
    for n in names:
        x, y = np.asarray(a[n]), np.asarray(b[n])
        if x.dtype.kind == "f" and y.dtype.kind == "f":
            same = np.abs(x.astype(np.float64) - y.astype(np.float64)) < 1.0 \
                if n in _ATAN2_NAMES else x.astype(np.float64) == y.astype(np.float64)
        else:
            same = x.astype(np.float64) == y.astype(np.float64)
        ok &= np.broadcast_to(same, shape)
    return ok


_ATAN2_NAMES: set[str] = set()


def decisions_program(shader: Shader) -> tuple[Program, list[str]]:
    prog, names = with_decisions(shader.program)
    for n in names:
        if shader.program.instrs[int(n[2:])].op is Op.ATAN2:
            _ATAN2_NAMES.add(n)
    return prog, names


def rgb(out: dict) -> np.ndarray:
    return np.stack([np.asarray(out[c], np.float64) for c in "rgb"], axis=-1)


def compile_generated(prog: S.GeneratedProgram) -> Shader:
    shader = Shader.from_source(prog.source, "generated.adsl")
    verify(shader.program)
    assert [p["name"] for p in shader.info()] == [p["name"] for p in prog.params]
    return shader


# ---------------------------------------------------------------- (a) forward

@settings(max_examples=80, **FUZZ)
@given(prog=S.programs(), size=S.sizes, data=st.data())
def test_generated_programs_compile_verify_and_render_finite(prog, size, data):
    check_forward(prog, size, data.draw(S.param_values(prog), label="params"))


def check_forward(prog: S.GeneratedProgram, size, params) -> float:
    """(a) for one program; returns the fraction of pixels away from
    discontinuities."""
    shader = compile_generated(prog)
    values = shader.values(params)
    w, h = size
    img32 = shader.render(size, values, backend="numpy")
    img64 = shader.render(size, values, backend="numpy", fp64=True)
    assert img32.shape == img64.shape == (h, w, 3)
    assert np.isfinite(img32).all(), img32
    assert np.isfinite(img64).all(), img64

    # fp32 and fp64 agree where both precisions take the same branches
    dprog, names = decisions_program(shader)
    inputs = EvalInputs(params=values, uniforms=Shader.uniforms(w, h))
    out32 = evaluate(dprog, w, h, inputs, dtype=np.float32)
    out64 = evaluate(dprog, w, h, inputs, dtype=np.float64)
    away = same_decisions(out32, out64, names)
    c32, c64 = rgb(out32), rgb(out64)
    diff = np.abs(c32 - c64)[away]
    tol = 1e-4 * (1.0 + np.abs(c64[away]))
    assert np.all(diff <= tol), (float(diff.max()), int(away.sum()))
    return float(away.mean())


# ---------------------------------------------------------------- (b) gradients

@settings(max_examples=40, **FUZZ)
@given(prog=S.programs(), size=S.sizes, data=st.data())
def test_generated_programs_have_finite_gradients(prog, size, data):
    check_gradients(prog, size, data.draw(S.param_values(prog), label="params"))


def check_gradients(prog: S.GeneratedProgram, size, params) -> None:
    shader = compile_generated(prog)
    values = shader.values(params)
    w, h = size
    comps = prog.components()
    for comp in comps:
        for method in ("adelta", "ad"):
            for fp64 in (False, True):
                g = shader.grad(size, comp, values, method=method, backend="numpy", fp64=fp64)
                assert g.shape == (h, w)
                assert np.isfinite(g).all(), (comp, method, fp64, g)
    # the gradient programs themselves are well formed
    from adelta.transform.gradient import Wrt
    wrt = [Wrt(Op.PARAM, i) for i in range(shader.layout.size)]
    verify(shader.gradient_program(wrt, "adelta"), stage="gradient")


# ---------------------------------------------------------------- (c) mutations

PY_ONLY_LINE_BREAKS = S.PY_ONLY_LINE_BREAKS
LOCATED = re.compile(r"^(?P<path>.+?):(?P<line>\d+):(?P<col>\d+): error: ")


def check_cli_outcome(path: str, data: bytes, argv: list[str]) -> str:
    """Run the CLI in process on ``path`` (holding ``data``); return
    'compiled' or 'located' and assert everything the contract says about
    errors (benchmarks/fuzz_frontend.py classifies outcomes by the same rules)."""
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        code = main(argv)
    text = err.getvalue()
    assert "Traceback" not in text, text
    assert code in (0, 2), f"exit {code}: {text}"
    if code == 0:
        return "compiled"
    # split on "\n" only: str.splitlines() also breaks at \x0b, \x0c, \x1c-\x1e, \x85, U+2028
    err_lines = text.split("\n")
    first = err_lines[0]
    m = LOCATED.match(first)
    if m and m.group("path") == path:
        line, col = int(m.group("line")), int(m.group("col"))
        src = data.decode("utf-8", errors="replace")
        lines = S.source_lines(data)
        assert 1 <= line <= len(lines), f"line {line} outside the file ({len(lines)} lines): {text}"
        the_line = lines[line - 1]
        assert 1 <= col <= len(the_line) + 1, f"column {col} outside line {line} {the_line!r}: {text}"
        shown = err_lines[1:2]
        # Known bug (test_caret_line_with_form_feed_is_the_located_line below):
        # the caret line is looked up with str.splitlines(), which also breaks
        # at these characters; the location itself is checked above.
        if the_line.strip() and shown and not any(c in src for c in PY_ONLY_LINE_BREAKS):
            assert shown[0] == "  " + the_line.expandtabs(1), \
                f"caret line is not line {line} {the_line!r}: {text}"
        return "located"
    assert first.startswith(f"{path}: error: "), f"unlocated error: {text}"
    return "located"


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


@settings(max_examples=200, **FUZZ)
@given(mut=S.corpus_mutations())
def test_mutated_corpus_files_compile_or_fail_located(workdir, mut):
    path = workdir / mut.corpus
    path.write_bytes(mut.data)
    check_cli_outcome(str(path), mut.data, ["info", str(path)])


@settings(max_examples=40, **FUZZ)
@given(mut=S.program_mutations())
def test_mutated_generated_programs_compile_or_fail_located(workdir, mut):
    path = workdir / "generated.adsl"
    path.write_bytes(mut.data)
    check_cli_outcome(str(path), mut.data, ["compile", str(path), "--emit", "ir"])


def test_unmutated_corpus_files_compile(workdir):
    for f in S.CORPUS_FILES:
        assert check_cli_outcome(str(f), f.read_bytes(), ["info", str(f)]) == "compiled"


# ---------------------------------------------------------------- (d) OpenCL

@pytest.fixture(scope="module")
def opencl():
    from adelta.api import get_backend
    return get_backend("opencl")  # PoCL is required: fail, never skip


@settings(max_examples=20, **FUZZ)
@given(prog=S.programs(), size=S.sizes, data=st.data())
def test_opencl_renders_generated_programs_as_numpy(opencl, prog, size, data):
    check_opencl(opencl, prog, size, data.draw(S.param_values(prog), label="params"))


def check_opencl(opencl, prog: S.GeneratedProgram, size, params) -> None:
    shader = compile_generated(prog)
    values = shader.values(params)
    w, h = size
    ref = shader.render(size, values, backend="numpy")
    got = shader.render(size, values, backend="opencl")
    assert np.isfinite(got).all(), got
    # decisions of both backends, to compare only pixels on the same branches
    dprog, names = decisions_program(shader)
    inputs = EvalInputs(params=values, uniforms=Shader.uniforms(w, h))
    out_np = evaluate(dprog, w, h, inputs, dtype=np.float32)
    out_cl = opencl.evaluate(dprog, w, h, inputs, dtype=np.float32)
    away = same_decisions(out_np, out_cl, names)[::-1]  # images are top row first
    diff = np.abs(ref.astype(np.float64) - got)[away]
    tol = 1e-4 * (1.0 + np.abs(ref[away]))
    assert np.all(diff <= tol), (float(diff.max()), int(away.sum()))
    # and most pixels take the same branches
    assert away.mean() >= 0.5 or away.size < 8, away


# ---------------------------------------------------------------- bugs found by fuzzing
# Each is a minimal reproducer of a bug the fuzzing found, kept as a
# regression test now that it is fixed.

MAIN = "void mainImage(out vec4 fragColor, in vec2 fragCoord) {\n"


def run_info(path: Path) -> tuple[int, str]:
    """``adelta info PATH`` in process; (exit status, stderr)."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["info", str(path)])
    return code, err.getvalue()


# A safety net against a hang only, far above what any reproducer takes: the
# compiler's budgets count work (IR instructions built, macro tokens
# expanded), so each reproducer stops after the same amount of work on any
# machine, however loaded; no test's outcome depends on this limit.
LIMIT_S = 900.0


def run_info_limited(path: Path, seconds: float = LIMIT_S, memory: int = 1 << 30) -> tuple[int | None, str]:
    """``adelta info PATH`` in a child process with a time limit and an
    address-space limit, for reproducers that would otherwise run for
    minutes and take the machine's memory; (exit status or None when it ran
    past ``seconds``, stderr)."""
    import os
    import resource
    import subprocess
    import sys

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (memory, memory))

    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    env.pop("ADELTA_DEBUG", None)
    try:
        proc = subprocess.run([sys.executable, "-m", "adelta.cli", "info", str(path)], capture_output=True,
                              text=True, timeout=seconds, preexec_fn=limit, env=env,
                              cwd=str(Path(__file__).resolve().parent.parent))
    except subprocess.TimeoutExpired:
        return None, ""
    return proc.returncode, proc.stderr


def test_limited_runner_compiles_a_corpus_file():
    """The harness of the budget reproducers below works (so that their
    failures are the bugs', not the harness's)."""
    code, err = run_info_limited(S.CORPUS_DIR / "disk.adsl")
    assert code == 0, err


def assert_located(path: Path, code, err: str, line: int | None = None):
    assert code == 2, (code, err)
    first = err.split("\n")[0]
    assert first.startswith(f"{path}:"), err
    if line is not None:
        assert first.startswith(f"{path}:{line}:"), err
    assert "Traceback" not in err





@pytest.mark.parametrize("brk", ["\f", "\v", "\x1c", "\u2028"], ids=["ff", "vt", "fs", "u2028"])
def test_caret_line_with_form_feed_is_the_located_line(tmp_path, brk):
    path = tmp_path / "ff.adsl"
    path.write_text(f"param float r = 0.5;\n// page{brk}break\n" + MAIN + "  fragColor = vec4(q);\n}\n")
    code, err = run_info(path)
    assert_located(path, code, err, line=4)
    assert err.split("\n")[1] == "    fragColor = vec4(q);", err


@pytest.mark.parametrize("char", ["\x01", "\x1b", "\x80", "\u200b"], ids=["soh", "esc", "c1", "zwsp"])
def test_unexpected_character_message_is_printable(tmp_path, char):
    path = tmp_path / "ctl.adsl"
    path.write_text(MAIN + f"  fragColor = vec4(1.0);{char}\n}}\n")
    code, err = run_info(path)
    assert_located(path, code, err, line=2)
    assert err.split("\n")[0].isprintable(), repr(err)


LONG_PROGRAMS = {
    "sum_of_600_terms": MAIN + "  float x = " + " + ".join(["fragCoord.x"] * 600) + ";\n  fragColor = vec4(x);\n}\n",
    "600_chained_ternaries": MAIN + "  float x = " + " ".join(f"fragCoord.x < {i}.0 ? {i}.0 :" for i in range(600))
                             + " 0.0;\n  fragColor = vec4(x);\n}\n",
    "600_else_ifs": MAIN + "  float x = 1.0;\n  " + " else ".join(f"if (fragCoord.x < {i}.0) x = {i}.0;"
                                                                  for i in range(600)) + "\n  fragColor = vec4(x);\n}\n",
    "600_nested_blocks": MAIN + "  float x = 1.0;\n" + "{" * 600 + "x += 1.0;" + "}" * 600 + "\n  fragColor = vec4(x);\n}\n",
}


@pytest.mark.parametrize("name", sorted(LONG_PROGRAMS))
def test_long_flat_programs_compile(tmp_path, name):
    path = tmp_path / f"{name}.adsl"
    path.write_text(LONG_PROGRAMS[name])
    code, err = run_info(path)
    assert code == 0, err


def test_too_deeply_nested_program_error_names_the_file(tmp_path):
    path = tmp_path / "deep.adsl"
    path.write_text(MAIN + "  float x = 1.0;\n" + "{" * 5000 + "x += 1.0;" + "}" * 5000 + "\n  fragColor = vec4(x);\n}\n")
    code, err = run_info(path)
    assert code == 0 or err.startswith(f"{path}:"), err


OVER_BUDGET = {
    # each compiles for minutes (or forever) and grows memory instead of a
    # located error; run in a child process with time and memory limits
    "huge_local_array": MAIN + "  float a[100000000];\n  fragColor = vec4(a[0]);\n}\n",
    "nested_loops_16M_iterations": MAIN + "  float x = 0.0;\n  for (int i = 0; i < 4000; i++)\n"
                                   "    for (int j = 0; j < 4000; j++) x += fragCoord.x;\n  fragColor = vec4(x);\n}\n",
    "exponential_inlining": "float f0(float x) { return x; }\n"
                            + "".join(f"float f{i}(float x) {{ return f{i - 1}(x) + f{i - 1}(x * 0.5); }}\n"
                                      for i in range(1, 40))
                            + MAIN + "  fragColor = vec4(f39(fragCoord.x));\n}\n",
}


@pytest.mark.parametrize("name", sorted(OVER_BUDGET))
def test_compile_budget_gives_a_located_error(tmp_path, name):
    path = tmp_path / f"{name}.adsl"
    path.write_text(OVER_BUDGET[name])
    code, err = run_info_limited(path)
    assert code is not None, f"still compiling after {LIMIT_S:g} s (the safety net: a hang)"
    assert code == 0 or err.startswith(f"{path}:"), err
    if name != "huge_local_array":
        assert code == 2 and "exceeds the compile budget" in err, err


def test_compile_budget_counts_work_not_seconds(monkeypatch, tmp_path):
    """The budget is a count of IR instructions requested while lowering
    (``Builder.work``), so the error is the same on any machine: with the
    budget set to 3000 the nested-loop reproducer stops at the same place,
    naming the budget, every time; a program under the budget reports the
    work it used."""
    from adelta.diagnostics import AdeltaError
    from adelta.parser import parse_file
    from adelta.sema import lower

    path = tmp_path / "loops.adsl"
    path.write_text(OVER_BUDGET["nested_loops_16M_iterations"])
    monkeypatch.setattr(lower, "MAX_WORK", 3000)
    messages = []
    for _ in range(2):
        with pytest.raises(AdeltaError) as info:
            lower.elaborate(parse_file(str(path)))
        messages.append(info.value.format())
    assert messages[0] == messages[1]
    first = messages[0].split("\n")[0]
    assert first.startswith(f"{path}:4:"), first
    assert "exceeds the compile budget" in first and "more than 3000 IR instructions" in first, first

    small = tmp_path / "small.adsl"
    small.write_text(MAIN + "  float x = 0.0;\n  for (int i = 0; i < 40; i++) x += fragCoord.x;\n"
                     "  fragColor = vec4(x);\n}\n")
    work = lower.elaborate(parse_file(str(small))).work
    assert 0 < work <= 3000
    assert lower.elaborate(parse_file(str(small))).work == work


def test_corpus_shaders_are_well_under_the_compile_budget():
    """Legitimate shaders use a small fraction of the budget (the largest,
    raymarch/siggraph_logo, about an eighth), so it can stop pathological
    programs early without refusing real ones."""
    from adelta.parser import parse_file
    from adelta.sema.lower import MAX_WORK, elaborate

    used = {p.relative_to(S.CORPUS_DIR).as_posix(): elaborate(parse_file(str(p))).work
            for p in sorted(S.CORPUS_DIR.rglob("*.adsl"))}
    for name in ("celtic_knot.adsl", "tf_logo_cast.adsl", "raymarch/siggraph_logo.adsl"):
        assert name in used
    print("compile budget used:", used)
    assert max(used.values()) < MAX_WORK / 4, used


def test_macro_expansion_bomb_gives_a_located_error(tmp_path):
    path = tmp_path / "bomb.adsl"
    path.write_text("#define A0 x\n" + "".join(f"#define A{i} A{i - 1}+A{i - 1}\n" for i in range(1, 40))
                    + MAIN + "  float x = 1.0;\n  x = A39;\n  fragColor = vec4(x);\n}\n")
    code, err = run_info_limited(path)
    assert code is not None, f"still expanding after {LIMIT_S:g} s"
    assert_located(path, code, err)


def test_negative_shift_in_if_directive_is_not_an_internal_error(tmp_path):
    path = tmp_path / "shift.adsl"
    path.write_text("#if 1 << -1\n#endif\n" + MAIN + "  fragColor = vec4(1.0);\n}\n")
    code, err = run_info(path)
    assert code in (0, 2), err
    if code == 2:
        assert_located(path, code, err, line=1)


@pytest.mark.parametrize("where", ["code", "if_directive"])
def test_integer_literal_with_5000_digits_is_a_located_error(tmp_path, where):
    path = tmp_path / "digits.adsl"
    digits = "1" * 5000
    if where == "code":
        path.write_text(MAIN + f"  int a = {digits};\n  fragColor = vec4(float(a));\n}}\n")
        line = 2
    else:
        path.write_text(f"#if {digits}\n#endif\n" + MAIN + "  fragColor = vec4(1.0);\n}\n")
        line = 1
    code, err = run_info(path)
    assert_located(path, code, err, line=line)


@pytest.mark.parametrize("init", ["0.0 / 0.0", "1.0 / 0.0", "1e99999"], ids=["nan", "inf", "overflow"])
def test_non_finite_parameter_initial_value_is_an_error(tmp_path, init):
    path = tmp_path / "nan.adsl"
    path.write_text(f"param float r = {init} in [0.0, 1.0];\n" + MAIN + "  fragColor = vec4(r);\n}\n")
    code, err = run_info(path)
    assert_located(path, code, err, line=1)


def test_function_named_like_a_parameter_is_a_redefinition(tmp_path):
    path = tmp_path / "dup.adsl"
    path.write_text("param float f = 0.5;\nfloat f(float x) { return x; }\n" + MAIN
                    + "  fragColor = vec4(f);\n}\n")
    code, err = run_info(path)
    assert_located(path, code, err, line=2)
    assert "redefinition" in err or "already" in err, err
