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

from adelta.ir.ad import PARTIALS, RAYMARCH_HIT, dot, reverse_ad
from adelta.ir.continuity import DISCONTINUITY_SOURCES, Continuity, analyse
from adelta.ir.ops import NEIGHBOURS, OPS, Op
from adelta.ir.passes import FORWARD_VALUES, eliminate_dead_code, instantiate, rebuild, specialise
from adelta.ir.program import LAZY, STOPGRAD, Builder, Instr, Program, const_attr_value, stop_gradient
from adelta.transform.jump_classes import MAX_UNITS, axis_changes, pack_units, units_of
from adelta.transform.occlusion import approach_to_front, hit_flags, outward_step, occlusion_flip, occlusion_terms, virtual_flip
from adelta.transform.sparsity import nonzero_condition
from adelta.transform.rules import FLIP_RULES, GRAD_RULES, MissingGradientRule, live_operands, reads_neighbours

TANGENT = 0.1  # a ray is tangent to a surface where |cos(ray, normal)| <= TANGENT (appendix D.3)
CREASE_DEPTH_SLOPE = 20.0  # most depth change per lateral distance across a crease (tangent rays excluded)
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


class KernelContext:
    """What the rules see while building one kernel's part of the pass.
    ``direction`` None is the context of rules that read no neighbour
    (shared by all kernels): reading one there is a bug.  A
    ``centre_only`` context is that of the lazy flag's liveness, whose
    neighbour tests count as passed (``rules.live_operands``)."""

    def __init__(self, b: Builder, info: Continuity, n_forward: int, direction: int | None, adelta: bool,
                 centre_only: bool = False):
        self.b = b
        self.centre_only = centre_only
        self.info = info
        self.n_forward = n_forward
        self.direction = direction
        self.adelta = adelta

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

    def sampled_jump(self, k: int) -> bool:
        """Sampled, and discontinuous through a path the gradient follows
        (not only through gradient-stopped values, such as a marched
        depth): a continuous function of such a value jumps with it, and
        takes the difference quotient rather than its derivative."""
        if not self.sampled(k):
            return False
        b = self.b
        live = b.__dict__.get("_live_disc")
        if live is None:
            live = b.__dict__["_live_disc"] = _live_discontinuity(b.program, self.n_forward)
        return live[k]

    def hit_parts(self, label) -> dict:
        """``_hit_parts`` of march ``label``, found once per gradient program."""
        cache = self.b.__dict__.setdefault("_hit_parts", {})
        if label not in cache:
            cache[label] = _hit_parts(self.b.program, self.n_forward, label)
        return cache[label]

    def nb_value(self, k: int) -> int:
        """The neighbour's value of k for a difference quotient: where k
        is computed from a ray-marched hit point (the depth, the position,
        the normal, the shading) and the neighbour's ray shows another
        surface (it misses, or the depth jumps: ``march_gate``), its value
        there is meaningless and this pixel's own is used, which makes the
        quotient this pixel's derivative."""
        n = self.nb(k)
        if n == k:
            return n
        ok = self.march_gate(k)
        return n if ok is None else self.b.select(ok, n, k)

    def pairwise(self, k: int) -> tuple[int, int, int, int, int]:
        """(Δg, g here, g of the neighbour at its own depth, near, g of
        this pixel at its own depth) of a
        ray-marched hit flag ``g < 0`` (appendix D.1): Δg is the SDF at both
        rays of the pair at their common depth max(T, T_n) (the hitting
        ray's deepest point, near which the missing ray passes closest),
        from copies of the SDF's computation
        (``adelta.ir.passes.instantiate``).  Where g does not change sign
        between the rays there (the missing ray's own closest approach is
        to another part of the scene, further on, outside which the hitting
        ray passes too: Δg would be tiny and dg/dθ another part's), the
        common depth is the hitting ray's deepest point, and ``near`` is
        false: dg/dθ is then taken at the missing ray's closest approach to
        the surface the hitting ray enters (``silhouette_approach``).
        The Δg returned is the first-order one at the missing ray's point
        where dg/dθ is taken (``occlusion.outward_step``), the samples'
        difference where the two disagree."""
        b = self.b
        cache = b.__dict__.setdefault("_pairwise", {})
        key = (k, self.direction)
        if key not in cache:
            parts = self.hit_parts(self.ins(k).attr[1])

            def at_depth(t):
                here = [b.add(o, b.mul(t, d)) for o, d in zip(parts["ro"], parts["rd"])]
                there = [b.add(self.nb(o), b.mul(t, self.nb(d))) for o, d in zip(parts["ro"], parts["rd"])]
                return instantiate(b, parts["g"], parts["p"], here), instantiate(b, parts["g"], parts["p"], there)

            zero = b.f(0.0)
            g_here, g_there = at_depth(stop_gradient(b, b.op(Op.MAX, parts["T"], self.nb(parts["T"]))))
            g_hit = b.select(k, g_here, g_there)
            g_miss = b.select(k, g_there, g_here)
            near = b.and_(b.op(Op.LT, g_hit, zero), b.op(Op.GT, g_miss, zero))
            f_here, f_there = at_depth(stop_gradient(b, b.select(k, parts["T"], self.nb(parts["T"]))))
            g_here, g_there = b.select(near, g_here, f_here), b.select(near, g_there, f_there)
            # the neighbour's own reference point (its closest approach when
            # it misses): where the envelope theorem takes dg/dθ
            own = [b.add(self.nb(o), b.mul(self.nb(parts["T"]), self.nb(d)))
                   for o, d in zip(parts["ro"], parts["rd"])]
            g_own = instantiate(b, parts["g"], parts["p"], own)
            # and this pixel's, as a copy: dg/dθ must be the plain derivative
            # at the point (the envelope theorem's), not the forward g's
            # under the kernel's rules, whose difference quotients pair
            # the point with the neighbour's (elsewhere on its own ray: at a
            # box's edge, max(q, 0) across the pair took half the motion)
            mine = [b.add(o, b.mul(stop_gradient(b, parts["T"]), d)) for o, d in zip(parts["ro"], parts["rd"])]
            g_mine = instantiate(b, parts["g"], parts["p"], mine)
            # Δg to first order at the missing ray's point where dg/dθ is
            # taken (``occlusion.outward_step``)
            t_miss = b.select(k, self.nb(parts["T"]), parts["T"])
            t_far = approach_to_front(self, parts, k, depth=True)[1]
            delta = outward_step(self, parts, b.not_(k), stop_gradient(b, b.select(near, t_miss, t_far)),
                                 b.sub(g_there, g_here))
            cache[key] = (delta, g_here, g_own, near, g_mine)
        return cache[key]

    def crease_gate(self, label) -> int:
        """Where an interior crease of march ``label``'s normal (a flip of
        one of its masks, appendix D.2) is sampled by this kernel: both rays
        hit a surface they are not tangent to (the paper's classification,
        D.3; tangent rays and silhouettes are the hit flag's) at depths no
        further apart than a continuous surface allows across the pair,
        CREASE_DEPTH_SLOPE times the rays' distance apart (an occluding
        contour, where the depth jumps, is no crease)."""
        b = self.b
        cache = b.__dict__.setdefault("_crease_gate", {})
        key = (label, self.direction)
        if key not in cache:
            parts = self.hit_parts(label)
            depth, cosine = parts["depth"], parts["cos"]
            # both rays enter a surface that faces them (cos < -TANGENT; a
            # surface at a grazing angle is a silhouette's, D.1) ...
            limit = b.f(-TANGENT)
            facing = b.and_(b.op(Op.LT, cosine, limit), b.op(Op.LT, self.nb(cosine), limit))
            if None not in parts["n"]:
                # ... and so does the shading normal, taken inside the
                # surface (near an edge it is the other face's, which may
                # face away)
                def shading(n, rd):
                    return b.div(dot(b, n, rd), b.op(Op.SQRT, dot(b, rd, rd)))
                here = shading(parts["n"], parts["rd"])
                there = shading([self.nb(v) for v in parts["n"]], [self.nb(v) for v in parts["rd"]])
                facing = b.and_(facing, b.and_(b.op(Op.LT, here, limit), b.op(Op.LT, there, limit)))
            continuous = b.not_(self.depth_jumps(label, CREASE_DEPTH_SLOPE))
            cache[key] = b.and_(b.and_(self.same_surface(label), facing), continuous)
        return cache[key]

    def same_surface(self, label) -> int:
        """Where both rays of this kernel's pair hit march ``label``'s
        surface and do not straddle an occluding contour of it
        (``occlusion.virtual_flip``): elsewhere they see different parts of
        the scene (a silhouette, or one part over another)."""
        b = self.b
        cache = b.__dict__.setdefault("_same_surface", {})
        key = (label, self.direction)
        if key not in cache:
            parts = self.hit_parts(label)
            hits = b.and_(parts["hit"], self.nb(parts["hit"]))
            cache[key] = b.and_(hits, b.not_(virtual_flip(self, label)[0]))
        return cache[key]

    def depth_jumps(self, label, slope: float) -> int:
        """Where the two rays' depths differ by more than ``slope`` times
        the rays' distance apart at this pixel's depth (a surface seen at
        angle theta to the ray changes depth by 1/tan(theta) per lateral
        distance)."""
        b = self.b
        parts = self.hit_parts(label)
        depth = parts["depth"]
        apart = [b.add(b.sub(self.nb(o), o), b.mul(depth, b.sub(self.nb(d), d)))
                 for o, d in zip(parts["ro"], parts["rd"])]
        jump = b.sub(self.nb(depth), depth)
        allowed = b.mul(b.f(slope ** 2), dot(b, apart, apart))
        return b.op(Op.GT, b.mul(b.mul(jump, jump), dot(b, parts["rd"], parts["rd"])), allowed)

    def march_gate(self, k: int) -> int | None:
        """Where both rays of this kernel's pair see one surface
        (``same_surface``) of every ray march whose hit point value k is
        computed from (its depth, position, normal); None where k depends
        on no hit point.  Elsewhere a jump of such a value is a consequence
        of the silhouette or the occluding contour, which the march's own
        rules sample (``adelta.transform.occlusion``)."""
        b = self.b
        deps = b.__dict__.get("_march_deps")
        if deps is None:
            deps = b.__dict__["_march_deps"] = _march_dependence(b.program, self.n_forward)
        if k >= self.n_forward or not deps[k]:
            return None
        ok = None
        for label in sorted(deps[k]):
            same = self.same_surface(label)
            ok = same if ok is None else b.and_(ok, same)
        return ok

    def axis_step(self, v: int) -> int:
        """v's first-order change from this pixel to the neighbour: its
        analytic derivative along the kernel's axis (forward-mode AD from
        fragCoord, through the marched distance's implicit derivative,
        shared by every value that asks), signed by the kernel's side."""
        b = self.b
        tangents = b.__dict__.setdefault("_axis_tangents", {})
        dx, dy = _tangents(b, v, tangents)
        if isinstance(self.direction, tuple):
            on_x, plus_x, _ = self.direction
            slope = b.select(on_x, dx, dy)
            return slope if plus_x == 0 else b.neg(slope)
        slope = dx if self.direction in (0, 1) else dy
        return slope if self.direction in (0, 2) else b.neg(slope)

    def pairwise_delta(self, k: int) -> int:
        return self.pairwise(k)[0]

    def silhouette_approach(self, k: int) -> int:
        """The SDF at the missing ray's closest approach to the surface the
        hitting ray of this kernel's pair enters (``occlusion.approach_to_front``),
        where a silhouette's dg/dθ is taken."""
        parts = self.hit_parts(self.ins(k).attr[1])
        return approach_to_front(self, parts, k)

    def copy_partials(self, root: int) -> list[tuple[int, int]]:
        """[(forward value, ∂root/∂value)] of a value built in the gradient
        program from forward values (an SDF copy): reverse AD over the new
        instructions (``adelta.ir.ad.reverse_ad``; through ``nb`` as if the
        neighbour's value moved as this pixel's does)."""
        n, b = self.n_forward, self.b
        return list(reverse_ad(b, root, lambda k: k >= n, lambda x: not b.is_const(x),
                               through_nb=True).items())

    def nb(self, k: int) -> int:
        if not self.x_dependent(k):
            return k
        if self.direction is None:
            if self.adelta:
                raise AssertionError(f"a kernel-independent rule read a neighbour of %{k}")
            return k
        if isinstance(self.direction, tuple):
            # the chosen axis's kernel on this side: x+ or y+, x- or y-
            on_x, d_x, d_y = self.direction
            return self.b.select(on_x, self.b.op(Op.NB, k, attr=d_x), self.b.op(Op.NB, k, attr=d_y))
        return self.b.op(Op.NB, k, attr=self.direction)


