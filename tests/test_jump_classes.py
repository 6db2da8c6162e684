"""Jump classes (adelta.transform.jump_classes): units, their packed word,
and the class programs, checked against the general gradient program by
the numpy reference backend."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import strategies as S

from adelta.api import Shader
from adelta.runtime.backend import EvalInputs
from adelta.runtime.numpy import evaluate
from adelta.emit.opencl import lazy_selects
from adelta.ir.ops import Op
from adelta.ir.passes import FORWARD_VALUES, eliminate_dead_code, rebuild
from adelta.ir.program import Builder, Program
from adelta.transform import jump_classes as jc
from adelta.transform.gradient import Wrt, gradient_program

ROOT = Path(__file__).resolve().parents[1]
CORPUS = sorted(p.stem for p in (ROOT / "corpus").glob("*.adsl"))


def _two_rings():
    """Two discs drawn over each other, each a unit ``d < 0 && z > best``
    (an AND of two comparisons that a select reads), and a stroke test read
    by a select (a unit that is a comparison)."""
    b = Builder()
    x, y = b.leaf(Op.COORD, 0), b.leaf(Op.COORD, 1)
    cx, r = b.leaf(Op.PARAM, 0), b.leaf(Op.PARAM, 1)
    best, col = b.f(-1e4), b.f(1.0)
    comparisons = []
    for offset in (0.0, 6.0):
        dx = b.sub(x, b.add(cx, b.f(offset)))
        d = b.sub(b.op(Op.SQRT, b.add(b.mul(dx, dx), b.mul(y, y))), r)
        z = b.mul(b.f(0.1 + offset), x)
        inside, nearer = b.op(Op.LT, d, b.f(0.0)), b.op(Op.GT, z, best)
        covers = b.and_(inside, nearer)
        stroke = b.op(Op.GT, d, b.f(-1.0))
        best = b.select(covers, z, best)
        col = b.select(covers, b.select(stroke, b.f(0.0), b.f(1.0)), col)
        comparisons.append((inside, nearer, covers, stroke))
    for c in "rgb":
        b.output(c, col)
    return b.program, comparisons


def test_units_are_the_booleans_a_select_reads_with_their_logic():
    program, parts = _two_rings()
    units = jc.units_of(program)
    assert units == [k for inside, nearer, covers, stroke in parts for k in (covers, stroke)]
    grad = gradient_program(program, [Wrt(Op.PARAM, 0), Wrt(Op.PARAM, 1)])
    assert FORWARD_VALUES in grad.meta
    units = jc.jump_units(grad)   # read back from the packed word of the lazy flag
    assert len(units) == 4
    owners = jc.owners(grad, units)
    ring0 = {k for k, of in owners.items() if of == frozenset({units[0]})}
    assert len(ring0) == 3   # the AND and its two comparisons
    pinned = jc.pinned_values(grad, units, [units[0]])
    assert ring0.isdisjoint(pinned) and set(units[1:]) <= pinned


def test_a_boolean_select_makes_its_operands_units():
    """A select of Booleans passes its adjoint to the taken branch whether
    or not it jumps: it is not Boolean logic, its operands are units."""
    b = Builder()
    x = b.leaf(Op.COORD, 0)
    p = b.leaf(Op.PARAM, 0)
    a, c, d = (b.op(Op.LT, x, b.add(p, b.f(k))) for k in (1.0, 2.0, 3.0))
    pick = b.select(a, c, d)
    unused = b.op(Op.GT, x, b.f(4.0))
    b.output("r", b.select(pick, p, b.f(0.0)))
    b.program.outputs.append(("g", b.op(Op.BTOF, b.not_(unused))))
    units = jc.units_of(b.program)
    assert set(units) == {a, c, d, pick, b.not_(unused)}


def test_forward_count_and_units_are_kept_through_passes():
    """DCE and re-emission (``rebuild``: the seeds folded to 1, as ``adelta
    grad`` does) keep the forward prefix's count and the packed word."""
    program, _ = _two_rings()
    grad = gradient_program(program, [Wrt(Op.PARAM, 0)])
    n = grad.meta[FORWARD_VALUES]
    assert 0 < n < len(grad.instrs)
    assert all(grad.instrs[k].op is not Op.SEED for k in range(n))
    dce = eliminate_dead_code(grad)
    assert dce.meta[FORWARD_VALUES] == n
    folded = rebuild(grad, lambda b, ins: b.f(1.0) if ins.op is Op.SEED else None)
    assert folded.meta[FORWARD_VALUES] == n
    assert len(jc.jump_units(folded)) == len(jc.jump_units(grad)) == 4
    with pytest.raises(ValueError, match="not a gradient program"):
        jc.forward_count(program)


def test_more_units_than_a_word_get_no_classes():
    b = Builder()
    x = b.leaf(Op.COORD, 0)
    p = b.leaf(Op.PARAM, 0)
    col = b.f(0.0)
    for k in range(jc.MAX_UNITS + 2):
        col = b.select(b.op(Op.LT, x, b.add(p, b.f(float(k)))), b.f(float(k)), col)
    b.output("r", col)
    grad = gradient_program(b.program, [Wrt(Op.PARAM, 0)])
    assert len(jc.units_of(b.program)) == jc.MAX_UNITS + 2
    assert jc.jump_units(grad) == []
    with pytest.raises(ValueError, match="do not fit one word"):
        jc.pack_units(Builder(), list(range(jc.MAX_UNITS + 1)))


