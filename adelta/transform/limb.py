"""The hit side's value of a ray-marched silhouette's jump: the shading
just inside the outline, not at the hitting pixel's centre.

Aδ's rule for a silhouette (appendix D.1) or an occluding contour
(``adelta.transform.occlusion``) multiplies the output's jump ΔL by the
edge's motion.  ΔL belongs to the edge itself: the output just inside the
outline minus just outside.  Read as the difference of the two pixels'
outputs, its inside value is the shading at the hitting ray's hit point,
up to a pixel inside; near a curved object's limb the normal turns fast
(like the square root of the distance to the limb), so that value differs
from the limb's: a shaded capsule's silhouette lost 15% of its radius's
gradient, a shaded sphere's a quarter.

The inside value is taken instead from a virtual hit of the missing (or
back) ray: from its point p* where dg/dθ is taken (its closest approach to
the surface the other ray enters), the surface's nearest point, pushed a
small distance ε inside along the SDF's gradient, is q; the ray from the
missing ray's origin through q enters the surface at H (the first sign
change of the SDF on the segment from in front of the surface to q,
found by bisection).  H is on the surface just inside the outline as seen
from the missing ray: on a smooth surface near the limb, on a box's front
face just inside its edge (where p*'s own normal would be the side face's).
The outputs are then evaluated again as a copy of their computation from
the march's results (``instantiate_outputs``) with the hit flag true, the
hit point H and its depth, every other input the missing ray's pixel's, so
that any shading program gets its own value at H: the normal, the material
test, a shadow ray, all recomputed there.

ε is a fraction of the rays' offset (INSIDE_FRACTION: smaller is closer
to the limb; measured on a shaded capsule, 0.3 of the offset left 0.86x of
the supersampled radius derivative, 0.02 0.93x).  The copy's normal is
evaluated half of ε inside H (the march evaluates it NORMAL_INSET times
its depth inside the hit point, ``raymarch._march``, which beside a box's
edge, further than ε, would reach the side face).  Where H sees another
sub-surface than the hitting ray (a mask of the normal's computation
differs: a box's side face seen edge on, narrower than a pixel, beside the
front face the hitting ray sees), the pixel's value holds that crease's
jump too, which moves with the outline and no other rule samples; and
where the construction fails (the segment does not start outside and end
inside), the pixels' outputs are used, as before.

The error left: the shading ε inside the limb (on a sphere of radius R
the normal turns by about sqrt(2ε/R) from the limb's), and the shading's
own derivative near the limb, singular there, which the AD part samples
at the pixel centre (the shaded capsule's 7%).  The cost: per kernel, a
bisection of LIMB_BISECTIONS evaluations of the SDF and one copy of the
shading (the corpus ray marches' gradient programs grow by 20-25%).
"""

from __future__ import annotations

from adelta.ir.ad import CREASE, RAYMARCH_HIT, dot
from adelta.ir.ops import Op
from adelta.ir.passes import instantiate
from adelta.ir.program import is_tag, stop_gradient
from adelta.sema.raymarch import NORMAL_INSET, sdf_gradient

INSIDE_FRACTION = 0.02  # ε, the virtual hit's distance inside the outline, as a fraction of the rays' offset
LIMB_BISECTIONS = 14  # bisection steps for the virtual hit's entry point (bracket x 2^-14)
LIMB_MARGIN = 0.05  # the bisection starts this fraction of the depth in front of the surface


