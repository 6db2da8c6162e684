"""Per-operation gradient rules: the Aδ sampled rules (and plain AD where
``ctx.adelta`` is false).

The AD partials of each smooth or C0 operation (``PARTIALS``, the
fallback of the composition rule) and local reverse-mode AD live in
``adelta.ir.ad``, which the lowering of ``raymarch`` uses too.

``GRAD_RULES`` maps every operation to a rule ``rule(ctx, k, adj)`` that
returns ``[(operand, contribution), ...]``: the reverse-mode contributions
of value ``k``'s adjoint to its operands.  ``ctx`` (``transform.context.
KernelContext``) supplies the builder, the continuity facts, the neighbour
sample of a value for the current pre-filtering kernel (``ctx.nb``).  In
AD mode ``ctx.adelta`` is false and the rules reduce to ordinary AD: the
taken branch of a select only, no gradient from comparisons.

Rows follow the paper: Table 2 (Heaviside, addition, multiplication,
composition with the 1e-4 guard), Eq. 11/12 (efficient select, simplified
multiplication), appendix C.2 (Boolean conditions: the first flipping clause
takes the gradient).
"""

from __future__ import annotations

import math

from adelta.ir.ad import CREASE, NO_DIRAC, PARTIALS, RAYMARCH_HIT, fl, finite_or_zero, safe_div
from adelta.ir.ops import Op, OPS
from adelta.transform.limb import limb_jump

COMPOSITION_GUARD = 1e-4  # |g+ - g-| at or below this falls back to h'(g) (Table 2)
HEAVISIDE_GUARD = 1e-8  # |Δc| at or below this gives no Dirac contribution


class MissingGradientRule(KeyError):
    def __init__(self, op, span=None):
        super().__init__(f"no gradient rule for '{op.value}'" + (f" at {span}" if span else ""))
        self.op = op


# ------------------------------------------------------------------ rules

def rule_ad(ctx, k, adj):
    """The AD rule: adjoint times each partial at the current point."""
    ins = ctx.ins(k)
    b = ctx.b
    parts = PARTIALS[ins.op](b, *ins.args)
    return [(a, b.mul(adj, p)) for a, p in zip(ins.args, parts)]


def rule_linear(ctx, k, adj):
    """Addition, subtraction, negation: the same under every rule."""
    return rule_ad(ctx, k, adj)


def rule_mul(ctx, k, adj):
    """Table 2 / Eq. 12: with both factors sampled discontinuous,
    d/da = b and d/db = a at the neighbour; otherwise the AD rule."""
    a, c = ctx.ins(k).args
    b = ctx.b
    if ctx.adelta and ctx.sampled(a) and ctx.sampled(c):
        return [(a, b.mul(adj, fl(b, c))), (c, b.mul(adj, fl(b, ctx.nb_value(a))))]
    return rule_ad(ctx, k, adj)


def rule_div(ctx, k, adj):
    """a / b as a * (1/b): exact difference quotients along each operand."""
    a, c = ctx.ins(k).args
    b = ctx.b
    if not (ctx.adelta and ctx.sampled(c)):
        return rule_ad(ctx, k, adj)
    a_at = ctx.nb_value(a) if ctx.sampled(a) else a
    da = safe_div(b, b.f(1.0), fl(b, c))
    dc = b.neg(safe_div(b, fl(b, a_at), b.mul(fl(b, c), fl(b, ctx.nb_value(c)))))
    return [(a, b.mul(adj, da)), (c, b.mul(adj, finite_or_zero(b, dc)))]


