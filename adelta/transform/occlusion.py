"""Occluding contours of ray marches: the front surface's silhouette.

Where both rays of a kernel's pair hit a march's surface but the depth
jumps (not ``KernelContext.same_surface``), pixel A shows a front part F of
the scene at depth t_A and its neighbour B a part behind it: the
discontinuity between them is F's silhouette, B's ray grazing past F near
depth t_A.  It is sampled with appendix D.1's rule applied to F, through a
virtual hit flag ``g < 0``, g the SDF along each ray at the front ray's
reference depth (its deepest point inside F, ``raymarch._hit_flag``): the
front ray is inside there (g < 0; by the loop's verdict, like the hit
flag's, where it converged at a grazing angle without entering), the back
ray outside (g > 0, it first meets the scene further on).  Only a pair whose g has those signs is an
occluding contour (a surface seen at a grazing angle, whose depth changes
fast but continuously, is outside neither ray there).

- Δg is the difference of g between the rays at that common depth;
- the output's jump is the whole output difference across the pair (the
  seeded sum of the outputs' changes; the front side's outputs taken at a
  virtual hit of the back ray just inside F's outline,
  ``adelta.transform.limb``): every value computed from the hit
  point jumps with the surface, and their own flips are this contour's
  consequences (``KernelContext.march_gate`` gates them off; difference
  quotients of such values become this pixel's derivative,
  ``KernelContext.nb_value``), so that nothing else counts it;
- dg/dθ is the envelope theorem's (eq. 16 by way of D.1): ∂f/∂θ at the back
  ray's closest approach to F, found by golden-section search in a bracket
  around the front depth (entry to deepest point, widened by their
  distance and a small fraction of the depth, and kept below halfway to
  the back ray's own hit, where the distance falls to the back surface).

The contribution dL/dθ = ΔL/Δg · dg/dθ is added to the kernel's adjoints
by the reverse pass (``gradient.reverse_pass``); the kernel's flip count and
axis choice count the contour (``gradient.kernel_flips``) and the lazy
flag includes it (``gradient.sampled_anything``).
"""

from __future__ import annotations

from adelta.ir.ad import RAYMARCH_HIT
from adelta.ir.ops import Op
from adelta.ir.passes import instantiate
from adelta.ir.program import Program, stop_gradient
from adelta.sema.raymarch import CLOSEST_REFINE, HIT_MARGIN, golden_section
from adelta.transform.limb import limb_jump
from adelta.transform.rules import HEAVISIDE_GUARD

OCCLUSION_DEPTH_SLOPE = 2.0  # least depth change per lateral distance across an occluding contour
OUTWARD_EPS = 1.0 / 64.0  # the outward difference's step, as a fraction of the rays' offset
OUTWARD_RATIO = 4.0  # most ratio between a silhouette's first-order Δg and its samples' difference
BRACKET_MARGIN = 0.02  # the search bracket's widening beyond the front ray's chord, as a fraction of its depth


def hit_flags(program: Program, n_forward: int) -> list[int]:
    """The forward program's ray-marched hit flags (their comparisons)."""
    out = []
    for k in range(n_forward):
        attr = program.instrs[k].attr
        if isinstance(attr, tuple) and attr[:1] == (RAYMARCH_HIT,):
            out.append(k)
    return out


