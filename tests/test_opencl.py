"""The OpenCL backend computes what the numpy reference computes.

Every op of the IR (a key-set test fails if the emitter lacks one), on edge
values, through the three code paths a value can take (per-lane vectors,
per-work-item scalars, scalars broadcast into vectors); hand-built programs
(a disk, noise, uniforms, scales, gradient programs with ``nb`` and seeds,
per pixel and summed, both ``nb`` strategies, widths not divisible by the
vector width, fp64); and random well-typed programs from hypothesis: those
made only of exactly rounded ops must match the reference bit for bit, and
in programs with transcendental ops every instruction must match the
reference op applied to OpenCL's own operand values.

pyopencl is imported unconditionally and the runtime is built without a
skip: without PoCL these tests fail.
"""

from __future__ import annotations

import os
import shutil
import zlib

import numpy as np
import pyopencl  # noqa: F401  (must be installed: fail, never skip)
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from adelta.diagnostics import AdeltaError, SourceFile, Span
from adelta.emit.clike import EmitError
from adelta.runtime.backend import EvalInputs
from adelta.runtime.numpy import evaluate
from adelta.emit.opencl import OpenCLEmitter, emit_source
from adelta.ir.ops import LEAVES, OPS, Op
from adelta.ir.program import Builder, Program, const_attr_value
from adelta.runtime import opencl as runtime_module
from adelta.runtime.opencl import OpenCLRuntime, configure_pocl_cache

INT_MIN, INT_MAX = -2**31, 2**31 - 1
F32_BELOW_2_31 = 2147483520.0    # the largest float32 below 2**31

EXACT_OPS = frozenset({
    Op.ADD, Op.SUB, Op.MUL, Op.DIV, Op.NEG, Op.SQRT, Op.RSQRT, Op.ABS, Op.MIN, Op.MAX,
    Op.FLOOR, Op.CEIL, Op.ROUND, Op.TRUNC, Op.SIGN, Op.FTOI, Op.LT, Op.LE, Op.GT, Op.GE,
    Op.EQ, Op.NE, Op.AND, Op.OR, Op.XOR, Op.NOT, Op.SELECT, Op.ITOF, Op.BTOF, Op.BTOI,
    Op.IMOD, Op.BITAND, Op.BITOR, Op.BITXOR, Op.BITNOT, Op.SHL, Op.SHR})
COMPUTED_OPS = [op for op in OPS if op not in LEAVES and op is not Op.NB]
HYPOTHESIS_EXAMPLES = int(os.environ.get("ADELTA_HYPOTHESIS_EXAMPLES", "30"))


@pytest.fixture(scope="module")
def runtime() -> OpenCLRuntime:
    return OpenCLRuntime()


@pytest.fixture(scope="module")
def runtime8() -> OpenCLRuntime:
    return OpenCLRuntime(vector_width=8)


@pytest.fixture(scope="module")
def runtime4() -> OpenCLRuntime:
    return OpenCLRuntime(vector_width=4, local_size=(2, 2), rows_per_item=3)


@pytest.fixture(scope="module")
def recompute_runtime() -> OpenCLRuntime:
    return OpenCLRuntime(vector_width=8, strategy="recompute")


# ---------------------------------------------------------------- comparing

def tolerances(dtype) -> tuple[float, float]:
    return (1e-5, 1e-5) if np.dtype(dtype) == np.float32 else (1e-12, 1e-12)


def same_bits(expected: np.ndarray, actual: np.ndarray) -> np.ndarray:
    """Per element: equal values (signed zeros distinguished) or both NaN."""
    expected, actual = np.asarray(expected), np.asarray(actual)
    if expected.dtype.kind != "f":
        return expected == actual
    both_nan = np.isnan(expected) & np.isnan(actual)
    return both_nan | ((expected == actual) & (np.signbit(expected) == np.signbit(actual)))


def close(expected: np.ndarray, actual: np.ndarray, dtype) -> np.ndarray:
    """Per element: within tolerance, both NaN, or both past overflow."""
    rtol, atol = tolerances(dtype)
    with np.errstate(all="ignore"):
        near = np.isclose(actual, expected, rtol=rtol, atol=atol)
        huge = np.finfo(dtype).max / 8
        overflow = (np.abs(expected) > huge) & (np.abs(actual) > huge) & \
            (np.sign(expected) == np.sign(actual))
    return near | (np.isnan(expected) & np.isnan(actual)) | overflow


def assert_matches(expected: dict, actual: dict, dtype, exact: bool, where=None) -> None:
    assert set(actual) == set(expected)
    for name, want in expected.items():
        got = actual[name]
        assert got.shape == want.shape and got.dtype == want.dtype, name
        ok = same_bits(want, got) if exact or want.dtype.kind != "f" else close(want, got, dtype)
        if where is not None:
            ok = ok | ~where
        bad = np.argwhere(~ok)
        assert bad.size == 0, (f"{name}: {len(bad)} pixels differ, first at {tuple(bad[0])}: "
                               f"numpy {want[tuple(bad[0])]!r}, OpenCL {got[tuple(bad[0])]!r}")


def both(runtime, program, width, height, inputs, dtype=np.float32, exact=False, **kw):
    expected = evaluate(program, width, height, inputs, dtype=dtype, outputs=kw.get("outputs"))
    actual = runtime.evaluate(program, width, height, inputs, dtype=dtype, **kw)
    assert_matches(expected, actual, dtype, exact)
    return expected, actual


# ---------------------------------------------------------------- the op table

def test_emitter_handles_exactly_the_op_table():
    assert OpenCLEmitter.handled_ops() == frozenset(OPS)


def test_an_op_without_spelling_fails_by_name():
    class Partial(OpenCLEmitter):
        OP_SPELLING = {op: s for op, s in OpenCLEmitter.OP_SPELLING.items() if op is not Op.SIN}

    b = Builder()
    b.span = Span(SourceFile("disk.adsl", "x\ny\nfloat s = sin(t);\n"), 3, 11)
    b.output("s", b.op(Op.SIN, b.leaf(Op.COORD, 0)))
    with pytest.raises(EmitError) as info:
        Partial().emit(b.program)
    text = str(info.value)
    assert "'sin'" in text and "(f) -> f" in text and "disk.adsl:3:11" in text


EDGE_FLOATS = [0.0, -0.0, 0.5, -0.5, 1.0, -1.0, 1.5, -2.5, 2.5, 0.25, 0.75, 3.7, -3.7, 0.1,
               1e-3, 7.0, 10.0, -10.0, 100.0, 1e30, -1e30, np.inf, -np.inf, np.nan,
               0.49999997, 8388609.0, 3.0, -0.9, 0.9, 31.0, 33.0, 2.0]
EDGE_INTS = [0, 1, -1, 2, -2, 3, -7, 7, 31, 32, 33, -33, 12345, INT_MAX, INT_MIN, INT_MIN + 1,
             1 << 20, -(1 << 20), 5, 100]
EDGE_BOOLS = [False, True]


def _edge_values(ir_type: str) -> list:
    return {"f": EDGE_FLOATS, "i": EDGE_INTS, "b": EDGE_BOOLS}[ir_type]


def _operand_types(op: Op) -> list[tuple[str, ...]]:
    info = OPS[op]
    if op is Op.SELECT:
        return [("b", t, t) for t in "fib"]
    if op in (Op.EQ, Op.NE):
        return [(t, t) for t in "fib"]
    kinds = {"f": "f", "i": "i", "b": "b", "fi": "fi"}[info.operands]
    return [(t,) * info.arity for t in kinds]


