"""The gradient transform: a forward program to a per-pixel gradient program.

Given a forward program (outputs ``r``, ``g``, ``b``) it builds one IR
program that, at every pixel, computes dL/d(leaf) for the requested
parameter components (and random-variable scales), seeded by
dL/d(colour) through the ``seed`` leaves ``r``, ``g``, ``b``: one reverse
pass serves all output channels (paper section 6).

``method="ad"`` is plain reverse-mode AD (the taken branch only).

``method="adelta"`` applies the paper's rules (``adelta.transform.rules``)
once per pre-filtering kernel: U[0, Δx] and U[-Δx, 0] on each image axis,
whose far sample is the neighbouring pixel (``nb``).  Per axis the two
kernels are averaged; a kernel that samples more than one discontinuity
is nullified (section 6); the axis whose discontinuity changes fastest
along it (largest |Δc|, the one closest to perpendicular to the edge,
section 6.1) is chosen per pixel.  Values that do not depend on the
sampling axes are their own neighbours, so the rules collapse to AD there
without any neighbour read (section 6.2): the builder's hash-consing makes
those cases free.

The output program reads neighbour values only of forward values; its
backends evaluate it with a one-pixel margin around the image.
"""

from __future__ import annotations

from dataclasses import dataclass

from adelta.ir.ops import Op, OPS
from adelta.ir.passes import eliminate_dead_code, rebuild
from adelta.ir.program import Builder, Instr, Program, STOPGRAD
from adelta.sema.continuity import Continuity, analyse
from adelta.transform.rules import GRAD_RULES, MissingGradientRule

NO_FLIP = 1e8  # sentinel |Δc| of a kernel that sampled no discontinuity
LINEAR_OPS = frozenset({Op.ADD, Op.SUB, Op.NEG, Op.ITOF, Op.BTOF, Op.BTOI, Op.SELECT})
METHODS = ("adelta", "ad")


@dataclass(frozen=True)
class Wrt:
    """What to differentiate with respect to: leaf op and its attribute."""

    op: Op
    index: int

    @property
    def name(self) -> str:
        return f"{'d' if self.op is Op.PARAM else 's'}{self.index}"


class KernelContext:
    """What the rules see while building one kernel's reverse pass."""

    def __init__(self, b: Builder, info: Continuity, n_forward: int, direction: int | None, adelta: bool):
        self.b = b
        self.info = info
        self.n_forward = n_forward
        self.direction = direction
        self.adelta = adelta
        self.flip_count = b.f(0.0)
        self.min_delta = b.f(NO_FLIP)

    def ins(self, k: int) -> Instr:
        return self.b.program.instrs[k]

    def disc(self, k: int) -> bool:
        return k < self.n_forward and self.info.disc[k]

    def x_dependent(self, k: int) -> bool:
        return k < self.n_forward and self.info.xdep[k]

    def sampled(self, k: int) -> bool:
        """Both discontinuous and sampled along the axes: such operands
        take the two-sided rules."""
        return self.adelta and self.disc(k) and self.x_dependent(k)

    def nb(self, k: int) -> int:
        if self.direction is None or not self.x_dependent(k):
            return k
        return self.b.op(Op.NB, k, attr=self.direction)

    def record_flip(self, flipped: int, adj: int, abs_delta: int):
        b = self.b
        active = b.and_(flipped, b.op(Op.NE, adj, b.f(0.0)))
        self.flip_count = b.add(self.flip_count, b.op(Op.BTOF, active))
        self.min_delta = b.select(active, b.op(Op.MIN, self.min_delta, abs_delta), self.min_delta)


def reverse_pass(b: Builder, forward: Program, info: Continuity, seeds: dict[int, int],
                 wrt: list[Wrt], ctx: KernelContext) -> dict[Wrt, int]:
    """Accumulate adjoints from the outputs back to the leaves."""
    n = len(forward.instrs)
    unsafe = may_be_nonfinite(forward)
    adj: dict[int, int] = dict(seeds)
    leaves = {}
    for w in wrt:
        for k, ins in enumerate(forward.instrs):
            if ins.op is w.op and ins.attr == w.index:
                leaves[k] = w
    for k in range(n - 1, -1, -1):
        a = adj.get(k)
        if a is None or b.is_const(a, 0.0):
            continue
        ins = forward.instrs[k]
        if not ins.args or ins.attr == STOPGRAD:
            continue
        if ins.type == "b" and ins.op not in (Op.LT, Op.LE, Op.GT, Op.GE, Op.EQ, Op.NE,
                                               Op.AND, Op.OR, Op.XOR, Op.NOT, Op.SELECT):
            continue
        if ins.type == "i" and ins.op in (Op.DIV, Op.IMOD):
            continue
        rule = GRAD_RULES.get(ins.op)
        if rule is None:
            raise MissingGradientRule(ins.op, forward.spans[k])
        b.span = forward.spans[k]
        zero_adjoint = None
        guard = ins.op not in LINEAR_OPS and (unsafe[k] or any(unsafe[x] for x in ins.args))
        for operand, contribution in rule(ctx, k, a):
            if b.is_const(contribution, 0.0):
                continue
            if guard:
                # 0 * (a NaN of an untaken branch) must stay 0
                if zero_adjoint is None:
                    zero_adjoint = b.op(Op.EQ, a, b.f(0.0))
                contribution = b.select(zero_adjoint, b.f(0.0), contribution)
            if forward.instrs[operand].type == "i" and forward.instrs[operand].op is Op.CONST:
                continue
            prev = adj.get(operand)
            adj[operand] = contribution if prev is None else b.add(prev, contribution)
    zero = b.f(0.0)
    out = {w: zero for w in wrt}
    for k, w in leaves.items():
        if k in adj:
            out[w] = b.add(out[w], adj[k]) if not b.is_const(out[w], 0.0) else adj[k]
    return out


