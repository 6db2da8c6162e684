"""The kernel context of the gradient transform (``KernelContext``): what a
gradient rule (``adelta.transform.rules``) may ask while the reverse pass
builds one pre-filtering kernel's contributions: the builder, the
continuity facts, a value's sample at the kernel's neighbour, and for ray
marches the pairwise samples of silhouettes and occluding contours, the
crease gate, the march gate and copies of the SDF's partials."""

from __future__ import annotations

from adelta.ir.ad import PARTIALS, RAYMARCH_HIT, dot, reverse_ad
from adelta.ir.continuity import DISCONTINUITY_SOURCES, Continuity
from adelta.ir.ops import OPS, Op
from adelta.ir.passes import instantiate
from adelta.ir.program import STOPGRAD, Builder, Instr, Program, stop_gradient
from adelta.transform.occlusion import approach_to_front, outward_step, virtual_flip

__all__ = ["KernelContext", "march_dependence", "TANGENT", "CREASE_DEPTH_SLOPE"]

TANGENT = 0.1  # a ray is tangent to a surface where |cos(ray, normal)| <= TANGENT (appendix D.3)
CREASE_DEPTH_SLOPE = 20.0  # most depth change per lateral distance across a crease (tangent rays excluded)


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
        self.seeds: dict[int, int] | None = None  # the outputs' seeds, set by the reverse pass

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

    def pairwise(self, k: int) -> tuple[int, int, int, int, int, int]:
        """(Δg, g here, g of the neighbour at its own depth, near, g of
        this pixel at its own depth, the depth on the missing ray where
        dg/dθ is taken) of a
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
            t_star = stop_gradient(b, b.select(near, t_miss, t_far))
            delta = outward_step(self, parts, b.not_(k), t_star, b.sub(g_there, g_here))
            cache[key] = (delta, g_here, g_own, near, g_mine, t_star)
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
            deps = b.__dict__["_march_deps"] = march_dependence(b.program, self.n_forward)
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


def march_dependence(program: Program, n_forward: int) -> list[frozenset]:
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