def _carriers(ir_type: str) -> int:
    """How many float leaves carry one operand of this type."""
    return 2 if ir_type == "i" else 1


def _as_typed(b: Builder, leaves: list[int], ir_type: str) -> int:
    """An operand from float leaves (seeds or params): bools are ``x > 0``;
    ints are ``(hi << 16) | lo`` of two small, exactly representable floats,
    so that every int32 survives float32."""
    if ir_type == "i":
        hi, lo = (b.op(Op.FTOI, leaf) for leaf in leaves)
        return b.op(Op.BITOR, b.op(Op.SHL, hi, b.i(16)), lo)
    if ir_type == "b":
        return b.op(Op.GT, leaves[0], b.f(0.0))
    return leaves[0]


def _encode(value, ir_type: str) -> list[float]:
    """The float leaf values that ``_as_typed`` turns back into ``value``."""
    if ir_type == "i":
        return [float(value >> 16), float(value & 0xFFFF)]
    if ir_type == "b":
        return [1.0 if value else -1.0]
    return [float(value)]


def _reference_quirk(op: Op, types: tuple[str, ...], values: tuple) -> bool:
    """Inputs where adelta.ir.ops' numpy semantics has known bugs (see
    test_reference_quirks): int division/modulo with INT_MIN operands."""
    return op in (Op.DIV, Op.IMOD) and types[0] == "i" and INT_MIN in values


def op_cases(op: Op, types: tuple[str, ...], rng) -> list[tuple]:
    pools = [_edge_values(t) for t in types]
    cases = {tuple(rng.choice(len(p)) for p in pools) for _ in range(160)}
    cases |= {tuple([i] * len(pools)) for i in range(min(len(p) for p in pools))}
    out = [tuple(pools[j][i] for j, i in enumerate(c)) for c in sorted(cases)]
    return [c for c in out if not _reference_quirk(op, types, c)]


def op_program(op: Op, types: tuple[str, ...], n_scalar: int) -> Program:
    """Three code paths for one op: ``lane`` (seeds, vectors), ``scalar_j``
    (params, once per work-item) and ``mixed_j`` (a param broadcast against
    seed vectors)."""
    b = Builder()
    lanes = [_as_typed(b, [b.leaf(Op.SEED, f"a{j}_{c}") for c in range(_carriers(t))], t)
             for j, t in enumerate(types)]
    b.output("lane", b.op(op, *lanes))
    per_case = sum(_carriers(t) for t in types)
    for j in range(n_scalar):
        first, args = per_case * j, []
        for t in types:
            args.append(_as_typed(b, [b.leaf(Op.PARAM, first + c) for c in range(_carriers(t))], t))
            first += _carriers(t)
        b.output(f"scalar_{j}", b.op(op, *args))
        b.output(f"mixed_{j}", b.op(op, args[0], *lanes[1:]))
    return b.program