def rule_composition(ctx, k, adj):
    """Table 2, function composition: h'(g) when h(g) is statically
    differentiable; otherwise the difference quotient across the kernel,
    falling back to h'(g) when |g+ - g-| <= 1e-4.  Multi-operand functions
    take the quotient operand by operand (continuous operands first, by
    AD), which reduces to Eq. 12 for multiplication."""
    ins = ctx.ins(k)
    sampled = _composed_operands(ctx, ins)
    if not ctx.adelta or not any(sampled):
        return rule_ad(ctx, k, adj)
    b = ctx.b
    args = list(ins.args)
    out = []
    ad_parts = PARTIALS[ins.op](b, *args)
    point = list(args)
    for i, a in enumerate(args):
        if not sampled[i]:
            out.append((a, b.mul(adj, ad_parts[i])))
    for i, a in enumerate(args):
        if not sampled[i]:
            continue
        moved = list(point)
        moved[i] = ctx.nb_value(a)
        delta = b.sub(moved[i], point[i])
        quotient = b.div(b.sub(b.op(ins.op, *moved), b.op(ins.op, *point)),
                         b.select(b.op(Op.EQ, delta, b.f(0.0)), b.f(1.0), delta))
        fallback = PARTIALS[ins.op](b, *point)[i]
        use_quotient = b.op(Op.GT, b.op(Op.ABS, delta), b.f(COMPOSITION_GUARD))
        d = b.select(use_quotient, finite_or_zero(b, quotient), fallback)
        out.append((a, b.mul(adj, d)))
        point = moved
    return out


def _composed_operands(ctx, ins) -> list[bool]:
    """Which operands of a continuous function take the difference
    quotient: the sampled ones; for min, max and abs (continuous, but
    kinked) only those whose jumps the gradient follows
    (``KernelContext.sampled_jump``): where an operand jumps only through
    a gradient-stopped value (the SDF at a marched depth) its derivative is
    the function's own."""
    if OPS[ins.op].kind == "c0":
        return [ctx.sampled_jump(a) for a in ins.args]
    return [ctx.sampled(a) for a in ins.args]


def atan2_flip(ctx, k):
    """Where the kernel crosses atan's branch cut: (crossed, |jump|)."""
    b = ctx.b
    step = b.op(Op.ABS, b.sub(ctx.nb(k), k))
    return b.op(Op.GT, step, b.f(math.pi)), step


def rule_atan2(ctx, k, adj):
    """atan(y, x): AD away from its branch cut; where the kernel crosses the
    cut (the angle jumps by more than pi) the jump is a discontinuity and
    the difference quotient carries its Dirac term."""
    ins = ctx.ins(k)
    if not ctx.adelta or not ctx.x_dependent(k):
        return rule_ad(ctx, k, adj)
    b = ctx.b
    jump, _ = atan2_flip(ctx, k)
    quotient = rule_composition_forced(ctx, k, adj)
    ad = rule_ad(ctx, k, adj)
    return [(a, b.select(jump, q, p)) for (a, q), (_, p) in zip(quotient, ad)]


def rule_composition_forced(ctx, k, adj):
    ins = ctx.ins(k)
    b = ctx.b
    args = list(ins.args)
    point = list(args)
    out = []
    for i, a in enumerate(args):
        if not ctx.x_dependent(a):
            out.append((a, b.mul(adj, PARTIALS[ins.op](b, *point)[i])))
            continue
        moved = list(point)
        moved[i] = ctx.nb(a)
        delta = b.sub(moved[i], point[i])
        quotient = safe_div(b, b.sub(b.op(ins.op, *moved), b.op(ins.op, *point)), delta)
        out.append((a, b.mul(adj, finite_or_zero(b, quotient))))
        point = moved
    return out


def _compare_samples(ctx, k):
    """A comparison a < b sampled by the kernel: (valid, d_n - d) with
    d = a - b, valid where it flips and |d_n - d| > 1e-8; None where the
    rule gives no Dirac term (AD, no dependence on the axes, == and !=,
    comparisons of Booleans)."""
    ins = ctx.ins(k)
    if not ctx.adelta or not ctx.x_dependent(k) or ins.op in (Op.EQ, Op.NE):
        return None
    a, c = ins.args
    b = ctx.b
    if b.type_of(a) == "b":
        return None
    if _is_raymarch_hit(ins):
        delta = ctx.pairwise_delta(k)  # a ray-marched silhouette (appendix D.1)
    else:
        d = b.sub(fl(b, a), fl(b, c))
        dn = b.sub(fl(b, ctx.nb(a)), fl(b, ctx.nb(c)))
        delta = b.sub(dn, d)
        if _is_crease(ins):
            return _march_gated(ctx, k, _crease_samples(ctx, k, d, delta))
    return _march_gated(ctx, k, (_sampled_jump(ctx, k, delta), delta))