def _tangents(b: Builder, root: int, memo: dict) -> tuple[int, int]:
    """(∂root/∂fragCoord.x, ∂root/∂fragCoord.y) by forward-mode AD over the
    values root depends on (the taken branch of each select, the AD
    partials of the other float operations, nothing through gradient
    stops); ``memo`` holds every value's pair, so that values asked for
    later share the work."""
    instrs = b.program.instrs
    order, stack, seen = [], [root], set()
    while stack:
        k = stack.pop()
        if k in memo or k in seen:
            continue
        seen.add(k)
        order.append(k)
        ins = instrs[k]
        if ins.type == "f" and ins.attr != STOPGRAD:
            stack.extend(ins.args)
    zero = b.f(0.0)
    for k in sorted(order):
        ins = instrs[k]
        if ins.op is Op.COORD:
            memo[k] = (b.f(1.0), zero) if ins.attr == 0 else (zero, b.f(1.0))
            continue
        if ins.op is Op.NB:
            # the neighbour's value taken to move as this pixel's does
            memo[k] = memo.get(ins.args[0], (zero, zero))
            continue
        if ins.type != "f" or ins.attr == STOPGRAD or not ins.args:
            memo[k] = (zero, zero)
            continue
        if ins.op is Op.SELECT:
            c, l, r = ins.args
            memo[k] = tuple(b.select(c, tl, tr) if not (b.is_const(tl, 0.0) and b.is_const(tr, 0.0)) else zero
                            for tl, tr in zip(memo.get(l, (zero, zero)), memo.get(r, (zero, zero))))
            continue
        if ins.op not in PARTIALS or OPS[ins.op].kind not in ("smooth", "c0"):
            memo[k] = (zero, zero)
            continue
        args = ins.args
        ts = [memo.get(a, (zero, zero)) if instrs[a].type == "f" else (zero, zero) for a in args]
        if all(b.is_const(t, 0.0) for pair in ts for t in pair):
            memo[k] = (zero, zero)
            continue
        parts = PARTIALS[ins.op](b, *args)
        out = []
        for axis in (0, 1):
            acc = zero
            for p, pair in zip(parts, ts):
                if not b.is_const(pair[axis], 0.0):
                    acc = b.add(acc, b.mul(p, pair[axis]))
            out.append(acc)
        memo[k] = tuple(out)
    return memo[root]


