"""The gradient transform: a forward program to a per-pixel gradient program.

Given a forward program (outputs ``r``, ``g``, ``b``) it builds one IR
program that, at every pixel, computes dL/d(leaf) for the requested
parameter components (and random-variable scales), seeded by
dL/d(colour) through the ``seed`` leaves ``r``, ``g``, ``b``: one reverse
pass serves all output channels (paper section 6).

``method="ad"`` is plain reverse-mode AD (the taken branch only).

``method="adelta"`` applies the paper's rules (``adelta.transform.rules``)
for four pre-filtering kernels: U[0, Δx] and U[-Δx, 0] on each image axis,
whose far sample is the neighbouring pixel (``nb``).  Per axis the two
kernels are averaged; a kernel that samples more than one discontinuity
(with a non-zero adjoint) is nullified (section 6); the axis whose
discontinuity changes fastest along it (largest |Δc|, the one closest to
perpendicular to the edge, section 6.1) is chosen per pixel.  The result
is ``sum_k w_k * grad_k`` with per-pixel kernel weights ``w_k``.

One reverse pass computes it.  The weights are decided first, from forward
values only (``kernel_flips``: which discontinuities each kernel samples,
and whether their adjoint may be non-zero).  The reverse pass then keeps
one adjoint per kernel only where the kernels' rules differ: a value keeps
four adjoints while some rule at or below it reads neighbour samples, and
folds them into the weighted sum as soon as nothing below it does, so that
the smooth parts of the program (the distance functions under a
comparison, the parameters' arithmetic) are differentiated once, not four
times.  Values that do not depend on the sampling axes are their own
neighbours, so the rules collapse to AD there without any neighbour read
(section 6.2): the builder's hash-consing makes those cases free.

With ``lazy`` (the default) each output is ``select(sampled, Aδ, AD)``:
``sampled`` is set where some kernel may sample a jump that an output
sees (``sampled_anything``: liveness from the pixel's own values, a
superset of every kernel's), and the AD side is ``select(reaches, AD,
0)`` where ``reaches`` says which pixels' branches reach a parameter at
all (``adelta.transform.sparsity``), so that backends may skip either.
``sampled`` is ``OR(sampled_x, sampled_y)`` tagged ``AXES`` (``axis_flags``):
where only one axis's kernels may sample a jump, that axis is the one
chosen, and a backend may use the program with its axis choice (tagged
``AXIS_CHOICE``) fixed there (``axis_specialised``).

The output program reads neighbour values only of forward values; its
backends evaluate it with a one-pixel margin around the image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from adelta.ir.continuity import Continuity, analyse
from adelta.ir.ops import NEIGHBOURS, Op
from adelta.ir.passes import FORWARD_VALUES, eliminate_dead_code, rebuild, specialise
from adelta.ir.program import LAZY, STOPGRAD, Builder, Instr, Program, const_attr_value
from adelta.transform.context import KernelContext, march_dependence
from adelta.transform.jump_classes import MAX_UNITS, axis_changes, pack_units, units_of
from adelta.transform.occlusion import hit_flags, occlusion_flip, occlusion_terms
from adelta.transform.sparsity import nonzero_condition
from adelta.transform.rules import FLIP_RULES, GRAD_RULES, MissingGradientRule, live_operands, reads_neighbours

NO_FLIP = 1e8  # sentinel |Δc| of a kernel that sampled no discontinuity
LINEAR_OPS = frozenset({Op.ADD, Op.SUB, Op.NEG, Op.ITOF, Op.BTOF, Op.BTOI, Op.SELECT})
METHODS = ("adelta", "ad")
KERNELS = 4  # x+, x-, y+, y-: the NB directions


@dataclass(frozen=True)
class Wrt:
    """What to differentiate with respect to: leaf op and its attribute."""

    op: Op
    index: int

    @property
    def name(self) -> str:
        return f"{'d' if self.op is Op.PARAM else 's'}{self.index}"


def _receives_adjoint(forward: Program, k: int) -> bool:
    """Whether value k's rule runs at all (the reverse pass's skips)."""
    ins = forward.instrs[k]
    if not ins.args or ins.attr == STOPGRAD:
        return False
    if ins.type == "b" and ins.op not in (Op.LT, Op.LE, Op.GT, Op.GE, Op.EQ, Op.NE,
                                           Op.AND, Op.OR, Op.XOR, Op.NOT, Op.SELECT):
        return False
    if ins.type == "i" and ins.op in (Op.DIV, Op.IMOD):
        return False
    return True


def liveness(b: Builder, forward: Program, seeds: dict[int, int], ctx: KernelContext) -> dict[int, int]:
    """{value: whether its adjoint may be non-zero} for the values whose
    rule runs, in reverse program order: a backward pass of Booleans
    mirroring the rules' structural zeros (``rules.live_operands``)."""
    live: dict[int, int] = {v: b.b(True) for v in seeds}
    out: dict[int, int] = {}
    for k in range(len(forward.instrs) - 1, -1, -1):
        here = live.get(k)
        if here is None or b.is_const(here, False) or not _receives_adjoint(forward, k):
            continue
        out[k] = here
        for operand, alive in live_operands(ctx, k, here):
            if b.is_const(alive, False):
                continue
            prev = live.get(operand)
            live[operand] = alive if prev is None else b.or_(prev, alive)
    return out