def _march_gated(ctx, k, sampled):
    """A flip of a value computed from a ray-marched hit point is sampled
    only where both rays of the pair see one surface of that march
    (``KernelContext.march_gate``): across a silhouette or an occluding
    contour it is a consequence of the march's own discontinuity, whose
    rule accounts for the whole jump (``adelta.transform.occlusion``)."""
    gate = ctx.march_gate(k)
    if gate is None:
        return sampled
    valid, delta = sampled
    return ctx.b.and_(valid, gate), delta


def _is_crease(ins) -> bool:
    return isinstance(ins.attr, tuple) and ins.attr[:1] == (CREASE,)


def _crease_samples(ctx, k, g, delta):
    """An interior crease of a marched surface (appendix D.2): sampled only
    where the crease gate holds (``KernelContext.crease_gate``), and with
    g's analytic change along the axis in place of the difference: g is
    continuous across the crease but kinked (each side's surface point
    moves differently with the pixel), so the difference would pair one
    side's dg/dθ with the average of both sides' slopes."""
    b = ctx.b
    step = ctx.axis_step(g)
    # the two agree within CREASE_SLOPE_RATIO where g is continuous across
    # the pair; elsewhere (g flipped by the march's tolerance, not by the
    # pixel's motion: step ~ 0) the flip is no crease
    ratio = b.f(CREASE_SLOPE_RATIO)
    agrees = b.and_(b.op(Op.LT, b.op(Op.ABS, delta),
                         b.mul(ratio, b.op(Op.ABS, step))),
                    b.op(Op.LT, b.op(Op.ABS, step), b.mul(ratio, b.op(Op.ABS, delta))))
    agrees = b.and_(agrees, b.op(Op.GT, b.mul(step, delta), b.f(0.0)))
    valid = b.and_(b.and_(_sampled_jump(ctx, k, step), agrees), ctx.crease_gate(ctx.ins(k).attr[1]))
    return valid, step


def _sampled_jump(ctx, k, delta):
    """Where value k differs at the neighbour and its operand's change
    ``delta`` is above the 1e-8 guard: the kernel samples k's jump."""
    b = ctx.b
    jumped = b.op(Op.NE, k, ctx.nb(k))
    return b.and_(jumped, b.op(Op.GT, b.op(Op.ABS, delta), b.f(HEAVISIDE_GUARD)))


def _flip_rule(samples):
    """A FLIP_RULES entry from a rule's sampling: (sampled, |Δc|) or None."""
    def flip(ctx, k):
        sampled = samples(ctx, k)
        return None if sampled is None else (sampled[0], ctx.b.op(Op.ABS, sampled[1]))
    return flip


def rule_compare(ctx, k, adj):
    """Heaviside step (Table 2): where the comparison flips between the
    pixel and its neighbour, dL/d(a-b) = dL/dH * (H_n - H) / (d_n - d);
    nothing under AD or where |d_n - d| <= 1e-8."""
    sampled = _compare_samples(ctx, k)
    if sampled is None:
        return []
    valid, delta = sampled
    a, c = ctx.ins(k).args
    b = ctx.b
    jump = b.sub(b.op(Op.BTOF, ctx.nb(k)), b.op(Op.BTOF, k))
    if _is_raymarch_hit(ctx.ins(k)):
        return _silhouette_terms(ctx, k, adj, valid, delta, b.mul(adj, jump))
    g = b.select(valid, b.div(b.mul(adj, jump), b.select(valid, delta, b.f(1.0))), b.f(0.0))
    return [(a, g), (c, b.neg(g))]