# Operations that can turn finite operands into an infinity or a NaN.
PARTIAL_OPS = frozenset({Op.DIV, Op.SQRT, Op.RSQRT, Op.LOG, Op.LOG2, Op.POW, Op.ASIN, Op.ACOS,
                         Op.ATANH, Op.ACOSH, Op.TAN, Op.EXP, Op.EXP2, Op.SINH, Op.COSH})


def may_be_nonfinite(program: Program) -> list[bool]:
    """Values that may be infinite or NaN for finite inputs (where an
    untaken branch may hold a NaN that a zero adjoint must not pick up)."""
    out = [False] * len(program.instrs)
    for k, ins in enumerate(program.instrs):
        if ins.op is Op.CONST:
            v = ins.attr[1] if ins.type == "f" else "0"
            out[k] = ins.type == "f" and v in ("inf", "-inf", "nan")
        elif ins.op in PARTIAL_OPS:
            out[k] = True
        elif ins.args:
            out[k] = any(out[a] for a in ins.args)
    return out


def gradient_program(forward: Program, wrt: list[Wrt], method: str = "adelta",
                     info: Continuity | None = None, axis_output: bool = False) -> Program:
    """Build the per-pixel gradient program (outputs named ``Wrt.name``).
    With ``axis_output`` (adelta only) one more output, ``axis``: 1.0 where
    the pixel's gradient came from the x-axis kernels, 0.0 from y, 2.0 where
    neither axis sampled a discontinuity (the error metric needs it)."""
    if method not in METHODS:
        raise ValueError(f"unknown gradient method {method!r}")
    info = info or analyse(forward)
    base = Program(list(forward.instrs), list(forward.spans), [], dict(forward.names), dict(forward.meta))
    b = Builder(base)
    n = len(forward.instrs)
    seeds: dict[int, int] = {}
    for channel, v in forward.outputs:
        s = b.leaf(Op.SEED, channel)
        seeds[v] = b.add(seeds[v], s) if v in seeds else s
    if method == "ad":
        ctx = KernelContext(b, info, n, None, adelta=False)
        grads = reverse_pass(b, forward, info, seeds, wrt, ctx)
        for w in wrt:
            b.output(w.name, grads[w])
    else:
        kernels = []
        for direction in range(4):
            ctx = KernelContext(b, info, n, direction, adelta=True)
            grads = reverse_pass(b, forward, info, seeds, wrt, ctx)
            kernels.append((ctx, grads))
        _combine_kernels(b, kernels, wrt, axis_output)
    program = eliminate_dead_code(b.program)
    program.meta.pop("remap", None)
    program.meta["stage"] = "gradient"
    program.meta["method"] = method
    return program


def _combine_kernels(b: Builder, kernels, wrt, axis_output: bool = False):
    """Average each axis's two kernels (nullifying a kernel that sampled
    more than one discontinuity) and pick the axis per pixel."""
    one = b.f(1.0)
    half = b.f(0.5)
    zero = b.f(0.0)
    valid = [b.op(Op.LE, ctx.flip_count, one) for ctx, _ in kernels]
    m_x = b.op(Op.MIN, kernels[0][0].min_delta, kernels[1][0].min_delta)
    m_y = b.op(Op.MIN, kernels[2][0].min_delta, kernels[3][0].min_delta)
    sentinel = b.f(NO_FLIP)
    x_saw = b.op(Op.LT, m_x, sentinel)
    y_saw = b.op(Op.LT, m_y, sentinel)
    choose_x = b.or_(b.not_(y_saw), b.and_(x_saw, b.op(Op.GE, m_x, m_y)))
    for w in wrt:
        g = [b.select(valid[i], kernels[i][1][w], zero) for i in range(4)]
        gx = b.mul(half, b.add(g[0], g[1]))
        gy = b.mul(half, b.add(g[2], g[3]))
        b.output(w.name, b.select(choose_x, gx, gy))
    if axis_output:
        none_saw = b.not_(b.or_(x_saw, y_saw))
        b.output("axis", b.select(none_saw, b.f(2.0), b.select(choose_x, one, zero)))


def add_random_variables(forward: Program, components: list[int]) -> Program:
    """Paper section 7.2: parameter component i becomes
    ``p_i + scale_i * u_i(pixel)`` with ``u`` uniform in [-0.5, 0.5) per
    pixel and iteration; ``scale`` leaves are inputs (0 disables)."""
    wanted = set(components)

    def noisy(b: Builder, ins: Instr):
        if ins.op is not Op.PARAM or ins.attr not in wanted:
            return None
        p = b._add(Instr(Op.PARAM, (), "f", ins.attr))
        return b.add(p, b.mul(b.leaf(Op.SCALE, ins.attr), b.leaf(Op.NOISE, ins.attr)))

    program = rebuild(forward, noisy)
    program.meta.pop("remap", None)
    program.meta["random_vars"] = sorted(wanted)
    return program