def kernel_flips(b: Builder, forward: Program, seeds: dict[int, int], ctx: KernelContext):
    """(flip count, smallest |Δc|) of one kernel, from forward values: the
    discontinuities it samples whose adjoint may be non-zero (a backward
    pass of Booleans mirroring the rules' structural zeros).

    A flip whose operand jumps with another flip of the same kernel is that
    discontinuity's consequence, not a second one (the paper's Definition 9
    counts the H(g) whose g crosses 0; ``H(rel < sweep)`` with ``rel =
    mod(angle - start, 2 pi)`` flips at a wedge's start edge because the
    mod jumps, its g jumping over 0): it is neither counted nor used for
    the axis choice, and its rule composes with the jump's by the chain
    rule.  A forward pass after the liveness pass marks the values such
    flips make jump (from live flips only, so that it reads no neighbour
    the count did not already need)."""
    active_flips: dict[int, tuple[int, int]] = {}
    for k, here in liveness(b, forward, seeds, ctx).items():
        flip_rule = FLIP_RULES.get(forward.instrs[k].op)
        flip = flip_rule(ctx, k) if flip_rule else None
        if flip is not None:
            active_flips[k] = (b.and_(flip[0], here), flip[1])
    count = b.f(0.0)
    smallest = b.f(NO_FLIP)
    jumped: dict[int, int] = {}
    deps = b.__dict__.get("_march_deps")
    if deps is None:
        deps = b.__dict__["_march_deps"] = march_dependence(b.program, ctx.n_forward)
    on_surface: dict[frozenset, int] = {}   # a hit-point flip already counted, per set of marches
    for k, ins in enumerate(forward.instrs):
        if not ctx.sampled(k) or ins.attr == STOPGRAD:
            continue   # continuous, the same at both samples, or a gradient stop
        up = None
        for a in ins.args:
            u = jumped.get(a)
            if u is not None:
                up = u if up is None else b.or_(up, u)
        if k in active_flips:
            active, size = active_flips[k]
            own = active if up is None else b.and_(active, b.not_(up))
            if k < len(deps) and deps[k]:
                # flips of functions of one marched surface's hit point
                # (sampled only where both rays see that surface,
                # ``march_gate``) are one feature curve crossed by the hit
                # point between the two rays: the normal's sub-surface
                # mask and the user's own material test at a crease of
                # a min() (appendix D.2) count once
                seen = on_surface.get(deps[k])
                on_surface[deps[k]] = own if seen is None else b.or_(seen, own)
                if seen is not None:
                    own = b.and_(own, b.not_(seen))
            smallest = b.select(own, b.op(Op.MIN, smallest, size), smallest)
            count = b.add(count, b.op(Op.BTOF, own))
            up = active if up is None else b.or_(up, active)
        if up is not None:
            jumped[k] = up
    if ctx.adelta:
        for k in hit_flags(forward, len(forward.instrs)):
            # a march's occluding contour (``adelta.transform.occlusion``)
            own, size = occlusion_flip(ctx, k, list(seeds))
            smallest = b.select(own, b.op(Op.MIN, smallest, size), smallest)
            count = b.add(count, b.op(Op.BTOF, own))
    return count, smallest