def _silhouette_terms(ctx, k, adj, valid, delta, jump):
    """A ray-marched hit flag's Heaviside rule (appendix D.1): the jump
    ``adj * (H_n - H)`` (the outputs' change across the pair, read at the
    pixels) replaced by the outputs' change with the hitting side's value
    at a virtual hit just inside the outline (``transform.limb``) where
    that is found and the jump reaches the outputs at all."""
    b = ctx.b
    _, _, g_own, near, g_mine, t_star = ctx.pairwise(k)
    parts = ctx.hit_parts(ctx.ins(k).attr[1])
    depth = parts.get("depth", parts["T"])
    entry = b.select(k, depth, ctx.nb(depth))
    limb = limb_jump(ctx, ctx.ins(k).attr[1], b.not_(k), t_star, entry)
    if limb is not None:
        ok, virtual = limb
        jump = b.select(b.and_(ok, b.op(Op.NE, adj, b.f(0.0))), virtual, jump)
    g = b.select(valid, b.div(jump, b.select(valid, delta, b.f(1.0))), b.f(0.0))
    # dg/dθ on the missing ray's side, at its closest approach (the
    # envelope theorem's point; inside a CSG shape g has creases),
    # from plain copies of the SDF: this pixel's own where it misses,
    # the neighbour's where it hits;
    # where that approach is to another part of the scene (not
    # ``near``), at its closest approach to the surface the hitting
    # ray enters
    zero = b.f(0.0)
    g_near, g_far = b.select(near, g, zero), b.select(near, zero, g)
    mine = ctx.copy_partials(g_mine)
    own = ctx.copy_partials(g_own)
    front = ctx.copy_partials(ctx.silhouette_approach(k))
    return [(v, b.mul(b.select(k, zero, g_near), p)) for v, p in mine] + \
        [(v, b.mul(b.select(k, g_near, zero), p)) for v, p in own] + \
        [(v, b.mul(g_far, p)) for v, p in front]


def _is_raymarch_hit(ins) -> bool:
    return isinstance(ins.attr, tuple) and ins.attr[:1] == (RAYMARCH_HIT,)


CREASE_SLOPE_RATIO = 4.0  # most ratio between a crease comparison's difference and its analytic change


def _jump_samples(ctx, k):
    """A piecewise-constant q(g) sampled by the kernel: (valid, g_n - g),
    valid where q jumps and |g_n - g| > 1e-8; None under AD or without
    dependence on the axes."""
    if not ctx.adelta or not ctx.x_dependent(k):
        return None
    (g,) = ctx.ins(k).args
    b = ctx.b
    delta = b.sub(fl(b, ctx.nb(g)), fl(b, g))
    if _is_crease(ctx.ins(k)):
        return _march_gated(ctx, k, _crease_samples(ctx, k, fl(b, g), delta))
    return _march_gated(ctx, k, (_sampled_jump(ctx, k, delta), delta))


def rule_jump(ctx, k, adj):
    """Piecewise-constant functions (floor, ceil, round, trunc, sign, int
    conversion): zero derivative plus the Dirac term of their jumps,
    (q_n - q) / (g_n - g) where q jumps between the samples."""
    sampled = _jump_samples(ctx, k)
    if sampled is None:
        return []
    valid, delta = sampled
    (g,) = ctx.ins(k).args
    b = ctx.b
    jump = b.sub(fl(b, ctx.nb(k)), fl(b, k))
    contrib = b.select(valid, b.div(b.mul(adj, jump), b.select(valid, delta, b.f(1.0))), b.f(0.0))
    return [(g, contrib)]


def rule_select(ctx, k, adj):
    """Eq. 11: the taken branch gets the adjoint; under Aδ the condition
    gets the jump.  Where the condition flips, (l_n - r_n) (H_n - H) equals
    the select's own jump F_n - F to first order; the latter is used because
    it reads each branch only where it is taken (an untaken branch may be
    NaN, as ``sqrt`` of a negative discriminant is outside a ray-sphere hit)."""
    c, l, r = ctx.ins(k).args
    b = ctx.b
    zero = b.f(0.0)
    out = [(l, b.select(c, adj, zero)), (r, b.select(c, zero, adj))]
    if ctx.adelta and ctx.x_dependent(c) and ctx.disc(c) and ctx.ins(k).attr != NO_DIRAC:
        jump_f = b.sub(fl(b, ctx.nb(k)), fl(b, k))
        jump_h = b.sub(b.op(Op.BTOF, ctx.nb(c)), b.op(Op.BTOF, c))
        out.append((c, b.mul(adj, b.mul(jump_f, jump_h))))
    return out


