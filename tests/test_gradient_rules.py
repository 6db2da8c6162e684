"""The gradient rules on hand-built programs: the paper's worked examples
(section 4.2, appendix B), every rule's key set, and the AD limit."""

import numpy as np
import pytest

from adelta.runtime.backend import EvalInputs
from adelta.runtime.numpy import evaluate
from adelta.ir.ops import Op, OPS
from adelta.ir.program import Builder
from adelta.ir.verify import verify
from adelta.transform.gradient import Wrt, gradient_program
from adelta.ir.ad import PARTIALS
from adelta.transform.rules import GRAD_RULES

W, H = 24, 3
T = 0.3  # edge at x = 10 - t: between the pixel centres 9.5 and 10.5


def _heaviside_program(square):
    b = Builder()
    x = b.leaf(Op.COORD, 0)
    t = b.leaf(Op.PARAM, 0)
    h = b.op(Op.BTOF, b.op(Op.GT, b.sub(b.add(x, t), b.f(10.0)), b.f(0.0)))
    out = b.op(Op.POW, h, b.f(2.0)) if square else b.mul(h, h)
    for c in "rgb":
        b.output(c, out if c == "r" else b.f(0.0))
    verify(b.program)
    return b.program


def _grad(program, method):
    g = gradient_program(program, [Wrt(Op.PARAM, 0)], method)
    verify(g, stage="gradient")
    seeds = {c: np.ones((H, W), np.float32) for c in "rgb"}
    out = evaluate(g, W, H, EvalInputs(np.array([T]), seeds=seeds), dtype=np.float64)
    return out["d0"]


@pytest.mark.parametrize("square", [False, True], ids=["H*H", "H^2"])
def test_worked_example_gives_half_per_edge_pixel(square):
    g = _grad(_heaviside_program(square), "adelta")
    # the two pixels either side of the edge share the unit jump: 1/(2 eps) with eps one pixel
    np.testing.assert_allclose(g[:, 9], 0.5)
    np.testing.assert_allclose(g[:, 10], 0.5)
    mask = np.ones(W, bool)
    mask[[9, 10]] = False
    assert np.all(g[:, mask] == 0)
    # gradient theorem: the row total moves by 1 per unit of t
    np.testing.assert_allclose(g.sum(axis=1), 1.0)


@pytest.mark.parametrize("square", [False, True], ids=["H*H", "H^2"])
def test_plain_ad_gives_zero(square):
    g = _grad(_heaviside_program(square), "ad")
    assert np.all(g == 0)


def test_every_op_has_a_rule_or_is_a_leaf():
    for op, info in OPS.items():
        if info.kind == "leaf" or op is Op.NB:
            continue
        assert op in GRAD_RULES, op
    for op, info in OPS.items():
        if info.kind in ("smooth", "c0"):
            assert op in PARTIALS, op


SMOOTH_CASES = [
    (Op.SIN, [0.7]), (Op.COS, [0.7]), (Op.TAN, [0.4]), (Op.ASIN, [0.3]), (Op.ACOS, [0.3]),
    (Op.ATAN, [0.9]), (Op.SINH, [0.5]), (Op.COSH, [0.5]), (Op.TANH, [0.5]), (Op.ASINH, [0.5]),
    (Op.ACOSH, [1.5]), (Op.ATANH, [0.4]), (Op.EXP, [0.3]), (Op.LOG, [1.7]), (Op.EXP2, [0.3]),
    (Op.LOG2, [1.7]), (Op.SQRT, [1.7]), (Op.RSQRT, [1.7]), (Op.POW, [1.3, 2.2]),
    (Op.ATAN2, [0.4, 0.9]), (Op.ADD, [0.3, 0.5]), (Op.SUB, [0.3, 0.5]), (Op.MUL, [0.3, 0.5]),
    (Op.DIV, [0.3, 0.5]), (Op.NEG, [0.3]), (Op.ABS, [-0.4]), (Op.MIN, [0.3, 0.5]),
    (Op.MAX, [0.3, 0.5]),
]