def kernel_weights(b: Builder, flips, axis: str | None = None):
    """Per-pixel weight of each kernel (section 6, 6.1): 1/2 on each valid
    kernel of the chosen axis (``axis`` "x" or "y": that axis at every
    pixel); also (choose_x, x_saw, y_saw)."""
    one, zero, half = b.f(1.0), b.f(0.0), b.f(0.5)
    valid = [b.op(Op.LE, count, one) for count, _ in flips]
    m_x = b.op(Op.MIN, flips[0][1], flips[1][1])
    m_y = b.op(Op.MIN, flips[2][1], flips[3][1])
    sentinel = b.f(NO_FLIP)
    x_saw = b.op(Op.LT, m_x, sentinel)
    y_saw = b.op(Op.LT, m_y, sentinel)
    choose_x = b.or_(b.not_(y_saw), b.and_(x_saw, b.op(Op.GE, m_x, m_y)))
    if axis is not None:
        choose_x = b.b(axis == "x")
    elif not b.is_const(choose_x):
        choose_x = b._add(Instr(Op.AND, (choose_x, b.b(True)), "b", AXIS_CHOICE))  # ``axis_specialised``
    on_axis = [choose_x, choose_x, b.not_(choose_x), b.not_(choose_x)]
    weights = [b.select(b.and_(valid[d], on_axis[d]), half, zero) for d in range(KERNELS)]
    return weights, (choose_x, x_saw, y_saw)


AXES = ("axes",)  # attr of the lazy flag OR(sampled_x, sampled_y): the axes' flags kept apart
AXIS_CHOICE = ("axis-choice",)  # attr of an AND(choose_x, true): the per-pixel axis choice


def axis_flags(program: Program, flag: int) -> tuple[int, int] | None:
    """(sampled_x, sampled_y) of a gradient program's lazy flag, or None."""
    ins = program.instrs[flag]
    return ins.args if ins.op is Op.OR and ins.attr == AXES else None


def axis_specialised(program: Program, axis: str) -> Program:
    """The gradient program at pixels whose jumps lie along one axis: its
    axis choice made ``axis`` ("x" or "y") and folded away (the other
    axis's flip tests and neighbours drop out).  At such pixels its
    outputs are those of ``program``, bit for bit: there the other axis's
    kernels count no flip, so the choice is ``axis`` already."""
    out = specialise(program, {k: axis == "x" for k, ins in enumerate(program.instrs) if ins.attr == AXIS_CHOICE})
    out.meta["axis"] = axis
    return out


def neighbour_cone(forward: Program, ctx: KernelContext) -> list[bool]:
    """Values at or above (towards the leaves) a rule that reads neighbour
    samples: their adjoints differ between kernels."""
    out = [False] * len(forward.instrs)
    for k, ins in enumerate(forward.instrs):
        here = _receives_adjoint(forward, k) and ins.op in GRAD_RULES and reads_neighbours(ctx, k)
        out[k] = here or any(out[a] for a in ins.args)
    return out