def rule_boolean(ctx, k, adj):
    """Appendix C.2: only the first clause that flips between the samples
    receives the gradient, (B_n - B) / (c_n - c) = (B_n - B) * (c_n - c)."""
    ins = ctx.ins(k)
    b = ctx.b
    if ins.op is Op.NOT:
        return [(ins.args[0], b.neg(adj))]
    if not ctx.adelta or not ctx.x_dependent(k):
        return []
    jump_b = b.sub(b.op(Op.BTOF, ctx.nb(k)), b.op(Op.BTOF, k))
    out = []
    earlier = b.b(False)
    for a in ins.args:
        flips = b.op(Op.NE, a, ctx.nb(a))
        first = b.and_(flips, b.not_(earlier))
        jump_a = b.sub(b.op(Op.BTOF, ctx.nb(a)), b.op(Op.BTOF, a))
        out.append((a, b.select(first, b.mul(adj, b.mul(jump_b, jump_a)), b.f(0.0))))
        earlier = b.or_(earlier, flips)
    return out


def rule_none(ctx, k, adj):
    """Integer-only operations carry no gradient."""
    return []


GRAD_RULES = {}
for _op, _info in OPS.items():
    if _info.kind == "leaf" or _op is Op.NB:
        continue
    if _op in (Op.ADD, Op.SUB, Op.NEG, Op.ITOF, Op.BTOF, Op.BTOI):
        GRAD_RULES[_op] = rule_linear
    elif _op is Op.MUL:
        GRAD_RULES[_op] = rule_mul
    elif _op is Op.DIV:
        GRAD_RULES[_op] = rule_div
    elif _op is Op.ATAN2:
        GRAD_RULES[_op] = rule_atan2
    elif _info.kind == "smooth":
        GRAD_RULES[_op] = rule_composition
    elif _info.kind == "c0":
        GRAD_RULES[_op] = rule_composition
    elif _info.kind == "jump":
        GRAD_RULES[_op] = rule_jump
    elif _info.kind == "compare":
        GRAD_RULES[_op] = rule_compare
    elif _info.kind == "boolean":
        GRAD_RULES[_op] = rule_boolean
    elif _info.kind == "select":
        GRAD_RULES[_op] = rule_select
    elif _info.kind == "int":
        GRAD_RULES[_op] = rule_none


# ------------------------------------------------------------------ kernel bookkeeping
#
# The multi-discontinuity test and the axis choice (section 6, 6.1) look at
# the discontinuities a kernel samples whose adjoint is non-zero.  The
# gradient transform decides them before its reverse pass, from forward
# values only, so that one reverse pass can serve all four kernels:
# ``FLIP_RULES`` say where an operation's jump is sampled (and its |Δc|),
# ``live_operands`` says which operands may receive a non-zero adjoint
# (the structural zeros of each rule above), and ``reads_neighbours`` which
# rules depend on the kernel at all.

FLIP_RULES = {}
for _op, _info in OPS.items():
    if _info.kind == "compare":
        FLIP_RULES[_op] = _flip_rule(_compare_samples)
    elif _info.kind == "jump":
        FLIP_RULES[_op] = _flip_rule(_jump_samples)
FLIP_RULES[Op.ATAN2] = lambda ctx, k: atan2_flip(ctx, k) if ctx.adelta and ctx.x_dependent(k) else None


def reads_neighbours(ctx, k) -> bool:
    """Whether ``GRAD_RULES[op](ctx, k, adj)`` differs between kernels (reads
    a neighbour sample).  Conservative: true where the rule might."""
    if not ctx.adelta:
        return False
    ins = ctx.ins(k)
    kind = OPS[ins.op].kind
    if ins.op is Op.ATAN2 or kind in ("compare", "jump") or (kind == "boolean" and ins.op is not Op.NOT):
        return ctx.x_dependent(k)
    if kind == "select":
        return ctx.x_dependent(ins.args[0]) and ctx.disc(ins.args[0])
    if ins.op in (Op.MUL, Op.DIV) or kind == "smooth":
        return any(ctx.sampled(a) for a in ins.args)
    if kind == "c0":
        return any(_composed_operands(ctx, ins))
    return False


