"""Where a value may be non-zero (``adelta.transform.sparsity``): each rule
alone, and the AD side of a lazy gradient guarded by it."""

import numpy as np

from adelta.runtime.backend import EvalInputs
from adelta.runtime.numpy import evaluate
from adelta.ir.ops import Op
from adelta.ir.program import LAZY, Builder, Program
from adelta.transform.sparsity import FALSE, TRUE, nonzero_condition, nonzero_conditions


def _pixel_builder():
    b = Builder()
    x, y = b.leaf(Op.COORD, 0), b.leaf(Op.COORD, 1)
    return b, x, y


def test_selects_give_their_condition_sums_the_union():
    b, x, y = _pixel_builder()
    c = b.op(Op.LT, x, b.f(3.0))
    d = b.op(Op.GT, y, b.f(2.0))
    taken = b.select(c, b.mul(x, y), b.f(0.0))
    untaken = b.select(d, b.f(0.0), x)
    total = b.add(taken, untaken)
    zero, sine = b.f(0.0), b.op(Op.SIN, taken)
    cond = nonzero_conditions(b.program)
    assert cond[taken] == {(TRUE, c)}
    assert cond[untaken] == {(FALSE, d)}
    assert cond[total] == {(TRUE, c), (FALSE, d)}
    assert cond[zero] == frozenset()
    assert cond[x] is None and cond[sine] is None   # sin(0) = 0, but no rule says so


def test_an_adjoint_keeps_its_condition_through_a_partial():
    """adjoint * partial: the adjoint's condition (which branch the pixel
    takes), not the partial's (which face of a box), even where the two
    are equally narrow."""
    b, x, y = _pixel_builder()
    seed = b.leaf(Op.SEED, "r")
    hit = b.op(Op.LT, x, b.f(3.0))
    face = b.op(Op.GT, y, b.f(2.0))
    partial = b.select(face, y, b.f(0.0))
    adjoint = b.select(hit, seed, b.f(0.0))
    product = b.mul(partial, adjoint)
    unconditional = b.mul(partial, b.mul(x, seed))
    cond = nonzero_conditions(b.program)
    assert cond[product] == {(TRUE, hit)}
    assert cond[unconditional] == {(TRUE, face)}   # no condition on the adjoint side


def test_a_zero_guard_takes_the_guarded_value_and_uniform_conditions_are_no_use():
    b, x, y = _pixel_builder()
    seed = b.leaf(Op.SEED, "r")
    hit = b.op(Op.LT, x, b.f(3.0))
    adjoint = b.select(hit, seed, b.f(0.0))
    guarded = b.select(b.op(Op.EQ, adjoint, b.f(0.0)), b.f(0.0), b.mul(adjoint, b.op(Op.LOG, y)))
    p = b.leaf(Op.PARAM, 0)
    uniform = b.select(b.op(Op.GT, p, b.f(0.0)), seed, b.f(0.0))
    cond = nonzero_conditions(b.program)
    assert cond[guarded] == {(TRUE, hit)}
    assert cond[uniform] is None


def test_nonzero_condition_is_a_mask_outside_which_the_values_are_zero():
    b, x, y = _pixel_builder()
    seed = b.leaf(Op.SEED, "r")
    left = b.select(b.op(Op.LT, x, b.f(3.0)), seed, b.f(0.0))
    low = b.select(b.op(Op.LT, y, b.f(2.0)), b.mul(seed, x), b.f(0.0))
    mask = nonzero_condition(b, [left, low])
    assert nonzero_condition(b, [left, seed]) is None
    program = Program(list(b.program.instrs), list(b.program.spans),
                      [("mask", mask), ("left", left), ("low", low)], {}, {})
    w, h = 7, 5
    out = evaluate(program, w, h, EvalInputs(np.zeros(1), seeds={"r": np.ones((h, w))}))
    outside = ~out["mask"].astype(bool)
    assert outside.any() and (~outside).any()
    assert np.all(out["left"][outside] == 0) and np.all(out["low"][outside] == 0)


def test_lazy_gradient_guards_its_ad_side_where_no_branch_reaches_a_parameter():
    """A coloured disk on a background of constant colour: the AD side of
    the disk colour's gradient is select(reaches, AD, 0) with ``reaches``
    false on the background, and the guard changes no value."""
    from adelta.transform.gradient import Wrt, gradient_program
    b, x, y = _pixel_builder()
    cx, r, colour = (b.leaf(Op.PARAM, i) for i in range(3))
    dx = b.sub(x, cx)
    inside = b.op(Op.LT, b.add(b.mul(dx, dx), b.mul(y, y)), b.mul(r, r))
    col = b.select(inside, colour, b.f(0.25))
    for c in "rgb":
        b.output(c, col)
    wrt = [Wrt(Op.PARAM, i) for i in range(3)]
    lazy = gradient_program(b.program, wrt)
    full = gradient_program(b.program, wrt, lazy=False)
    outer = lazy.instrs[dict(lazy.outputs)["d2"]]
    assert outer.op is Op.SELECT and outer.attr == LAZY
    ad_side = lazy.instrs[outer.args[2]]
    assert ad_side.op is Op.SELECT and ad_side.attr == LAZY
    w, h = 24, 16
    seeds = {c: np.ones((h, w)) for c in "rgb"}
    inputs = EvalInputs(np.array([10.0, 6.0, 0.8]), seeds=seeds)
    probe = Program(list(lazy.instrs), list(lazy.spans), [("reaches", ad_side.args[0])], {}, {})
    reaches = evaluate(probe, w, h, inputs)["reaches"].astype(bool)
    assert reaches.any() and not reaches.all()
    got, want = evaluate(lazy, w, h, inputs, dtype=np.float64), evaluate(full, w, h, inputs, dtype=np.float64)
    for name in want:
        np.testing.assert_array_equal(got[name], want[name])