def reverse_pass(b: Builder, forward: Program, seeds: dict[int, int], wrt: list[Wrt],
                 contexts: list[KernelContext], weights: list[int],
                 shared: KernelContext) -> dict[Wrt, int]:
    """Accumulate adjoints from the outputs back to the leaves, for all
    kernels at once: returns sum_k weights[k] * dL_k/d(leaf).

    Each value's adjoint is a list (one per kernel; entries equal while the
    kernels agree) plus an already-weighted part; the list folds into the
    weighted part at the first value below which no rule reads a
    neighbour."""
    n = len(forward.instrs)
    m = len(contexts)
    unsafe = may_be_nonfinite(forward)
    cone = neighbour_cone(forward, shared)
    total = weights[0]
    for w in weights[1:]:
        total = b.add(total, w)
    per: dict[int, list[int]] = {v: [s] * m for v, s in seeds.items()}
    for ctx in contexts:
        ctx.seeds = seeds  # (a silhouette's jump at its virtual hit, ``transform.limb``)
    weighted: dict[int, int] = {}
    if shared.adelta:
        # the marches' occluding contours: the output's jump across the
        # pair, to the values the front surface's SDF is computed from
        # (``adelta.transform.occlusion``)
        zero = b.f(0.0)
        for k in hit_flags(forward, n):
            for d, ctx in enumerate(contexts):
                for v, c in occlusion_terms(ctx, k, seeds):
                    values = per.setdefault(v, [zero] * m)
                    values[d] = c if b.is_const(values[d], 0.0) else b.add(values[d], c)

    def accumulate(table, operand, value):
        prev = table.get(operand)
        table[operand] = value if prev is None else b.add(prev, value)

    def folded(adj):
        """The terms of sum_k weights[k] * adj[k] (total * adj where the
        kernels agree)."""
        if len(set(adj)) == 1:
            return [b.mul(total, adj[0])]
        return [b.mul(w, a) for w, a in zip(weights, adj)]

    def contributions(ctx, k, a, guard):
        zero_adjoint = None
        for operand, contribution in GRAD_RULES[forward.instrs[k].op](ctx, k, a):
            if b.is_const(contribution, 0.0):
                continue
            if forward.instrs[operand].type == "i" and forward.instrs[operand].op is Op.CONST:
                continue
            if guard:
                # 0 * (a NaN of an untaken branch) must stay 0
                if zero_adjoint is None:
                    zero_adjoint = b.op(Op.EQ, a, b.f(0.0))
                contribution = b.select(zero_adjoint, b.f(0.0), contribution)
            yield operand, contribution

    leaves = {}
    for w in wrt:
        for k, ins in enumerate(forward.instrs):
            if ins.op is w.op and ins.attr == w.index:
                leaves[k] = w
    for k in range(n - 1, -1, -1):
        ins = forward.instrs[k]
        adj = per.get(k)
        if adj is not None and all(b.is_const(a, 0.0) for a in adj):
            del per[k]
            adj = None
        if adj is not None and not cone[k] and (len(set(adj)) > 1 or k in weighted):
            # nothing below reads a neighbour: fold the kernels together
            for term in folded(per.pop(k)):
                accumulate(weighted, k, term)
            adj = None
        if not _receives_adjoint(forward, k):
            continue
        if ins.op not in GRAD_RULES:
            raise MissingGradientRule(ins.op, forward.spans[k])
        b.span = forward.spans[k]
        guard = ins.op not in LINEAR_OPS and (unsafe[k] or any(unsafe[x] for x in ins.args))
        if k in weighted and not b.is_const(weighted[k], 0.0):
            for operand, c in contributions(shared, k, weighted[k], guard):
                accumulate(weighted, operand, c)
        if adj is None:
            continue
        if len(set(adj)) == 1 and not reads_neighbours(shared, k):
            parts = [list(contributions(shared, k, adj[0], guard))] * m
        else:
            parts = [list(contributions(contexts[d], k, adj[d], guard)) for d in range(m)]
        zero = b.f(0.0)
        for d, part in enumerate(parts):
            for operand, c in part:
                values = per.setdefault(operand, [zero] * m)
                values[d] = c if b.is_const(values[d], 0.0) else b.add(values[d], c)
    zero = b.f(0.0)
    out = {}
    for w in wrt:
        total_w = zero
        for k, leaf in leaves.items():
            if leaf != w:
                continue
            if k in weighted:
                total_w = b.add(total_w, weighted[k])
            for term in folded(per.get(k, ())):
                total_w = b.add(total_w, term)
        out[w] = total_w
    return out