def live_operands(ctx, k, live):
    """[(operand, may its adjoint be non-zero)] given ``live``, whether
    value ``k``'s adjoint may be: the rule's contribution is zero wherever
    its partial is structurally zero (the untaken branch of a select, a
    comparison that does not flip, a zero factor).

    In a ``centre_only`` context every test that reads a neighbour counts
    as passed: the result, from this pixel's values alone, is a superset
    of every kernel's (the lazy flag's gate, ``sampled_anything``)."""
    ins = ctx.ins(k)
    b = ctx.b
    kind = OPS[ins.op].kind
    centre = ctx.centre_only
    if kind == "select":
        c, l, r = ins.args
        out = [(l, b.and_(live, c)), (r, b.and_(live, b.not_(c)))]
        if ctx.adelta and ctx.x_dependent(c) and ctx.disc(c) and ins.attr != NO_DIRAC:
            # (F_n - F) (H_n - H) is zero where F does not jump; where H does
            # not flip is left to the comparison's own flip test
            out.append((c, live if centre else b.and_(live, b.op(Op.NE, ctx.nb(k), k))))
        return out
    if kind in ("compare", "jump"):
        if centre:
            # (a superset of where the flip rule samples a jump)
            return [(a, live) for a in ins.args] if ctx.adelta and ctx.x_dependent(k) else []
        flip = FLIP_RULES[ins.op](ctx, k)
        if flip is None:
            return []
        return [(a, b.and_(live, flip[0])) for a in ins.args]
    if kind == "boolean":
        if ins.op is Op.NOT:
            return [(ins.args[0], live)]
        if not ctx.adelta or not ctx.x_dependent(k):
            return []
        if centre:
            return [(a, live) for a in ins.args]
        jumped = b.and_(live, b.op(Op.NE, ctx.nb(k), k))
        out, earlier = [], b.b(False)
        for a in ins.args:
            out.append((a, b.and_(jumped, b.not_(earlier))))  # a's own flip: its rule's test
            earlier = b.or_(earlier, b.op(Op.NE, a, ctx.nb(a)))
        return out
    if kind == "int":
        return []
    if ins.op is Op.MUL:
        x, y = ins.args
        if ctx.adelta and ctx.sampled(x) and ctx.sampled(y):
            if centre:  # rule_mul reads x at the neighbour: y's adjoint may be non-zero
                return [(x, _and_nonzero(ctx, live, y)), (y, live)]
            x_seen = ctx.nb_value(x)  # rule_mul
        else:
            x_seen = x
        return [(x, _and_nonzero(ctx, live, y)), (y, _and_nonzero(ctx, live, x_seen, x))]
    if kind == "c0" and ctx.adelta and any(_composed_operands(ctx, ins)):
        return [(a, live) for a in ins.args]  # difference quotients (rule_composition)
    if ins.op is Op.ABS:  # d|x|/dx = sign(x) is 0 at 0 (an axis-aligned normal's x)
        (x,) = ins.args
        return [(x, b.and_(live, b.op(Op.NE, fl(b, x), b.f(0.0))))]
    if ins.op in (Op.MIN, Op.MAX):
        x, y = ins.args
        take_x = b.op(Op.LE if ins.op is Op.MIN else Op.GE, x, y)
        return [(x, b.and_(live, take_x)), (y, b.and_(live, b.not_(take_x)))]
    return [(a, live) for a in ins.args]


def _and_nonzero(ctx, live, factor, of=None):
    """live, and the factor non-zero where it is piecewise (it may be 0
    over a region: a 0/1 mask, a colour of 0).  ``of``: the forward value
    whose sample ``factor`` is (its neighbour's, ``nb_value``), which says
    whether it is piecewise; a value read at the neighbour is none of the
    forward program's, and was taken for continuous, so that a factor of 0
    on both rays (a ray-marched normal's untaken min() branch) left the
    other operand's flips live."""
    b = ctx.b
    if b.is_const(factor):
        return live if b.const_value(factor) != 0 else b.b(False)
    if not ctx.disc(factor if of is None else of):
        return live
    return b.and_(live, b.op(Op.NE, fl(b, factor), b.f(0.0)))