def op_inputs(cases: list[tuple], types: tuple[str, ...], picks: list[tuple], width: int):
    height = -(-len(cases) // width)
    seeds = {}
    for j, t in enumerate(types):
        encoded = np.array([_encode(case[j], t) for case in cases])
        for c in range(_carriers(t)):
            plane = np.zeros(width * height)
            plane[:len(cases)] = encoded[:, c]
            seeds[f"a{j}_{c}"] = plane.reshape(height, width)
    params = [x for case in picks for value, t in zip(case, types) for x in _encode(value, t)]
    valid = (np.arange(width * height) < len(cases)).reshape(height, width)
    return EvalInputs(np.array(params), seeds=seeds), height, valid


@pytest.mark.parametrize("dtype", [np.float32, np.float64], ids=["fp32", "fp64"])
@pytest.mark.parametrize("op", COMPUTED_OPS, ids=lambda op: op.value)
def test_every_op_matches_numpy(runtime, op, dtype):
    rng = np.random.default_rng(zlib.crc32(op.value.encode()))
    n_scalar, width = 6, 37
    for types in _operand_types(op):
        cases = op_cases(op, types, rng)
        picks = [cases[int(i)] for i in rng.choice(len(cases), n_scalar)]
        inputs, height, valid = op_inputs(cases, types, picks, width)
        program = op_program(op, types, n_scalar)
        expected = evaluate(program, width, height, inputs, dtype=dtype)
        actual = runtime.evaluate(program, width, height, inputs, dtype=dtype)
        for name in expected:
            where = valid if name.startswith(("lane", "mixed")) else np.ones_like(valid)
            if op is Op.FTOI and dtype == np.float32:
                where = where & _ftoi_sane(program, name, width, height, inputs)
            assert_matches({name: expected[name]}, {name: actual[name]}, dtype,
                           exact=op in EXACT_OPS, where=where)


def _ftoi_sane(program, name, width, height, inputs) -> np.ndarray:
    """Pixels whose ftoi operand avoids the fp32 reference quirk (>= 2**31)."""
    ins = program.instrs[program.output(name)]
    probe = Program(program.instrs, program.spans, [("x", ins.args[0])])
    x = evaluate(probe, width, height, inputs, dtype=np.float32)["x"]
    return ~(x >= 2.0**31)


def test_reference_quirks(runtime):
    b = Builder()
    x = b.leaf(Op.PARAM, 0)
    big = b.op(Op.FTOI, x)
    b.output("ftoi_big", big)
    i_min = b.op(Op.FTOI, b.leaf(Op.PARAM, 1))
    b.output("int_min_div_2", b.div(i_min, b.i(2)))
    b.output("five_div_int_min", b.div(b.i(5), i_min))
    b.output("five_mod_int_min", b.op(Op.IMOD, b.i(5), i_min))
    inputs = EvalInputs(np.array([1e10, -3e9]))
    expected = evaluate(b.program, 3, 1, inputs)
    actual = runtime.evaluate(b.program, 3, 1, inputs)
    assert actual["ftoi_big"][0, 0] == INT_MAX and actual["int_min_div_2"][0, 0] == -2**30
    assert actual["five_div_int_min"][0, 0] == 0 and actual["five_mod_int_min"][0, 0] == 5
    assert_matches(expected, actual, np.float32, exact=True)


def test_round_follows_the_reference_formula(runtime):
    """adelta rounds as copysign(floor(|x| + 0.5), x), also where that
    differs from exact half-away-from-zero rounding (0.49999997 -> 1)."""
    b = Builder()
    b.output("r", b.op(Op.ROUND, b.leaf(Op.SEED, "x")))
    x = np.array([[0.49999997, 8388609.0, 2.5, -2.5, -0.5, 0.5, 1.4999999]])
    out = both(runtime, b.program, 7, 1, EvalInputs(np.zeros(0), seeds={"x": x}), exact=True)[1]
    assert list(out["r"][0]) == [1.0, 8388610.0, 3.0, -3.0, -1.0, 1.0, 1.0]


@pytest.mark.parametrize("op", [Op.SIN, Op.COS, Op.TAN], ids=lambda op: op.value)
def test_pocl_vector_trig_with_a_huge_lane(runtime, runtime8, op):
    """PoCL 3.0 regression: one lane >= 2**23 (or inf) used to corrupt the
    other lanes of float vector sin/cos/tan (sin(0.001f) = 0.008f)."""
    b = Builder()
    b.output("y", b.op(op, b.leaf(Op.SEED, "x")))
    x = np.full((3, 37), 0.001)
    x[0, 5], x[1, 20], x[2, 33] = 1e8, np.inf, 2.0**23
    for rt in (runtime, runtime8):
        both(rt, b.program, 37, 3, EvalInputs(np.zeros(0), seeds={"x": x}))


def test_pocl_fp64_vector_pow(runtime, runtime8):
    """PoCL 3.0 regression: double8/double16 pow used to return wrong values
    (pow(1e5, 7) = 0.15) in vectors mixing ordinary and special values."""
    rng = np.random.default_rng(5)
    pool = np.array([0.0, -0.0, 0.5, -2.5, 2.5, 1e5, 7.0, 100.0, 1e30, -1e30, np.inf, -np.inf,
                     np.nan, 31.0, 2.0, -3.7, 0.1, 1e-3, -1.0])
    b = Builder()
    b.output("p", b.op(Op.POW, b.leaf(Op.SEED, "x"), b.leaf(Op.SEED, "y")))
    seeds = {name: rng.choice(pool, (32, 64)) for name in "xy"}
    for rt in (runtime, runtime8):
        both(rt, b.program, 64, 32, EvalInputs(np.zeros(0), seeds=seeds), np.float64)


# ---------------------------------------------------------------- hand-built programs

def disk_program() -> Program:
    """``length(p - c) < r ? fill : back`` for a grey fill and background."""
    b = Builder()
    x, y = b.leaf(Op.COORD, 0), b.leaf(Op.COORD, 1)
    cx, cy, r, fill, back = (b.leaf(Op.PARAM, i) for i in range(5))
    dx, dy = b.sub(x, cx), b.sub(y, cy)
    length = b.op(Op.SQRT, b.add(b.mul(dx, dx), b.mul(dy, dy)))
    inside = b.op(Op.LT, length, r)
    b.output("grey", b.select(inside, fill, back))
    b.output("inside", inside)
    b.output("ring", b.op(Op.FTOI, b.mul(length, b.f(0.25))))
    return b.program


DISK_PARAMS = np.array([18.2, 2.9, 9.5, 0.9, 0.1])


@pytest.mark.parametrize("size", [(37, 5), (64, 64), (5, 3), (1, 1), (16, 2), (14, 7)])
@pytest.mark.parametrize("dtype", [np.float32, np.float64], ids=["fp32", "fp64"])
def test_disk_matches_numpy_bit_for_bit(runtime, runtime8, runtime4, size, dtype):
    for rt in (runtime, runtime8, runtime4):
        expected, actual = both(rt, disk_program(), *size, EvalInputs(DISK_PARAMS), dtype,
                                exact=True)
    assert actual["grey"].dtype == np.dtype(dtype)
    assert actual["inside"].dtype == np.bool_ and actual["ring"].dtype == np.int32
    if size == (64, 64):
        assert actual["inside"].any() and not actual["inside"].all()


def test_disk_sums(runtime):
    inputs = EvalInputs(DISK_PARAMS)
    expected = evaluate(disk_program(), 37, 5, inputs)
    sums = runtime.evaluate(disk_program(), 37, 5, inputs, reduce=True)
    assert set(sums) == set(expected)
    for name, image in expected.items():
        assert sums[name] == pytest.approx(float(image.astype(np.float64).sum()), rel=1e-6)


def test_selected_outputs_only(runtime):
    inputs = EvalInputs(DISK_PARAMS)
    out = both(runtime, disk_program(), 37, 5, inputs, outputs=["inside"], exact=True)[1]
    assert list(out) == ["inside"]


def noise_program() -> Program:
    b = Builder()
    x = b.leaf(Op.COORD, 0)
    b.output("n0", b.leaf(Op.NOISE, 0))
    b.output("n3", b.add(b.leaf(Op.NOISE, 3), b.mul(x, b.f(0.001))))
    b.output("scaled", b.mul(b.leaf(Op.NOISE, 1), b.leaf(Op.SCALE, 2)))
    return b.program


@pytest.mark.parametrize("dtype", [np.float32, np.float64], ids=["fp32", "fp64"])
def test_noise_is_bit_identical(runtime, dtype):
    inputs = EvalInputs(np.zeros(0), scales=np.array([0.0, 0.0, 3.5]), seed=12345, iteration=7)
    both(runtime, noise_program(), 37, 5, inputs, dtype, exact=True)
    big_seed = EvalInputs(np.zeros(0), scales=None, seed=2**32 + 5, iteration=-3)
    both(runtime, noise_program(), 19, 3, big_seed, dtype, exact=True)


def test_uniforms_and_their_default(runtime):
    b = Builder()
    t, res_y = b.leaf(Op.UNIFORM, "iTime"), b.leaf(Op.UNIFORM, "iResolution.y")
    u = b.div(b.leaf(Op.COORD, 1), res_y)
    b.output("wave", b.op(Op.SIN, b.add(b.mul(u, b.f(6.0)), t)))
    b.output("mouse", b.add(b.leaf(Op.UNIFORM, "iMouse.x"), b.leaf(Op.COORD, 0)))
    inputs = EvalInputs(np.zeros(0), uniforms={"iTime": 1.25, "iResolution.y": 5.0})
    both(runtime, b.program, 37, 5, inputs)


def test_results_are_fresh_arrays(runtime):
    inputs = EvalInputs(DISK_PARAMS)
    first = runtime.evaluate(disk_program(), 37, 5, inputs)["grey"].copy()
    kept = runtime.evaluate(disk_program(), 37, 5, inputs)["grey"]
    runtime.evaluate(disk_program(), 37, 5, EvalInputs(DISK_PARAMS * 0.5))
    assert np.array_equal(kept, first)


def test_programs_and_buffers_are_reused(runtime):
    program = disk_program()
    runtime.evaluate(program, 40, 8, EvalInputs(DISK_PARAMS))
    kernels, buffers = len(runtime._kernels), len(runtime._buffers)
    for scale in (0.5, 0.75, 1.25):
        runtime.evaluate(program, 40, 8, EvalInputs(DISK_PARAMS * scale))
    assert (len(runtime._kernels), len(runtime._buffers)) == (kernels, buffers)


def test_only_changed_arguments_are_set_and_every_call_is_right(runtime):
    """The runtime re-sets only the kernel arguments that changed since the
    last launch: alternating sizes and parameters, every call
    still equals the reference, and the forward and sums kernels of one
    program keep their own arguments."""
    program = disk_program()
    for (w, h), scale in [((40, 8), 1.0), ((17, 5), 1.0), ((40, 8), 0.5), ((40, 8), 0.5), ((17, 5), 1.25)]:
        inputs = EvalInputs(DISK_PARAMS * scale)
        want = evaluate(program, w, h, inputs)
        assert_matches(want, runtime.evaluate(program, w, h, inputs), np.float32, exact=True)
        sums = runtime.evaluate(program, w, h, inputs, reduce=True)
        for name, plane in want.items():
            assert sums[name] == pytest.approx(float(plane.astype(np.float64).sum()), rel=1e-5, abs=1e-5)


def test_results_are_not_kept_alive_by_the_runtime(runtime):
    """The arrays ``evaluate`` returns (the kernel wrote into them in place)
    are freed when the caller drops them: the runtime remembers the last
    arguments of a kernel only for its own buffers."""
    import gc
    import weakref
    out = runtime.evaluate(disk_program(), 40, 8, EvalInputs(DISK_PARAMS))
    block = out["grey"].base if out["grey"].base is not None else out["grey"]
    ref = weakref.ref(block)
    del out, block
    gc.collect()
    assert ref() is None


def test_missing_params_are_an_error(runtime):
    with pytest.raises(ValueError, match="5 params"):
        runtime.evaluate(disk_program(), 8, 8, EvalInputs(np.zeros(2)))


def test_empty_image(runtime):
    out = runtime.evaluate(disk_program(), 0, 4, EvalInputs(DISK_PARAMS))
    assert out["grey"].shape == (4, 0)


# ---------------------------------------------------------------- gradient programs

def gradient_program(with_nested_nb: bool = False) -> Program:
    """Seeds times neighbour differences of a smooth, a hard-edged and a
    row-only forward value, in all four directions."""
    b = Builder()
    x, y = b.leaf(Op.COORD, 0), b.leaf(Op.COORD, 1)
    p0, p1, p2 = (b.leaf(Op.PARAM, i) for i in range(3))
    v = b.add(b.op(Op.SIN, b.mul(x, p0)), b.mul(b.mul(y, y), p1))
    v = b.add(v, b.mul(b.leaf(Op.NOISE, 0), p2))
    inside = b.op(Op.LT, v, b.f(0.3))
    row = b.op(Op.COS, b.mul(y, p1))
    seed_r, seed_g = b.leaf(Op.SEED, "r"), b.leaf(Op.SEED, "g")
    b.output("dx", b.mul(seed_r, b.sub(b.op(Op.NB, v, attr=0), v)))
    b.output("dy", b.mul(seed_g, b.sub(b.op(Op.NB, v, attr=2), b.op(Op.NB, v, attr=3))))
    b.output("back", b.mul(seed_r, b.sub(v, b.op(Op.NB, v, attr=1))))
    flips = b.op(Op.XOR, inside, b.op(Op.NB, inside, attr=0))
    b.output("flips", b.select(flips, seed_g, b.f(0.0)))
    b.output("row", b.add(b.op(Op.NB, row, attr=2), b.op(Op.NB, row, attr=0)))
    b.output("inside_above", b.op(Op.NB, inside, attr=2))
    if with_nested_nb:
        b.output("nested", b.op(Op.NB, b.op(Op.NB, v, attr=0), attr=2))
    return b.program


def gradient_inputs(width: int, height: int, seed: int = 0) -> EvalInputs:
    rng = np.random.default_rng(seed)
    seeds = {c: rng.normal(size=(height, width)) for c in "rg"}
    return EvalInputs(np.array([0.31, 0.004, 0.2]), seeds=seeds, seed=9, iteration=4)


@pytest.mark.parametrize("size", [(37, 5), (64, 40), (13, 1), (1, 6), (14, 3), (15, 17)])
@pytest.mark.parametrize("dtype", [np.float32, np.float64], ids=["fp32", "fp64"])
def test_gradient_program_per_pixel(runtime, runtime8, runtime4, recompute_runtime, size, dtype):
    inputs = gradient_inputs(*size)
    for rt in (runtime, runtime8, runtime4, recompute_runtime):
        both(rt, gradient_program(), *size, inputs, dtype)


@pytest.mark.parametrize("dtype", [np.float32, np.float64], ids=["fp32", "fp64"])
def test_gradient_program_sums(runtime, runtime4, recompute_runtime, dtype):
    width, height = 37, 21
    inputs = gradient_inputs(width, height, seed=3)
    expected = evaluate(gradient_program(), width, height, inputs, dtype=dtype)
    rtol = 1e-5 if dtype == np.float32 else 1e-11
    for rt in (runtime, runtime4, recompute_runtime):
        sums = rt.evaluate(gradient_program(), width, height, inputs, dtype=dtype, reduce=True)
        for name, image in expected.items():
            image = image.astype(np.float64)
            scale = np.abs(image).sum() + 1.0
            assert abs(sums[name] - image.sum()) <= rtol * scale, name


def test_shared_strategy_is_used_and_nested_nb_falls_back(runtime):
    assert runtime.kernel_source(gradient_program()).strategy == "shared"
    nested = gradient_program(with_nested_nb=True)
    assert runtime.kernel_source(nested).strategy == "recompute"
    both(runtime, nested, 37, 5, gradient_inputs(37, 5))


def test_missing_seed_reads_zero(runtime):
    inputs = gradient_inputs(37, 5)
    del inputs.seeds["g"]
    both(runtime, gradient_program(), 37, 5, inputs)


def test_nb_of_a_seed_is_rejected():
    b = Builder()
    b.output("bad", b.op(Op.NB, b.mul(b.leaf(Op.SEED, "r"), b.f(2.0)), attr=0))
    with pytest.raises(EmitError, match="neighbouring pixel"):
        OpenCLEmitter(strategy="recompute").emit(b.program)


# ---------------------------------------------------------------- emitted source

def test_source_traces_back_to_adsl_lines():
    source = SourceFile("disk.adsl", "\n" * 20)
    b = Builder()
    b.span = Span(source, 7, 5)
    x = b.leaf(Op.COORD, 0)
    r = b.leaf(Op.PARAM, 0)
    b.span = Span(source, 8, 3)
    inside = b.op(Op.LT, b.mul(x, b.f(0.1)), r)
    b.output("m", inside)
    text = emit_source(b.program)
    assert "// disk.adsl:7" in text and "// disk.adsl:8" in text
    assert "0.1f" in text and "__kernel" in text and "vstore16" in text
    assert text == emit_source(b.program)                   # deterministic
    fp64 = emit_source(b.program, fp64=True)
    assert "cl_khr_fp64" in fp64 and "double16" in fp64 and "0.1)" in fp64


@pytest.mark.parametrize("value", [0.1, 1 / 3, 1e-40, 3.4028234663852886e38, 16777217.0, -0.0,
                                   2147483520.0, 1e20, 123456.7])
def test_float_literals_are_exact(value):
    em32, em64 = OpenCLEmitter(), OpenCLEmitter(fp64=True)
    text32 = em32.float_literal(value)
    assert text32.endswith("f") and np.float32(text32[:-1]) == np.float32(value)
    assert float(em64.float_literal(value)) == value
    assert str(np.copysign(1.0, float(em64.float_literal(value)))) == str(np.copysign(1.0, value))


def test_float_literals_keep_the_sign_of_zero_whatever_came_before():
    """(The spelling is cached per value: 0.0 and -0.0 are equal keys to a
    dict, and must not share one.)"""
    em32, em64 = OpenCLEmitter(), OpenCLEmitter(fp64=True)
    for em in (em32, em64):
        assert [em.float_literal(v).rstrip("f") for v in (0.0, -0.0, 0.0)] == ["0.0", "-0.0", "0.0"]


def test_float_literals_ignore_numpy_print_options():
    with np.printoptions(legacy="1.13"):
        assert OpenCLEmitter().float_literal(1 / 3) == "0.33333334f"


def test_build_errors_name_the_generated_and_the_adsl_line(runtime):
    class Broken(OpenCLEmitter):
        OP_SPELLING = {**OpenCLEmitter.OP_SPELLING, Op.COS: "cos({0} + undefined_thing)"}

    source = SourceFile("wave.adsl", "a\nb\nc\nd\nfloat w = cos(x);\n")
    b = Builder()
    b.span = Span(source, 5, 11)
    b.output("w", b.op(Op.COS, b.leaf(Op.COORD, 0)))
    kernel_source = Broken().emit(b.program)
    with pytest.raises(AdeltaError) as info:
        runtime.build(kernel_source)
    text = str(info.value)
    assert "wave.adsl:5:11" in text and "undefined_thing" in text
    assert "generated OpenCL line" in text and "float w = cos(x);" in text


# ---------------------------------------------------------------- environment

def test_missing_linker_is_a_plain_error(monkeypatch):
    monkeypatch.setattr(shutil, "which", lambda name, *a, **k: None)
    with pytest.raises(AdeltaError) as info:
        OpenCLRuntime()
    text = str(info.value)
    assert "'ld'" in text and "apt-get install binutils libc6-dev libgcc-12-dev" in text


def test_missing_platform_is_a_plain_error(monkeypatch):
    import pyopencl as cl

    monkeypatch.setattr(cl, "get_platforms", lambda: [])
    with pytest.raises(AdeltaError, match="Portable Computing Language"):
        OpenCLRuntime()


def test_pocl_cache_goes_to_the_user_cache(monkeypatch, tmp_path):
    monkeypatch.delenv("POCL_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert configure_pocl_cache() == str(tmp_path / "adelta" / "pocl")
    assert (tmp_path / "adelta" / "pocl").is_dir()
    monkeypatch.setenv("POCL_CACHE_DIR", "/somewhere/else")
    assert configure_pocl_cache() == "/somewhere/else"


def test_platform_is_pocl(runtime):
    assert runtime.platform.name == runtime_module.PLATFORM_NAME
    assert os.environ.get("POCL_CACHE_DIR")


# ---------------------------------------------------------------- random programs

NICE_FLOATS = [0.5, -1.25, 3.0, 0.1, 7.0, -0.0, 0.0, 2.0, 1e-3, 1e4, -3.5, np.inf, np.nan]
NICE_INTS = [0, 1, -1, 3, -5, 7, 31, 1000, -65536]


def _operand_types_for(op: Op, draw) -> tuple[str, ...]:
    info = OPS[op]
    if op is Op.SELECT:
        t = draw(st.sampled_from("fib"))
        return ("b", t, t)
    if op in (Op.EQ, Op.NE):
        t = draw(st.sampled_from("fib"))
        return (t, t)
    if info.operands == "fi":
        return (draw(st.sampled_from("fi")),) * info.arity
    return (info.operands,) * info.arity


def _guard(b: Builder, op: Op, types, args):
    """Keep generated programs away from the reference's known bugs
    (test_reference_quirks): no INT_MIN into int div/imod, no fp32 ftoi of
    values >= 2**31."""
    if op in (Op.DIV, Op.IMOD) and types[0] == "i":
        return [b.op(Op.SHR, a, b.i(1)) for a in args]
    if op is Op.FTOI:
        return [b.op(Op.MIN, args[0], b.f(F32_BELOW_2_31))]
    return args


@st.composite
def random_programs(draw, ops, nb: bool):
    """A random well-typed DAG over COORD/PARAM/NOISE/UNIFORM/CONST leaves."""
    b = Builder()
    x, y = b.leaf(Op.COORD, 0), b.leaf(Op.COORD, 1)
    params = [b.leaf(Op.PARAM, i) for i in range(3)]
    consts = draw(st.lists(st.sampled_from(NICE_FLOATS), min_size=1, max_size=3))
    pools = {"f": [x, y, *params, b.leaf(Op.NOISE, 0), b.leaf(Op.UNIFORM, "iTime"),
                   *(b.f(c) for c in consts)],
             "i": [b.op(Op.FTOI, b.mul(x, params[0])), b.op(Op.FTOI, y),
                   b.i(draw(st.sampled_from(NICE_INTS)))],
             "b": [b.op(Op.LT, x, b.mul(y, params[1]))]}
    nb_free = set().union(*pools.values())
    for _ in range(draw(st.integers(3, 14))):
        if nb and draw(st.integers(0, 4)) == 0:
            t = draw(st.sampled_from("fib"))
            candidates = [v for v in pools[t] if v in nb_free] or pools[t]
            if draw(st.integers(0, 9)) == 0:
                candidates = pools[t]            # occasionally nested
            v = b.op(Op.NB, draw(st.sampled_from(candidates)), attr=draw(st.integers(0, 3)))
            pools[t].append(v)
            continue
        op = draw(st.sampled_from(ops))
        types = _operand_types_for(op, draw)
        args = [draw(st.sampled_from(pools[t])) for t in types]
        v = b.op(op, *_guard(b, op, types, args))
        if all(a in nb_free for a in args):
            nb_free.add(v)
        pools[b.type_of(v)].append(v)
    everything = [v for pool in pools.values() for v in pool]
    chosen = draw(st.lists(st.sampled_from(everything), min_size=1, max_size=4, unique=True))
    for j, v in enumerate(chosen):
        b.output(f"o{j}", v)
    return b.program


def random_inputs(draw) -> EvalInputs:
    params = draw(st.lists(st.sampled_from([0.5, -2.0, 3.25, 0.01, 1.0, -0.75, 10.0, 0.0]),
                           min_size=3, max_size=3))
    return EvalInputs(np.array(params), uniforms={"iTime": draw(st.sampled_from([0.0, 2.5]))},
                      seed=draw(st.integers(0, 2**32 - 1)), iteration=draw(st.integers(0, 99)))


RANDOM_SETTINGS = dict(max_examples=HYPOTHESIS_EXAMPLES, deadline=None,
                       suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@settings(**RANDOM_SETTINGS)
@given(data=st.data(), dtype=st.sampled_from([np.float32, np.float64]))
def test_random_exact_programs_match_bit_for_bit(runtime8, data, dtype):
    """Programs of exactly rounded ops (and nb) are bit-identical to numpy."""
    program = data.draw(random_programs(sorted(EXACT_OPS, key=lambda o: o.value), nb=True))
    inputs = random_inputs(data.draw)
    width, height = data.draw(st.sampled_from([(11, 3), (37, 5), (6, 6)]))
    both(runtime8, program, width, height, inputs, dtype, exact=True)


@settings(**RANDOM_SETTINGS)
@given(data=st.data(), dtype=st.sampled_from([np.float32, np.float64]))
def test_random_programs_match_instruction_by_instruction(runtime, data, dtype):
    """Every instruction's OpenCL value equals the reference op applied to
    OpenCL's own operand values (no error amplification along chains)."""
    program = data.draw(random_programs(COMPUTED_OPS, nb=False))
    inputs = random_inputs(data.draw)
    width, height = 19, 3
    values = [k for k, ins in enumerate(program.instrs) if ins.op is not Op.CONST]
    every = Program(program.instrs, program.spans, [(f"v{k}", k) for k in values])
    reference = evaluate(every, width, height, inputs, dtype=dtype)
    actual = runtime.evaluate(every, width, height, inputs, dtype=dtype)
    types = {"f": np.dtype(dtype), "i": np.dtype(np.int32), "b": np.dtype(np.bool_)}
    for k in values:
        ins = program.instrs[k]
        if ins.op in LEAVES:
            want = reference[f"v{k}"]
        else:
            operands = [actual[f"v{a}"] if f"v{a}" in actual else
                        np.asarray(const_attr_value(program.instrs[a]),
                                   dtype=types[program.instrs[a].type])
                        for a in ins.args]
            want = np.broadcast_to(np.asarray(OPS[ins.op].numpy(*operands)).astype(types[ins.type]),
                                   (height, width))
        exact = ins.op in EXACT_OPS or ins.op in LEAVES
        assert_matches({f"v{k}": np.ascontiguousarray(want)}, {f"v{k}": actual[f"v{k}"]},
                       dtype, exact=exact)


def test_out_of_memory_is_a_plain_error(runtime, monkeypatch):
    """A device allocation failure becomes an AdeltaError naming the size."""
    from adelta.diagnostics import AdeltaError
    b = Builder()
    b.output("r", b.leaf(Op.COORD, 0))
    cl_mod = runtime._cl

    def fail(*args, **kwargs):
        raise cl_mod.MemoryError("clEnqueueNDRangeKernel", cl_mod.status_code.MEM_OBJECT_ALLOCATION_FAILURE,
                                 "out of memory")
    monkeypatch.setattr(runtime, "_run", fail)
    with pytest.raises(AdeltaError, match="out of memory.*8x4"):
        runtime.evaluate(b.program, 8, 4, EvalInputs(np.zeros(0)))


@pytest.mark.parametrize("lazy", ["split", "block"])
@pytest.mark.parametrize("strategy", ["shared", "recompute"])
def test_lazy_gradient_skips_pixels_without_jumps_and_agrees(runtime, strategy, lazy):
    """The Aδ part of a gradient is computed only near jumps: by a second
    kernel over the listed edge pixels (``split``) or inside ``if
    (adelta_anyN(sampled))`` per block (``block``).  Either way the kernels agree
    with the numpy reference of the same program and with the program
    built without the lazy choice, on an image where most pixels see no
    edge and some do."""
    from adelta.api import Shader
    from adelta.transform.gradient import Wrt, gradient_program
    shader = Shader.load("corpus/disk.adsl")
    wrt = [Wrt(Op.PARAM, i) for i in range(len(shader.values()))]
    lazy_program = gradient_program(shader.program, wrt)
    full = gradient_program(shader.program, wrt, lazy=False)
    source = OpenCLEmitter(strategy=strategy, lazy=lazy).emit(lazy_program)
    if lazy == "split":
        assert source.records_edges and source.edges is not None
        assert source.edges.name == "adelta_gradient_edges"
    else:
        assert source.edges is None and "if (adelta_any16(sampled" not in source.text
        assert "if (adelta_any16(" in source.text
    assert OpenCLEmitter(strategy=strategy, lazy=lazy).emit(full).edges is None
    assert "if (adelta_any16(" not in emit_source(full, strategy=strategy, lazy=lazy)
    w, h = 77, 45
    seeds = {c: np.ones((h, w), np.float32) for c in "rgb"}
    inputs = EvalInputs(shader.values(), shader.uniforms(w, h), seeds=seeds)
    rt = runtime if (strategy, lazy) == ("shared", "split") else OpenCLRuntime(strategy=strategy, lazy=lazy)
    got = rt.evaluate(lazy_program, w, h, inputs)
    want = evaluate(lazy_program, w, h, inputs)
    reference = evaluate(full, w, h, inputs, dtype=np.float64)
    for name in got:
        np.testing.assert_allclose(got[name], want[name], rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(want[name], reference[name], rtol=1e-4, atol=1e-4)
        assert np.count_nonzero(reference[name]) > 0 or name not in ("d0", "d2")


def test_hidden_edges_set_no_flag_and_the_background_skips_the_ad_block(runtime):
    """A disk hidden under an opaque band, on a background of constant
    colour: the flag of the pixels whose Aδ gradient the edge kernel
    computes is set along the band's edges only (the disk's edge flips,
    but no output sees it: its liveness is taken from the pixel's values),
    the first kernel computes the AD side inside a block that the
    background skips, and the gradient is the one built without either
    shortcut, on both backends."""
    from adelta.transform.gradient import Wrt, gradient_program
    b = Builder()
    x, y = b.leaf(Op.COORD, 0), b.leaf(Op.COORD, 1)
    cx, cy, r, x0, x1, disk_colour, band_colour = (b.leaf(Op.PARAM, i) for i in range(7))
    dx, dy = b.sub(x, cx), b.sub(y, cy)
    in_disk = b.op(Op.LT, b.add(b.mul(dx, dx), b.mul(dy, dy)), b.mul(r, r))
    in_band = b.and_(b.op(Op.GT, x, x0), b.op(Op.LT, x, x1))
    col = b.select(in_band, band_colour, b.select(in_disk, disk_colour, b.f(0.125)))
    for c in "rgb":
        b.output(c, col)
    wrt = [Wrt(Op.PARAM, i) for i in range(7)]
    lazy, full = gradient_program(b.program, wrt), gradient_program(b.program, wrt, lazy=False)
    w, h = 61, 29
    seeds = {c: np.ones((h, w), np.float32) for c in "rgb"}
    inputs = EvalInputs(np.array([30.0, 14.0, 6.0, 20.0, 40.0, 0.5, 0.75]), seeds=seeds)
    flag = lazy.instrs[dict(lazy.outputs)["d0"]].args[0]
    probe = Program(list(lazy.instrs), list(lazy.spans), [("flag", flag)], {}, {})
    flagged = evaluate(probe, w, h, inputs)["flag"].astype(bool)
    columns = np.nonzero(flagged.any(axis=0))[0]
    assert set(columns) <= {19, 20, 39, 40}, columns   # pixel centres x + 0.5 either side of 20 and 40
    assert flagged[:, 20].all() and flagged[:, 39].all()
    want = evaluate(full, w, h, inputs, dtype=np.float64)
    got = evaluate(lazy, w, h, inputs, dtype=np.float64)
    for name in want:   # equal values (AD's -0 may be the lazy side's +0)
        np.testing.assert_array_equal(got[name], want[name], err_msg=name)
    assert np.count_nonzero(want["d5"]) == 0 and np.count_nonzero(want["d6"]) > 0
    assert "reach a parameter" in runtime.kernel_source(lazy).text
    assert_matches(evaluate(lazy, w, h, inputs), runtime.evaluate(lazy, w, h, inputs), np.float32, exact=False)
    sums = runtime.evaluate(lazy, w, h, inputs, reduce=True)
    for name, plane in want.items():
        assert sums[name] == pytest.approx(plane.sum(), rel=1e-5, abs=1e-4), name


def test_inputs_and_outputs_lie_at_the_devices_base_address_alignment(runtime):
    """PoCL reads a host array in place only at the device's base address
    alignment (otherwise it copies it at every call): output planes are
    allocated aligned, and an input that is not is copied into an aligned
    array kept for the next call; the results do not depend on it."""
    from adelta.runtime.opencl import aligned_empty
    assert runtime.alignment >= 64 and runtime.alignment % 64 == 0
    assert aligned_empty((0,), np.float32, runtime.alignment).shape == (0,)
    for shape in [(3, 5), (7,)]:
        a = aligned_empty(shape, np.float32, runtime.alignment)
        assert a.shape == shape and a.flags.c_contiguous and a.ctypes.data % runtime.alignment == 0
    b = Builder()
    x = b.leaf(Op.COORD, 0)
    s = b.leaf(Op.SEED, "r")
    b.output("r", b.mul(s, x))
    w, h = 13, 4
    backing = np.zeros(w * h + 16, np.float32)
    shift = next(j for j in range(1, 16) if backing[j:].ctypes.data % runtime.alignment)
    misaligned = backing[shift:shift + w * h].reshape(h, w)
    misaligned[:] = np.arange(w * h).reshape(h, w)
    got = runtime.evaluate(b.program, w, h, EvalInputs(np.zeros(0), seeds={"r": misaligned}))
    assert got["r"].ctypes.data % runtime.alignment == 0
    np.testing.assert_array_equal(got["r"], evaluate(b.program, w, h, EvalInputs(np.zeros(0), seeds={"r": misaligned}))["r"])
    staged = [a for a in runtime._staging.values() if a.shape == (h, w)]
    assert staged and all(a.ctypes.data % runtime.alignment == 0 for a in staged)
    again = runtime.evaluate(b.program, w, h, EvalInputs(np.zeros(0), seeds={"r": 2 * misaligned}))
    np.testing.assert_array_equal(again["r"], 2 * got["r"])
    # an input_array is read in place: nothing staged for it; a float64 plane
    # is converted straight into its kept copy
    plane = runtime.input_array((h, w))
    assert plane.dtype == np.float32 and plane.ctypes.data % runtime.alignment == 0
    plane[:] = 3 * misaligned
    staged_before = {k: id(v) for k, v in runtime._staging.items()}
    third = runtime.evaluate(b.program, w, h, EvalInputs(np.zeros(0), seeds={"r": plane}))
    np.testing.assert_array_equal(third["r"], 3 * got["r"])
    assert {k: id(v) for k, v in runtime._staging.items()} == staged_before
    wide = runtime.evaluate(b.program, w, h, EvalInputs(np.zeros(0), seeds={"r": 4.0 * misaligned.astype(np.float64)}))
    np.testing.assert_array_equal(wide["r"], 4 * got["r"])


@pytest.fixture(scope="module")
def block_runtime() -> OpenCLRuntime:
    return OpenCLRuntime(lazy="block")


def _shader_gradient(path: str):
    from adelta.api import Shader
    from adelta.transform.gradient import Wrt, gradient_program
    shader = Shader.load(path)
    wrt = [Wrt(Op.PARAM, i) for i in range(len(shader.values()))]
    return shader, gradient_program(shader.program, wrt)


@pytest.mark.parametrize("dtype", [np.float32, np.float64], ids=["fp32", "fp64"])
def test_split_sums_equal_block_sums_and_repeat_bit_for_bit(runtime, block_runtime, dtype):
    """The fitting form (sums over the image, seeded by random planes):
    the two kernels of the split add up to the one kernel of lazy blocks,
    and the compaction in work-item order makes the sums the same bits on
    every call."""
    shader, program = _shader_gradient("corpus/olympic_rings.adsl")
    w, h = 131, 67
    rng = np.random.default_rng(3)
    seeds = {c: rng.standard_normal((h, w)).astype(dtype) for c in "rgb"}
    inputs = EvalInputs(shader.values(), shader.uniforms(w, h), seeds=seeds)
    split = runtime.evaluate(program, w, h, inputs, dtype=dtype, reduce=True)
    again = runtime.evaluate(program, w, h, inputs, dtype=dtype, reduce=True)
    block = block_runtime.evaluate(program, w, h, inputs, dtype=dtype, reduce=True)
    reference = {name: float(v.sum(dtype=np.float64))
                 for name, v in evaluate(program, w, h, inputs, dtype=np.float64).items()}
    assert split == again
    scale = max(abs(v) for v in reference.values())
    for name, value in reference.items():
        assert abs(split[name] - block[name]) <= 1e-5 * scale, name
        assert abs(split[name] - value) <= 1e-4 * scale, name


def _assert_agrees_with_one_edge_kernel(runtime, one_kernel, program, w, h, inputs, reduce, got) -> None:
    """``got`` (``runtime``'s evaluation) against the single edge kernel of
    ``one_kernel`` and numpy's: maps value for value and within fp32
    tolerance; sums repeatable and within 1e-5 / 1e-4 of the largest."""
    single = one_kernel.evaluate(program, w, h, inputs, reduce=reduce)
    reference = evaluate(program, w, h, inputs, dtype=np.float64)
    if reduce:
        reference = {name: float(v.sum(dtype=np.float64)) for name, v in reference.items()}
        assert got == runtime.evaluate(program, w, h, inputs, reduce=True)
        scale = max(abs(v) for v in reference.values())
        for name, value in reference.items():
            assert abs(got[name] - single[name]) <= 1e-5 * scale, name
            assert abs(got[name] - value) <= 1e-4 * scale, name
        return
    for name in reference:
        np.testing.assert_array_equal(got[name], single[name], err_msg=name)
        np.testing.assert_allclose(got[name], reference[name], rtol=1e-4, atol=1e-3, err_msg=name)


@pytest.mark.parametrize("reduce", [True, False], ids=["sums", "maps"])
def test_edge_kernels_per_axis_agree_with_one_edge_kernel(reduce):
    """Above ``AXIS_SPLIT_MIN_STATEMENTS`` (and without jump classes) the
    split lists the pixels whose jumps lie along x only and y only apart
    and runs an axis's kernels only on them (``axis_specialised`` edge
    kernels): the sums and the maps are those of the single edge kernel,
    and of numpy's evaluation of the program.  Below it (olympic_rings)
    there is one edge kernel."""
    from adelta.emit.opencl import AXIS_SPLIT_MIN_STATEMENTS
    runtime = OpenCLRuntime(jump_classes=False)
    shader, program = _shader_gradient("corpus/olympic_rings10.adsl")
    source = runtime.kernel_source(program, reduce=reduce)
    assert [one.name for one in source.axis_edges] == \
        [f"adelta_gradient_edges_{a}" + ("_sum" if reduce else "") for a in "xy"]
    assert "axis_tag" in source.text and source.class_edges is None
    assert runtime.kernel_source(_shader_gradient("corpus/olympic_rings.adsl")[1]).axis_edges == []
    one_kernel = OpenCLRuntime(axis_split=False, jump_classes=False)
    assert one_kernel.kernel_source(program, reduce=reduce).axis_edges == []
    assert AXIS_SPLIT_MIN_STATEMENTS > 0
    w, h = 150, 97
    rng = np.random.default_rng(5)
    seeds = {c: rng.standard_normal((h, w)).astype(np.float32) for c in "rgb"}
    inputs = EvalInputs(shader.values(), shader.uniforms(w, h), seeds=seeds)
    got = runtime.evaluate(program, w, h, inputs, reduce=reduce)
    _assert_agrees_with_one_edge_kernel(runtime, one_kernel, program, w, h, inputs, reduce, got)


@pytest.mark.parametrize("reduce", [True, False], ids=["sums", "maps"])
def test_jump_class_kernel_agrees_with_one_edge_kernel(runtime, reduce):
    """Above ``JUMP_CLASS_MIN_STATEMENTS`` the pixels around which one unit
    or none changes go to the kernel of jump classes (a program per unit,
    the others pinned; ``transform.jump_classes``), listed class by class
    and padded to whole vectors: its maps are those of the single edge
    kernel, value for value, and its sums agree, with each other and with
    numpy's evaluation of the program; some vectors of the list are part
    full (the padding is used) and the general list keeps the others."""
    from adelta.emit.opencl import JUMP_CLASS_MIN_STATEMENTS
    shader, program = _shader_gradient("corpus/olympic_rings10.adsl")
    source = runtime.kernel_source(program, reduce=reduce)
    assert source.class_edges is not None and source.n_classes == 11 and source.axis_edges == []
    assert source.class_edges.name == "adelta_gradient_edges_classes" + ("_sum" if reduce else "")
    assert source.class_edges.text.count("case ") == 11 and "unit i differs at a neighbour" in source.text
    assert runtime.kernel_source(_shader_gradient("corpus/olympic_rings.adsl")[1]).class_edges is None
    assert JUMP_CLASS_MIN_STATEMENTS > 0
    one_kernel = OpenCLRuntime(axis_split=False, jump_classes=False)
    w, h = 150, 97
    rng = np.random.default_rng(7)
    seeds = {c: rng.standard_normal((h, w)).astype(np.float32) for c in "rgb"}
    inputs = EvalInputs(shader.values(), shader.uniforms(w, h), seeds=seeds)
    got = runtime.evaluate(program, w, h, inputs, reduce=reduce)
    counts = runtime.edge_counts()
    assert counts["all axes"] > 0 and counts["x only"] == counts["y only"] == 0
    assert counts["classes"] > counts["all axes"]
    # class by class, each padded to whole vectors: some part full
    assert counts["classes"] < counts["class vectors"] * runtime.vector_width
    _assert_agrees_with_one_edge_kernel(runtime, one_kernel, program, w, h, inputs, reduce, got)


def test_profiling_runtime_traces_every_launch_of_a_split_gradient():
    """``OpenCLRuntime(profile=True)`` keeps (kernel name, event) of each
    launch in ``trace``, with device times (benchmarks/profile_gradient.py):
    a split gradient's sums are the first kernel, the compaction, the edge
    kernel, the kernel of the jump classes (above the threshold) and the
    device's sum."""
    shader, program = _shader_gradient("corpus/olympic_rings10.adsl")
    rt = OpenCLRuntime(profile=True)
    w, h = 60, 40
    seeds = {c: rt.input_array((h, w)) for c in "rgb"}
    for plane in seeds.values():
        plane.fill(1.0)
    rt.evaluate(program, w, h, EvalInputs(shader.values(), shader.uniforms(w, h), seeds=seeds), reduce=True)
    names = [name for name, _ in rt.trace]
    assert names == ["adelta_gradient_eager_sum", "adelta_compact", "adelta_gradient_edges_sum",
                     "adelta_gradient_edges_classes_sum", "adelta_sum_columns"]
    assert all(event.profile.end >= event.profile.start > 0 for _, event in rt.trace)
    assert OpenCLRuntime().trace is None


def test_split_refuses_images_its_edge_lists_cannot_index(runtime):
    """An edge list entry is a pixel's y << 16 | x: 65535 pixels a side at
    most, a plain error beyond (before anything is allocated)."""
    shader, program = _shader_gradient("corpus/disk.adsl")
    inputs = EvalInputs(shader.values(), shader.uniforms(65536, 2), seeds={})
    with pytest.raises(AdeltaError, match="65536x2 gradient is wider or taller than its edge lists"):
        runtime.evaluate(program, 65536, 2, inputs, reduce=True)


def test_split_with_no_edge_pixel_and_with_every_pixel_an_edge(runtime):
    """The edge list's extremes: empty (the disk off the image: the AD
    gradient everywhere) and the whole image (a comparison that flips at
    every pixel), at sizes whose list ends inside a vector."""
    from adelta.transform.gradient import Wrt, gradient_program
    b = Builder()
    x, y = b.leaf(Op.COORD, 0), b.leaf(Op.COORD, 1)
    p0, p1 = b.leaf(Op.PARAM, 0), b.leaf(Op.PARAM, 1)
    t = b.mul(b.add(b.add(x, y), p0), b.f(0.5))
    half = b.sub(t, b.op(Op.FLOOR, t))   # fract: flips at every pixel
    checker = b.select(b.op(Op.LT, half, b.f(0.5)), p1, b.f(0.0))
    for c in "rgb":
        b.output(c, checker)
    program = gradient_program(b.program, [Wrt(Op.PARAM, 0), Wrt(Op.PARAM, 1)])
    disk_shader, disk = _shader_gradient("corpus/disk.adsl")
    for size in [(23, 7), (16, 1), (5, 9)]:
        w, h = size
        seeds = {c: np.ones((h, w), np.float32) for c in "rgb"}
        every = EvalInputs(np.array([0.25, 0.7]), seeds=seeds)
        assert runtime.kernel_source(program).edges is not None
        assert_matches(evaluate(program, w, h, every), runtime.evaluate(program, w, h, every),
                       np.float32, exact=False)
        params = disk_shader.values({"center": [5.0, 5.0]})
        none = EvalInputs(params, disk_shader.uniforms(w, h), seeds=seeds)
        got = runtime.evaluate(disk, w, h, none)
        assert_matches(evaluate(disk, w, h, none), got, np.float32, exact=False)
        assert not any(np.any(v[:, :] != 0) for n, v in got.items() if n in ("d0", "d1", "d2"))


def test_ray_march_gradients_keep_lazy_blocks(runtime):
    """A ray march's edge kernel would recompute the whole march at four
    neighbours (and take LLVM minutes): its gradient uses lazy blocks."""
    from adelta.emit.opencl import MAX_RECOMPUTED_SHARE
    from adelta.emit.opencl.writer import KernelWriter
    _, march = _shader_gradient("corpus/raymarch/sphere_march.adsl")
    _, disk = _shader_gradient("corpus/disk.adsl")
    emitter = OpenCLEmitter()
    share = {name: KernelWriter(emitter, prog, "gradient", False, list(prog.outputs),
                                part="edges").recomputed_share()
             for name, prog in (("march", march), ("disk", disk))}
    assert share["disk"] < MAX_RECOMPUTED_SHARE < share["march"]
    assert emitter.emit(march).edges is None
    assert emitter.emit(disk).edges is not None


def test_lazy_outputs_shared_by_several_parameters(runtime):
    """Two parameters with the same gradient expression share one lazy
    output value: it is declared once."""
    from adelta.transform.gradient import Wrt, gradient_program
    b = Builder()
    x = b.leaf(Op.COORD, 0)
    p0, p1 = b.leaf(Op.PARAM, 0), b.leaf(Op.PARAM, 1)
    inside = b.op(Op.GT, b.sub(x, b.f(10.0)), b.f(0.0))
    out = b.select(inside, b.add(p0, p1), b.f(0.0))  # d/dp0 == d/dp1
    for c in "rgb":
        b.output(c, out)
    g = gradient_program(b.program, [Wrt(Op.PARAM, 0), Wrt(Op.PARAM, 1)])
    assert dict(g.outputs)["d0"] == dict(g.outputs)["d1"]
    w, h = 40, 3
    seeds = {c: np.ones((h, w), np.float32) for c in "rgb"}
    inputs = EvalInputs(np.array([0.3, 0.4]), seeds=seeds)
    got = runtime.evaluate(g, w, h, inputs)
    want = evaluate(g, w, h, inputs)
    for name in ("d0", "d1"):
        np.testing.assert_allclose(got[name], want[name], rtol=1e-5, atol=1e-6)


CORPUS_2D = sorted(p for p in os.listdir("corpus") if p.endswith(".adsl"))


@pytest.mark.parametrize("name", CORPUS_2D + ["raymarch/sphere_march.adsl"])
def test_corpus_gradient_maps_match_numpy(runtime, name):
    """Every corpus shader's Aδ gradient of every component (one program, as
    ``adelta fit`` evaluates it), per pixel, against the numpy reference:
    equal within fp32 rounding except at the odd edge pixel where a
    comparison decided within rounding goes the other way (at most 1% of
    the pixels), and the image sums agree."""
    shader, program = _shader_gradient(f"corpus/{name}")
    w, h = 41, 29
    rng = np.random.default_rng(7)
    seeds = {c: rng.uniform(0.5, 1.5, (h, w)).astype(np.float32) for c in "rgb"}
    inputs = EvalInputs(shader.values(), shader.uniforms(w, h), seeds=seeds)
    want = evaluate(program, w, h, inputs)
    got = runtime.evaluate(program, w, h, inputs)
    sums = runtime.evaluate(program, w, h, inputs, reduce=True)
    scale = max(float(np.abs(v).max()) for v in want.values()) or 1.0
    for key, reference in want.items():
        off = np.abs(got[key].astype(np.float64) - reference) > 1e-4 * (scale + np.abs(reference))
        assert off.mean() <= 0.01, (name, key, int(off.sum()))
        mine = got[key].astype(np.float64)
        absum = float(np.abs(reference).sum())
        assert abs(sums[key] - mine.sum()) <= 1e-5 * absum + 1e-6, key
        flipped = float(np.abs(mine - reference)[off].sum())
        assert abs(sums[key] - float(reference.sum())) <= 1e-5 * absum + flipped + 1e-6, key