# Operations that can turn finite operands into an infinity or a NaN.
PARTIAL_OPS = frozenset({Op.DIV, Op.SQRT, Op.RSQRT, Op.LOG, Op.LOG2, Op.POW, Op.ASIN, Op.ACOS,
                         Op.ATANH, Op.ACOSH, Op.TAN, Op.EXP, Op.EXP2, Op.SINH, Op.COSH})


def _nonzero_divisor(ins: Instr) -> bool:
    """A divisor that is never 0: a non-zero float constant, the resolution."""
    if ins.op is Op.CONST:
        return ins.type == "f" and const_attr_value(ins) != 0.0
    return ins.op is Op.UNIFORM and str(ins.attr).startswith("iResolution")


def may_be_nonfinite(program: Program) -> list[bool]:
    """Values that may be infinite or NaN for finite inputs (where an
    untaken branch may hold a NaN that a zero adjoint must not pick up).
    A small sign analysis keeps ``sqrt`` of a sum of squares (a length)
    finite, and Boolean and int values are finite whatever they were
    computed from (a comparison with a NaN is false; ``ftoi`` of a NaN is
    0), so that the guards stay where they are needed."""
    n = len(program.instrs)
    out = [False] * n
    nonneg = [False] * n
    for k, ins in enumerate(program.instrs):
        args = ins.args
        if ins.op is Op.CONST:
            value = const_attr_value(ins)
            out[k] = ins.type == "f" and not math.isfinite(value)
            nonneg[k] = ins.type != "b" and value >= 0  # NaN: False
            continue
        if ins.op in (Op.ABS, Op.SQRT, Op.EXP, Op.EXP2, Op.BTOF, Op.COSH):
            nonneg[k] = True
        elif ins.op is Op.MUL:
            nonneg[k] = args[0] == args[1] or (nonneg[args[0]] and nonneg[args[1]])
        elif ins.op in (Op.ADD, Op.MIN):
            nonneg[k] = nonneg[args[0]] and nonneg[args[1]]
        elif ins.op is Op.MAX:
            nonneg[k] = nonneg[args[0]] or nonneg[args[1]]
        elif ins.op is Op.SELECT:
            nonneg[k] = nonneg[args[1]] and nonneg[args[2]]
        if ins.type != "f":
            out[k] = False      # Booleans and ints are always finite (a NaN compares false)
        elif ins.op is Op.SQRT:
            out[k] = out[args[0]] or not nonneg[args[0]]
        elif ins.op is Op.DIV and _nonzero_divisor(program.instrs[args[1]]):
            out[k] = out[args[0]]
        elif ins.op in PARTIAL_OPS:
            out[k] = True
        elif args:
            out[k] = any(out[a] for a in args)
    return out


def _feeds_gradient_stop(program: Program) -> list[bool]:
    """Values that reach a gradient-stopped value (a marched depth): their
    jumps move the values computed from it (a hit point) without an
    adjoint path, so liveness cannot rule them out."""
    out = [False] * len(program.instrs)
    for k in range(len(program.instrs) - 1, -1, -1):
        ins = program.instrs[k]
        if ins.attr == STOPGRAD or out[k]:
            for a in ins.args:
                out[a] = True
    return out