@pytest.mark.parametrize("op,point", SMOOTH_CASES, ids=[c[0].value for c in SMOOTH_CASES])
def test_partials_match_central_differences(op, point):
    """Each smooth rule, alone: the gradient program's output against a
    central difference of the op's numpy semantics, per operand."""
    for i in range(len(point)):
        b = Builder()
        args = [b.leaf(Op.PARAM, j) for j in range(len(point))]
        out = b.op(op, *args)
        b.output("r", out)
        b.output("g", b.f(0.0))
        b.output("b", b.f(0.0))
        for method in ("ad", "adelta"):
            g = gradient_program(b.program, [Wrt(Op.PARAM, i)], method)
            verify(g, stage="gradient")
            seeds = {c: np.ones((1, 1)) for c in "rgb"}
            got = evaluate(g, 1, 1, EvalInputs(np.array(point), seeds=seeds), dtype=np.float64)[f"d{i}"][0, 0]
            h = 1e-6
            hi = list(point)
            lo = list(point)
            hi[i] += h
            lo[i] -= h
            fn = OPS[op].numpy
            want = (fn(*map(np.float64, hi)) - fn(*map(np.float64, lo))) / (2 * h)
            assert got == pytest.approx(want, rel=1e-5, abs=1e-7), (op, i, method)


def test_select_dirac_term_matches_jump_times_edge_speed():
    """select(x > c(t), l, r) with a constant jump: per-row total of the
    gradient equals -(l - r) dc/dt (the edge moves against t)."""
    b = Builder()
    x = b.leaf(Op.COORD, 0)
    t = b.leaf(Op.PARAM, 0)
    edge = b.mul(b.f(3.0), t)  # edge at x = 3t
    out = b.select(b.op(Op.GT, x, edge), b.f(0.8), b.f(0.2))
    np.testing.assert_allclose(_row_totals(b, out), -(0.8 - 0.2) * 3.0, rtol=1e-6)


def _row_totals(b, out, t=3.37):
    """Per-row sums of the Aδ gradient of the red output ``out`` (built in
    ``b`` from fragCoord.x and parameter 0, set to ``t``)."""
    b.output("r", out)
    b.output("g", b.f(0.0))
    b.output("b", b.f(0.0))
    g = gradient_program(b.program, [Wrt(Op.PARAM, 0)], "adelta")
    seeds = {c: np.ones((H, W)) for c in "rgb"}
    d = evaluate(g, W, H, EvalInputs(np.array([t]), seeds=seeds), dtype=np.float64)["d0"]
    return d.sum(axis=1)


@pytest.mark.parametrize("op", [Op.ABS, Op.MIN, Op.MAX])
def test_kinked_function_of_a_jump_takes_its_jump(op):
    """abs, min and max of a value that jumps across their kink: the Dirac
    term is the function's own jump times the edge speed (the derivative
    at one side would give abs(select(.., -0.5, 1.0)) a jump of 1.5, not
    0.5)."""
    b = Builder()
    x = b.leaf(Op.COORD, 0)
    t = b.leaf(Op.PARAM, 0)
    inner = b.select(b.op(Op.GT, x, b.mul(b.f(3.0), t)), b.f(-0.5), b.f(1.0))
    out = {Op.ABS: lambda: b.op(Op.ABS, inner), Op.MIN: lambda: b.op(Op.MIN, inner, b.f(0.25)),
           Op.MAX: lambda: b.op(Op.MAX, inner, b.f(0.25))}[op]()
    jump = {Op.ABS: 0.5 - 1.0, Op.MIN: -0.5 - 0.25, Op.MAX: 0.25 - 1.0}[op]  # right side minus left
    np.testing.assert_allclose(_row_totals(b, out), -jump * 3.0, rtol=1e-6)