def test_changed_units_adds_one_value():
    program, _ = _two_rings()
    grad = gradient_program(program, [Wrt(Op.PARAM, 0), Wrt(Op.PARAM, 1)])
    out, changed = jc.changed_units(grad)
    assert len(out.instrs) == len(grad.instrs) + 1 and changed == len(grad.instrs)
    assert out.instrs[changed].op is Op.BITOR


def test_builder_folds_comparisons_of_a_bool_or_int_with_itself_only():
    b = Builder()
    x = b.leaf(Op.COORD, 0)
    c = b.op(Op.LT, x, b.f(1.0))
    i = b.op(Op.FTOI, x)
    assert b.const_value(b.op(Op.NE, c, c)) is False
    assert b.const_value(b.op(Op.EQ, i, i)) is True
    assert b.const_value(b.op(Op.LE, i, i)) is True
    assert b.const_value(b.op(Op.NE, x, x)) is None   # NaN != NaN


def _adelta_side(program: Program) -> Program:
    flag, outs = lazy_selects(program, program.outputs)
    outputs = [(n, program.instrs[v].args[1]) for n, v in program.outputs if v in outs]
    return Program(list(program.instrs), list(program.spans), outputs, dict(program.names), dict(program.meta))


def check_class_programs(shader: Shader, w: int, h: int, params=None, seed: int = 3) -> int:
    """At every flagged pixel around which only unit u changes (or none),
    the class program's Aδ gradient (all components) is the general
    program's, value for value; returns how many flagged pixels fell in a
    class."""
    program = gradient_program(shader.program, [Wrt(Op.PARAM, i) for i in range(shader.layout.size)])
    units = jc.jump_units(program)
    if not units:
        return 0
    probe, changed = jc.changed_units(program)
    probe = Program(probe.instrs, probe.spans, [("changed", changed), ("flag", lazy_selects(program, program.outputs)[0])],
                    probe.names, probe.meta)
    rng = np.random.default_rng(seed)
    seeds = {c: rng.standard_normal((h, w)).astype(np.float32) for c in "rgb"}
    inputs = EvalInputs(shader.values(params), shader.uniforms(w, h), seeds=seeds)
    where = evaluate(probe, w, h, inputs)
    changed, flag = where["changed"].astype(np.int64), where["flag"].astype(bool)
    general = evaluate(_adelta_side(program), w, h, inputs)
    covered = 0
    for allowed, bits in [((u,), 1 << i) for i, u in enumerate(units)] + [((), 0)]:
        one = jc.class_program(program, units, allowed)
        pixels = flag & (changed == bits)
        covered += int(pixels.sum())
        values = evaluate(one, w, h, inputs)
        for output, _ in one.outputs:
            np.testing.assert_array_equal(values[output][pixels], general[output][pixels],
                                          err_msg=f"class {allowed} {output}")
    return covered


@pytest.mark.parametrize("name", CORPUS)
def test_class_programs_equal_the_general_program_at_their_pixels(name):
    """On every corpus shader: the class programs are exact at their
    pixels, and some flagged pixels are in classes."""
    shader = Shader.load(str(ROOT / "corpus" / f"{name}.adsl"))
    program = gradient_program(shader.program, [Wrt(Op.PARAM, 0)])
    assert jc.jump_units(program) == jc.units_of(shader.program)
    assert check_class_programs(shader, 96, 72) > 0


@settings(max_examples=40, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(prog=S.programs(), size=S.sizes, data=st.data())
def test_class_programs_are_exact_on_generated_programs(prog, size, data):
    """The same on random well-typed programs (selects of Booleans, logic,
    loops, int conversions...), at parameter values anywhere in range."""
    shader = Shader.from_source(prog.source, "generated.adsl")
    check_class_programs(shader, *size, params=data.draw(S.param_values(prog), label="params"))


@pytest.fixture(scope="module")
def class_runtimes():
    """OpenCL runtimes with jump classes wherever a program has units (the
    threshold lowered to 0) and without any."""
    from adelta.runtime.opencl import OpenCLRuntime
    every = OpenCLRuntime(vector_width=8)
    for emitter in every._emitters.values():
        emitter.class_min_statements = 0
    return every, OpenCLRuntime(vector_width=8, jump_classes=False)


@settings(max_examples=12, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(prog=S.programs(), size=S.sizes, data=st.data())
def test_opencl_jump_classes_give_the_maps_of_one_edge_kernel(class_runtimes, prog, size, data):
    """The OpenCL split with jump classes forced on generated programs (the
    first kernel's word, the compaction's sort and padding, the switch
    kernel) gives the per-pixel maps of the split without them, value for
    value."""
    every, none = class_runtimes
    shader = Shader.from_source(prog.source, "generated.adsl")
    program = gradient_program(shader.program, [Wrt(Op.PARAM, i) for i in range(shader.layout.size)])
    w, h = size
    rng = np.random.default_rng(11)
    seeds = {c: rng.standard_normal((h, w)).astype(np.float32) for c in "rgb"}
    inputs = EvalInputs(shader.values(data.draw(S.param_values(prog), label="params")), shader.uniforms(w, h),
                        seeds=seeds)
    got, want = every.evaluate(program, w, h, inputs), none.evaluate(program, w, h, inputs)
    assert (every.kernel_source(program).class_edges is not None) == bool(jc.jump_units(program))
    for name in want:
        np.testing.assert_array_equal(got[name], want[name], err_msg=name)