def sampled_anything(b: Builder, forward: Program, seeds: dict[int, int], kernels: list[KernelContext],
                     centre: KernelContext) -> tuple[int, int]:
    """Whether the pixel's x kernels, and whether its y kernels, may sample
    a live jump: where neither does, the Aδ gradient is the AD gradient (up
    to the difference quotients of its rules, whose operands jump only at
    flips); where only one axis's kernels may, that axis is the one
    chosen.

    Liveness is taken from this pixel's values alone (``centre``, a
    ``centre_only`` context: every neighbour test of the rules' liveness
    counted as passed), a superset of each kernel's: a jump that no
    output sees here (a hidden shape's edge, the face choice of a box the
    ray misses) sets no flag.  Jumps that reach a gradient stop (a ray
    march's tests, which move its depth) set it wherever they flip.

    The Boolean decisions are tested as units (``jump_classes``: the
    Booleans a select or a conversion reads, each with the comparisons and
    logic under it): a comparison's flip has a non-zero rule only where its
    unit changes too (the rules of Boolean logic multiply by their own
    jump), and there are fewer units than comparisons.  Their values are
    packed into int words, 31 to a word (``pack_units``), with a word of
    their liveness beside, so that one neighbour read per word and kernel
    and one test per word and axis cover them all: the test runs at every
    pixel, and a neighbour read of each unit would cost more than the
    forward pass.  (A program whose units fit one word also sorts its edge
    pixels by the word's changes: ``jump_classes.changed_units``.)"""
    axis_of = [NEIGHBOURS[ctx.direction][0] for ctx in kernels]
    out = [b.b(False), b.b(False)]   # per image axis
    live = liveness(b, forward, seeds, centre)
    stopped = _feeds_gradient_stop(forward)
    for k, ins in enumerate(forward.instrs):
        rule = FLIP_RULES.get(ins.op)
        if rule is None or ins.type == "b" or not _receives_adjoint(forward, k):
            continue   # (Boolean decisions: their units', below)
        here = b.b(True) if stopped[k] else live.get(k)
        if here is None:
            continue
        for d, ctx in enumerate(kernels):
            flip = rule(ctx, k)
            if flip is not None:
                sampled = flip[0] if ins.op is Op.ATAN2 else b.op(Op.NE, k, ctx.nb(k))
                out[axis_of[d]] = b.or_(out[axis_of[d]], b.and_(here, sampled))
    for k in hit_flags(forward, len(forward.instrs)):
        for d, ctx in enumerate(kernels):   # occluding contours (``adelta.transform.occlusion``)
            out[axis_of[d]] = b.or_(out[axis_of[d]], occlusion_flip(ctx, k, list(seeds))[0])
    zero = b.i(0)
    units = units_of(forward)
    for start in range(0, len(units), MAX_UNITS):
        chunk = units[start:start + MAX_UNITS]
        mask = zero
        for bit, u in enumerate(chunk):
            here = b.b(True) if stopped[u] else live.get(u)
            if here is not None:
                mask = b.add(mask, b.select(here, b.i(1 << bit), zero))
        if b.is_const(mask, 0):
            continue
        for a, changed in enumerate(axis_changes(b, pack_units(b, chunk))):
            out[a] = b.or_(out[a], b.op(Op.NE, b.op(Op.BITAND, changed, mask), zero))
    return out[0], out[1]