def test_two_discontinuities_in_one_kernel_are_nullified():
    """Two independent edges between the same pair of pixel centres: every
    kernel that samples them sees two flips, so it contributes nothing
    (section 6); one edge alone is not nullified."""
    def program(two):
        b = Builder()
        x = b.leaf(Op.COORD, 0)
        t = b.leaf(Op.PARAM, 0)
        out = b.op(Op.BTOF, b.op(Op.GT, x, b.add(t, b.f(10.0))))
        if two:
            out = b.add(out, b.op(Op.BTOF, b.op(Op.GT, x, b.add(t, b.f(10.2)))))
        b.output("r", out)
        b.output("g", b.f(0.0))
        b.output("b", b.f(0.0))
        return b.program

    seeds = {c: np.ones((1, W)) for c in "rgb"}
    for two, total in ((False, -1.0), (True, 0.0)):
        g = gradient_program(program(two), [Wrt(Op.PARAM, 0)], "adelta")
        d = evaluate(g, W, 1, EvalInputs(np.array([0.0]), seeds=seeds), dtype=np.float64)["d0"]
        assert d.sum() == pytest.approx(total)
        if two:
            assert np.all(d == 0)


def test_a_flip_caused_by_a_jump_is_not_a_second_discontinuity():
    """H(mod(x - t, 8) < 3) turns on where the mod jumps (its floor flips)
    and off where it crosses 3.  At the jump the comparison flips because
    its operand jumps over 3, not by crossing it: one discontinuity (the
    paper's Definition 9), whose Dirac term the two rules compose; counting
    the comparison as a second one nullified every such edge (a wedge's
    start edge, the boundaries of floor() stripes)."""
    b = Builder()
    x = b.leaf(Op.COORD, 0)
    t = b.leaf(Op.PARAM, 0)
    u = b.sub(x, t)
    rel = b.sub(u, b.mul(b.f(8.0), b.op(Op.FLOOR, b.div(u, b.f(8.0)))))
    out = b.op(Op.BTOF, b.op(Op.LT, rel, b.f(3.0)))
    b.output("r", out)
    b.output("g", b.f(0.0))
    b.output("b", b.f(0.0))
    g = gradient_program(b.program, [Wrt(Op.PARAM, 0)], "adelta")
    seeds = {c: np.ones((1, W)) for c in "rgb"}
    d = evaluate(g, W, 1, EvalInputs(np.array([3.37]), seeds=seeds), dtype=np.float64)["d0"][0]
    for start in (3.37, 11.37, 19.37):   # the pixel there turns off as t grows
        window = slice(int(start) - 1, int(start) + 2)
        assert d[window].sum() == pytest.approx(-1.0, abs=1e-6)
    for end in (6.37, 14.37, 22.37):      # and the one past the end turns on
        window = slice(int(end) - 1, int(end) + 2)
        assert d[window].sum() == pytest.approx(1.0, abs=1e-6)


def test_a_hidden_edge_does_not_nullify_a_visible_one():
    """Two edges at the same place, one in each branch of a select on y:
    in each row only the taken branch's edge carries an adjoint, so its
    kernel samples one discontinuity and keeps its gradient (a kernel
    counting the hidden edge too would be nullified)."""
    height = 4
    b = Builder()
    x, y = b.leaf(Op.COORD, 0), b.leaf(Op.COORD, 1)
    t, s = b.leaf(Op.PARAM, 0), b.leaf(Op.PARAM, 1)

    def step(p):
        return b.op(Op.BTOF, b.op(Op.GT, b.sub(b.add(x, p), b.f(10.0)), b.f(0.0)))
    out = b.select(b.op(Op.GT, y, b.f(2.0)), step(t), step(s))
    for c in "rgb":
        b.output(c, out if c == "r" else b.f(0.0))
    verify(b.program)
    g = gradient_program(b.program, [Wrt(Op.PARAM, 0), Wrt(Op.PARAM, 1)])
    verify(g, stage="gradient")
    seeds = {c: np.ones((height, W), np.float32) for c in "rgb"}
    res = evaluate(g, W, height, EvalInputs(np.array([T, T]), seeds=seeds), dtype=np.float64)
    # row 3 (y = 3.5) shows the t edge, row 0 (y = 0.5) the s edge; neither
    # row's vertical neighbours change branch
    np.testing.assert_allclose(res["d0"][3].sum(), 1.0)
    np.testing.assert_allclose(res["d1"][3].sum(), 0.0)
    np.testing.assert_allclose(res["d1"][0].sum(), 1.0)
    np.testing.assert_allclose(res["d0"][0].sum(), 0.0)