def virtual_flip(ctx, label) -> tuple[int, int, int]:
    """(flips, Δg, front_here) of march ``label`` for this kernel: flips
    where both rays hit and the virtual hit flag of the front one's
    surface differs between them (the front ray inside at its reference
    depth, the back ray outside there: an occluding contour); Δg = g_n - g
    at that depth; front_here where this pixel's ray is the front one."""
    b = ctx.b
    cache = b.__dict__.setdefault("_virtual_flip", {})
    key = (label, ctx.direction)
    if key not in cache and "depth" not in ctx.hit_parts(label):
        # nothing reads the march's depth or hit point (only its hit flag):
        # the output cannot change between two hitting rays
        cache[key] = (b.b(False), b.f(0.0), b.b(False))
    if key not in cache:
        parts = ctx.hit_parts(label)
        hits = b.and_(parts["hit"], ctx.nb(parts["hit"]))
        front_here = b.op(Op.LT, parts["depth"], ctx.nb(parts["depth"]))
        t_star = stop_gradient(b, b.select(front_here, parts["T"], ctx.nb(parts["T"])))
        here = [b.add(o, b.mul(t_star, d)) for o, d in zip(parts["ro"], parts["rd"])]
        there = [b.add(ctx.nb(o), b.mul(t_star, ctx.nb(d))) for o, d in zip(parts["ro"], parts["rd"])]
        g_here = instantiate(b, parts["g"], parts["p"], here)
        g_there = instantiate(b, parts["g"], parts["p"], there)
        zero = b.f(0.0)
        # the front ray is inside at its reference depth by the loop's
        # verdict (as for the hit flag, ``raymarch._hit_flag``): a ray that
        # converged at a grazing angle without entering the shape (its
        # deepest point still outside) sees the front part all the same
        inside = b.f(-HIT_MARGIN)
        g_here = b.select(b.and_(front_here, b.op(Op.GE, g_here, zero)), inside, g_here)
        g_there = b.select(b.and_(b.not_(front_here), b.op(Op.GE, g_there, zero)), inside, g_there)
        inside_out = b.and_(b.op(Op.LT, g_here, zero), b.op(Op.GT, g_there, zero))
        outside_in = b.and_(b.op(Op.GT, g_here, zero), b.op(Op.LT, g_there, zero))
        # (and the depth jumps: near a silhouette, where the chords inside
        # the shape are short, two rays on one surface may disagree too)
        flips = b.and_(b.and_(hits, ctx.depth_jumps(label, OCCLUSION_DEPTH_SLOPE)),
                       b.select(front_here, inside_out, outside_in))
        cache[key] = (flips, b.sub(g_there, g_here), front_here)
    return cache[key]


def occluding_pair(ctx, k: int) -> tuple[int, int, int]:
    """(valid, Δg, front_here) of hit flag k's march for this kernel:
    valid where the pair straddles an occluding contour of the march
    (``virtual_flip``) with |Δg| above the Heaviside guard, and sees one
    surface of every other march the flag is computed from."""
    b = ctx.b
    flips, delta, front_here = virtual_flip(ctx, ctx.ins(k).attr[1])
    valid = b.and_(flips, b.op(Op.GT, b.op(Op.ABS, delta), b.f(HEAVISIDE_GUARD)))
    gate = ctx.march_gate(k)
    if gate is not None:
        valid = b.and_(valid, gate)
    return valid, delta, front_here


def output_jumps(ctx, outputs) -> int:
    """Whether some output differs across the pair (a contour that changes
    nothing has no adjoint)."""
    b = ctx.b
    out = b.b(False)
    for v in outputs:
        n = ctx.nb(v)
        if n != v:
            out = b.or_(out, b.op(Op.NE, n, v))
    return out


def occlusion_flip(ctx, k: int, outputs) -> tuple[int, int]:
    """(sampled, |Δg|) of hit flag k's occluding contour for the kernel's
    flip count and axis choice (``gradient.kernel_flips``)."""
    valid, delta, _ = occluding_pair(ctx, k)
    return ctx.b.and_(valid, output_jumps(ctx, outputs)), ctx.b.op(Op.ABS, delta)


def occlusion_terms(ctx, k: int, seeds: dict[int, int]) -> list[tuple[int, int]]:
    """[(forward value, its adjoint contribution)] of hit flag k's
    occluding contour for this kernel: ΔL/Δg times ∂g/∂value at the back
    ray's closest approach to the front surface."""
    b = ctx.b
    valid, delta, front_here = occluding_pair(ctx, k)
    if b.is_const(valid, False):
        return []
    parts = ctx.hit_parts(ctx.ins(k).attr[1])
    zero = b.f(0.0)
    jump = zero
    for v, seed in seeds.items():
        n = ctx.nb(v)
        if n != v:
            jump = b.add(jump, b.mul(seed, b.sub(n, v)))
    if b.is_const(jump, 0.0):
        return []
    back = b.select(front_here, ctx.nb(parts["depth"]), parts["depth"])
    g_back, t_back = approach_to_front(ctx, parts, front_here, back, depth=True)
    # the front side's value of the jump just inside its outline, at a
    # virtual hit of the back ray (``transform.limb``)
    front = b.select(front_here, parts["depth"], ctx.nb(parts["depth"]))
    limb = limb_jump(ctx, ctx.ins(k).attr[1], b.not_(front_here), t_back, front)
    if limb is not None:
        jump = b.select(limb[0], limb[1], jump)
    dl_dg = b.select(valid, b.div(jump, b.select(valid, delta, b.f(1.0))), zero)
    return [(v, b.select(valid, b.mul(dl_dg, p), zero)) for v, p in ctx.copy_partials(g_back)]