def gradient_program(forward: Program, wrt: list[Wrt], method: str = "adelta",
                     info: Continuity | None = None, axis_output: bool = False,
                     lazy: bool = True, axis: str | None = None) -> Program:
    """Build the per-pixel gradient program (outputs named ``Wrt.name``).
    With ``axis_output`` (adelta only) one more output, ``axis``: 1.0 where
    the pixel's gradient came from the x-axis kernels, 0.0 from y, 2.0 where
    neither axis sampled a discontinuity (the error metric needs it).

    With ``lazy`` (adelta only) each output is ``select(sampled, Aδ, AD)``
    marked ``LAZY``: where no kernel samples a jump the plain AD gradient is
    used, and a backend may skip the Aδ part for a block of pixels of which
    none samples one (the OpenCL kernels do: most of an image is away from
    its edges).

    ``axis`` ("x" or "y", adelta only) uses that axis's two kernels at every
    pixel instead of choosing per pixel (the error metric's unbiased
    estimator needs the kernel fixed before the sample is drawn)."""
    if method not in METHODS:
        raise ValueError(f"unknown gradient method {method!r}")
    if axis not in (None, "x", "y"):
        raise ValueError(f"axis must be 'x', 'y' or None, not {axis!r}")
    info = info or analyse(forward)
    base = Program(list(forward.instrs), list(forward.spans), [], dict(forward.names), dict(forward.meta))
    b = Builder(base)
    n = len(forward.instrs)
    seeds: dict[int, int] = {}
    for channel, v in forward.outputs:
        s = b.leaf(Op.SEED, channel)
        seeds[v] = b.add(seeds[v], s) if v in seeds else s
    adelta = method == "adelta"
    shared = KernelContext(b, info, n, None, adelta=adelta)
    ad = KernelContext(b, info, n, None, adelta=False)
    ad_grads = None
    if adelta and lazy:
        # the AD gradient, exact where no kernel samples a discontinuity;
        # zero where no branch the pixel takes reaches a parameter (the
        # background), which a kernel may skip (``adelta.transform.sparsity``)
        ad_grads = reverse_pass(b, forward, seeds, wrt, [ad], [b.f(1.0)], ad)
        reaches = nonzero_condition(b, list(ad_grads.values()), usable=lambda c: c < n)
        if reaches is not None:
            ad_grads = {w: g if b.is_const(g) else b.op(Op.SELECT, reaches, g, b.f(0.0), attr=LAZY)
                        for w, g in ad_grads.items()}
    if adelta:
        kernels = [KernelContext(b, info, n, d, adelta=True) for d in range(KERNELS)]
        flips = [kernel_flips(b, forward, seeds, ctx) for ctx in kernels]
        w, (choose_x, x_saw, y_saw) = kernel_weights(b, flips, axis)
        # the axis is known before the pass: only its two kernels are differentiated
        contexts = [KernelContext(b, info, n, (choose_x, 0, 2), adelta=True),
                    KernelContext(b, info, n, (choose_x, 1, 3), adelta=True)]
        weights = [b.select(choose_x, w[0], w[2]), b.select(choose_x, w[1], w[3])]
    else:
        contexts, weights = [shared], [b.f(1.0)]
    grads = reverse_pass(b, forward, seeds, wrt, contexts, weights, shared)
    chosen_axis = None
    if adelta and axis_output:
        none_saw = b.not_(b.or_(x_saw, y_saw))
        chosen_axis = b.select(none_saw, b.f(2.0), b.select(choose_x, b.f(1.0), b.f(0.0)))
    if ad_grads is not None:
        centre = KernelContext(b, info, n, None, adelta=True, centre_only=True)
        sampled_x, sampled_y = sampled_anything(b, forward, seeds, kernels, centre)
        sampled = b.or_(sampled_x, sampled_y)
        if axis is None and not b.is_const(sampled):
            # the axes' flags kept apart for backends that give a pixel whose
            # jumps lie along one axis that axis's kernels only (``axis_flags``)
            sampled = b._add(Instr(Op.OR, (sampled_x, sampled_y), "b", AXES))
        if not b.is_const(sampled, False):
            grads = {w: b.op(Op.SELECT, sampled, grads[w], ad_grads[w], attr=LAZY) for w in wrt}
            if chosen_axis is not None:
                chosen_axis = b.op(Op.SELECT, sampled, chosen_axis, b.f(2.0), attr=LAZY)
    for w in wrt:
        b.output(w.name, grads[w])
    if chosen_axis is not None:
        b.output("axis", chosen_axis)
    # recorded before DCE, which keeps the forward count true as it renumbers
    # (and verifies the result as a gradient program)
    b.program.meta.update({FORWARD_VALUES: n, "stage": "gradient", "method": method})
    program = eliminate_dead_code(b.program)
    program.meta.pop("remap")
    return program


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