def limb_outputs(ctx, label, outer_here, t_star, entry, outputs) -> tuple[int, dict[int, int]] | None:
    """(ok, {output: its value at the virtual hit}) of march ``label``'s
    silhouette or occluding contour for this kernel: ``outer_here`` where
    this pixel's ray is the missing (or back) one, ``t_star`` the depth of
    its point where dg/dθ is taken, ``entry`` the other ray's hit depth.
    None where nothing reads the march's hit point."""
    b = ctx.b
    parts = ctx.hit_parts(label)
    t_out = parts.get("t_out")
    if t_out is None or parts.get("hit") is None:
        return None

    def outer(v):
        return b.select(outer_here, v, ctx.nb(v))

    ro = [outer(o) for o in parts["ro"]]
    rd = [outer(d) for d in parts["rd"]]
    t_star = stop_gradient(b, t_star)
    p_star = [stop_gradient(b, b.add(o, b.mul(t_star, d))) for o, d in zip(ro, rd)]
    f_star = instantiate(b, parts["g"], parts["p"], p_star)
    grad = sdf_gradient(b, f_star, p_star)
    length = b.op(Op.SQRT, dot(b, grad, grad))
    zero, one = b.f(0.0), b.f(1.0)
    unit = b.op(Op.GT, length, b.f(1e-12))
    normal = [b.div(g, b.select(unit, length, one)) for g in grad]
    # the rays' offset at that depth, for ε
    apart = [b.add(b.sub(ctx.nb(o), o), b.mul(t_star, b.sub(ctx.nb(d), d))) for o, d in zip(parts["ro"], parts["rd"])]
    offset = b.op(Op.SQRT, dot(b, apart, apart))
    eps = b.mul(b.f(INSIDE_FRACTION), offset)
    push = b.add(f_star, eps)
    q = [stop_gradient(b, b.sub(p, b.mul(push, n))) for p, n in zip(p_star, normal)]
    u = [b.sub(qj, o) for qj, o in zip(q, ro)]

    def at(s):
        return instantiate(b, parts["g"], parts["p"], [b.add(o, b.mul(s, uj)) for o, uj in zip(ro, u)])

    # the segment from in front of the surface (the nearer of q and the
    # other ray's hit, less a margin) to q
    rr = dot(b, rd, rd)
    t_q = b.div(dot(b, u, rd), b.select(b.op(Op.GT, rr, zero), rr, one))
    start = b.mul(b.f(1.0 - LIMB_MARGIN), b.op(Op.MIN, stop_gradient(b, entry), t_q))
    lo = b.op(Op.MAX, b.div(start, b.select(b.op(Op.GT, t_q, zero), t_q, one)), zero)
    hi = one
    ok = b.and_(b.and_(unit, b.op(Op.GT, t_q, zero)),
                b.and_(b.op(Op.GT, at(lo), zero), b.op(Op.LT, at(hi), zero)))
    half = b.f(0.5)
    for _ in range(LIMB_BISECTIONS):
        mid = b.mul(half, b.add(lo, hi))
        inside = b.op(Op.LT, at(mid), zero)
        lo, hi = b.select(inside, lo, mid), b.select(inside, mid, hi)
    hit_point = [stop_gradient(b, b.add(o, b.mul(hi, uj))) for o, uj in zip(ro, u)]
    depth = stop_gradient(b, b.mul(hi, t_q))
    mapping = {parts["hit"]: b.b(True), t_out: depth}
    if "depth" in parts:
        # the normal is evaluated NORMAL_INSET times the march's depth
        # inside the hit point (``raymarch._march``): at the virtual hit,
        # half of ε inside, so that beside a box's edge it is the face's
        mapping[parts["depth"]] = stop_gradient(b, b.mul(b.f(0.5 / NORMAL_INSET), eps))
    for j, (o, d) in enumerate(zip(parts["ro"], parts["rd"])):
        pos = b.add(_tagged(b, o), b.mul(t_out, _tagged(b, d)))
        if pos < ctx.n_forward and not b.is_const(pos):  # (a constant: a component the ray does not move)
            mapping[pos] = hit_point[j]
    masks = [k for k in range(ctx.n_forward) if b.instr(k).attr == (CREASE, label)]
    values = instantiate_outputs(ctx, list(outputs) + masks, mapping, outer)
    # the virtual hit must see the sub-surface the hitting ray sees (every
    # mask of the normal's computation alike): across a crease between
    # them (a box's side face seen edge on, narrower than a pixel, beside
    # its front face) the pixel's value holds the crease's jump too, which
    # moves with the outline and no other rule samples
    for k in masks:
        if values[k] != k:
            ok = b.and_(ok, b.op(Op.EQ, values[k], b.select(outer_here, ctx.nb(k), k)))
    return ok, {v: values[v] for v in outputs}


def _tagged(b, k: int) -> int:
    """The value a tag ``add v, 0`` copies (its operands in either order:
    a re-emitted program orders them)."""
    x, y = b.instr(k).args
    return y if b.is_const(x, 0.0) else x


def instantiate_outputs(ctx, outputs, mapping: dict[int, int], outer) -> dict[int, int]:
    """{output: a copy of its computation} with ``mapping``'s values in
    place of forward values, and ``outer(v)`` in place of every other
    forward value v the copy reads (which pixel's).  Copies keep no tags
    nor rule marks (they are no forward values)."""
    b = ctx.b
    mapping = dict(mapping)
    memo: dict[int, int] = {}

    def arg(a):
        if a in mapping:
            return mapping[a]
        if a not in memo:
            memo[a] = outer(a) if ctx.x_dependent(a) else a
        return memo[a]

    top = max(outputs) if outputs else -1
    for k in range(min(mapping), min(top, ctx.n_forward - 1) + 1):
        if k in mapping:
            continue
        ins = b.program.instrs[k]
        if not any(a in mapping for a in ins.args):
            continue
        attr = ins.attr
        if is_tag(attr) or (isinstance(attr, tuple) and attr[:1] in ((RAYMARCH_HIT,), (CREASE,))):
            attr = None
        mapping[k] = b.op(ins.op, *(arg(a) for a in ins.args), attr=attr)
    return {v: mapping[v] if v in mapping else arg(v) for v in outputs}


def limb_jump(ctx, label, outer_here, t_star, entry) -> tuple[int, int] | None:
    """(ok, Σ seed · (L_n - L)) across this kernel's pair with the inside
    side's outputs at the virtual hit (``limb_outputs``); None where the
    construction does not apply."""
    seeds = getattr(ctx, "seeds", None)
    if not seeds:
        return None
    b = ctx.b
    cache = b.__dict__.setdefault("_limb_jump", {})
    key = (label, ctx.direction, outer_here, t_star, entry)
    if key not in cache:
        virtual = limb_outputs(ctx, label, outer_here, t_star, entry, list(seeds))
        if virtual is None:
            cache[key] = None
        else:
            ok, values = virtual
            jump = b.f(0.0)
            for v, seed in seeds.items():
                here = b.select(outer_here, v, values[v])
                there = b.select(outer_here, values[v], ctx.nb(v))
                jump = b.add(jump, b.mul(seed, b.sub(there, here)))
            cache[key] = (ok, jump)
    return cache[key]