def _march_dependence(program: Program, n_forward: int) -> list[frozenset]:
    """Per forward value: the ray marches (hit-flag labels) whose hit point
    it is computed from (their tagged marched distance ``t_out``, from
    which the hit point and its normal are), not through gradient stops."""
    none = frozenset()
    out = [none] * n_forward
    for k in range(n_forward):
        ins = program.instrs[k]
        if ins.attr == STOPGRAD:
            continue
        attr = ins.attr
        if isinstance(attr, tuple) and len(attr) == 2 and attr[0] == "tag" and isinstance(attr[1], tuple) \
                and len(attr[1]) == 2 and attr[1][1] == "t_out":
            out[k] = frozenset((attr[1][0],))
            continue
        deps = [out[a] for a in ins.args if out[a]]
        if deps:
            out[k] = deps[0].union(*deps[1:]) if len(deps) > 1 else deps[0]
    return out


def _live_discontinuity(program: Program, n_forward: int) -> list[bool]:
    """Per forward value: depends on a discontinuity source other than
    through a gradient stop."""
    out = [False] * n_forward
    for k in range(n_forward):
        ins = program.instrs[k]
        if ins.attr == STOPGRAD:
            continue
        out[k] = (ins.op in DISCONTINUITY_SOURCES and bool(ins.args)) or any(out[a] for a in ins.args)
    return out


def _hit_parts(program: Program, n_forward: int, label) -> dict:
    """The tagged values of ray-march ``label``'s hit flag: ray origin and
    direction components, reference depth T, the points ro + T rd and the
    SDF's value there (``raymarch._hit_flag``); the hit flag itself, the
    depth and the ray-surface cosine of the converged point (the crease
    gate's parts, ``raymarch._march``)."""
    parts: dict = {"ro": [None] * 3, "rd": [None] * 3, "p": [None] * 3, "n": [None] * 3, "pos": [None] * 3}
    for k in range(n_forward):
        attr = program.instrs[k].attr
        if attr == (RAYMARCH_HIT, label):
            parts["hit"] = k
        if not (isinstance(attr, tuple) and len(attr) == 2 and attr[0] == "tag"):
            continue
        key = attr[1]
        if not (isinstance(key, tuple) and key[0] == label and isinstance(key[1], str)):
            continue
        if len(key) == 3:
            parts[key[1]][key[2]] = k
        else:
            parts[key[1]] = k
    return parts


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
        deps = b.__dict__["_march_deps"] = _march_dependence(b.program, ctx.n_forward)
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