def approach_to_front(ctx, parts, front_here, limit=None, depth: bool = False):
    """The SDF at the back ray's closest approach to the surface the front
    ray enters (the envelope theorem's point for dg/dθ), as a copy of the
    SDF's computation with a gradient-stopped point: golden-section search
    in a bracket around the front ray's chord (entry to deepest point,
    widened by twice its length and a small fraction of the depth, and
    kept below halfway to ``limit``, the back ray's own depth where it
    hits another part of the scene, if given).  ``front_here``: this
    pixel's ray is the front (hitting) one.  The silhouette rule takes it
    too (``rules.rule_compare``): a missing ray's own closest approach may
    be to another part of the scene than the one its neighbour hits.
    With ``depth``: (that value, the gradient-stopped depth of the
    approach)."""
    b = ctx.b
    zero = b.f(0.0)

    def pick(v, front):  # v of the front ray (front) or of the back ray
        return b.select(front_here, v, ctx.nb(v)) if front else b.select(front_here, ctx.nb(v), v)

    ro = [pick(o, False) for o in parts["ro"]]
    rd = [pick(d, False) for d in parts["rd"]]
    # (where nothing reads the march's depth, its deepest point stands in
    # for the entry)
    entry, deepest = pick(parts.get("depth", parts["T"]), True), pick(parts["T"], True)
    chord = b.op(Op.MAX, b.sub(deepest, entry), zero)
    widen = b.add(b.mul(b.f(2.0), chord), b.mul(b.f(BRACKET_MARGIN), entry))
    lo = b.op(Op.MAX, b.sub(entry, widen), zero)
    hi = b.add(deepest, widen)
    if limit is not None:
        hi = b.op(Op.MIN, hi, b.mul(b.f(0.5), b.add(deepest, limit)))

    def at(t):
        return instantiate(b, parts["g"], parts["p"], [b.add(o, b.mul(t, d)) for o, d in zip(ro, rd)])

    t_close, _ = golden_section(b, at, lo, hi, CLOSEST_REFINE)
    t_close = stop_gradient(b, t_close)
    return (at(t_close), t_close) if depth else at(t_close)


def outward_step(ctx, parts, miss_here, t, sampled) -> int:
    """Δg = g_there - g_here of a silhouette pair to first order, from the
    missing (or back) ray's side: the SDF's change between the two rays,
    taken as its slope at the missing ray's point at depth ``t`` (where
    dg/dθ is taken: its closest approach to the surface the other ray
    enters) times the rays' offset at that depth.  This is eq. 16's
    denominator <∂f/∂p, ∂p/∂x_d> for the pair, so that ΔL/Δg · dg/dθ is
    the jump times the edge's own motion (D.1).  The difference of the two
    rays' samples at one depth is not: where the surface has an edge (a
    box's side seen face on) g is kinked across the silhouette, and at the
    hitting ray's deepest point, deeper than the edge, the diverging
    missing ray is further out; measured on a flat box, its width's total
    0.85x of a supersampled render's derivative.  The slope is a one-sided
    difference outward (away from the other ray, where the distance is the
    smooth Euclidean one), a sixty-fourth of the offset.  ``sampled``, the
    samples' difference, is kept where the two disagree in sign or by more
    than a factor of OUTWARD_RATIO (a point that is no closest approach)."""
    b = ctx.b

    def pick(v, miss):
        return b.select(miss_here, v, ctx.nb(v)) if miss else b.select(miss_here, ctx.nb(v), v)

    p_miss = [b.add(pick(o, True), b.mul(t, pick(d, True))) for o, d in zip(parts["ro"], parts["rd"])]
    out = [b.add(b.sub(pick(o, True), pick(o, False)), b.mul(t, b.sub(pick(d, True), pick(d, False))))
           for o, d in zip(parts["ro"], parts["rd"])]
    eps = b.f(OUTWARD_EPS)
    f0 = instantiate(b, parts["g"], parts["p"], p_miss)
    f1 = instantiate(b, parts["g"], parts["p"], [b.add(p, b.mul(eps, q)) for p, q in zip(p_miss, out)])
    slope = b.div(b.sub(f1, f0), eps)
    step = b.select(miss_here, b.neg(slope), slope)
    ratio = b.f(OUTWARD_RATIO)
    agrees = b.and_(b.op(Op.GT, b.mul(step, sampled), b.f(0.0)),
                    b.and_(b.op(Op.LT, b.op(Op.ABS, sampled), b.mul(ratio, b.op(Op.ABS, step))),
                           b.op(Op.LT, b.op(Op.ABS, step), b.mul(ratio, b.op(Op.ABS, sampled)))))
    return b.select(agrees, step, sampled)
