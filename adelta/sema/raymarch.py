"""The ray-marching primitive (paper appendix D): ``raymarch(sdf, ro, rd, N)``.

``sdf`` names an ordinary user function ``float sdf(vec3 p)``; ``ro``, ``rd``
are the ray origin and direction; ``N`` a constant iteration count; an
optional fifth argument is the far distance (default 1e4).  The result is a
``RaymarchHit`` struct ``{bool hit; float t; vec3 pos; vec3 normal;}``.  A
program may march any number of times, with any number of SDFs.

Forward: sphere tracing with the reference implementation's convergence
test (converged when ``sdf < 0.0004 t``; the closest approach is tracked,
starting at distance 10), unrolled with predicates like any loop.

Gradients, without differentiating through the loop (a long tape and wrong
silhouettes):

- the marched distance enters the rest of the program as one Newton step
  from the (gradient-stopped) converged distance ``T``:
  ``t = T - f(ro + T rd) / <grad f, rd>``.  Its value is ``T`` up to the
  convergence tolerance; its derivative is the implicit function theorem's
  ``dt/dθ = -(∂f/∂θ + <∇f, ∂ro/∂θ + T ∂rd/∂θ>) / <∇f, rd>`` (paper eq. 14);
- the hit flag is the comparison ``g < 0`` where ``g`` is the distance to
  the surface at the ray's reference depth (the deepest point of a hitting
  ray inside the shape, the closest approach of a missing one); the
  Heaviside rule samples it pairwise (appendix D.1: both rays of a pair at
  the common depth max(T, T_n)), for smooth silhouettes and creases
  between sub-surfaces (D.2) alike; dg/dθ is the missing ray's, at its
  closest approach, refined by golden-section search, from a plain copy
  of the SDF there (the envelope theorem's derivative, not the forward
  g's under the kernel's rules); Δg is taken to first order from the
  missing side, the SDF's slope there times the rays' offset (eq. 16's
  denominator, ``occlusion.outward_step``), the samples' difference only
  where the two disagree (across a box's edge g is kinked); the output's
  jump it divides has its hitting side's value at a virtual hit of the
  missing ray just inside the outline (``adelta.transform.limb``: near a
  curved limb the shading at the hitting pixel's centre differs).  Where g does not
  change sign between the rays at that depth (the missing ray passes
  closest to another part of the scene, further on), both are taken near
  the hitting ray's depth instead: Δg at its deepest point, dg/dθ at the
  missing ray's closest approach to the surface it enters
  (``KernelContext.pairwise``, ``occlusion.approach_to_front``);
- values computed from the hit point (the tagged marched distance
  ``t_out`` and everything from it: position, normal, shading) take
  difference quotients, and their comparisons Dirac terms, only where the
  neighbour's ray sees the same surface (``KernelContext.nb_value``,
  ``march_gate``, ``same_surface``): across a silhouette or an occluding
  contour the march's own rule accounts for the whole jump;
- the normal is the gradient of the SDF at the hit point, differentiated
  automatically from the user's function (no hand-written normals), and
  itself differentiable;
- the normal's masks (which sub-surface of a CSG shape is nearest, the
  signs of a box's local coordinates) are interior creases (appendix D.2):
  they take the Heaviside rule where both rays of a pair hit, neither is
  tangent to its surface (the converged point's and the shading normal's
  cosines below -0.1: facing the ray) and the depth is continuous across
  the pair
  (D.3's classification; ``KernelContext.crease_gate``), with the
  comparison's analytic change along the axis for its difference
  (``rules._crease_samples``): with the marched distance's implicit
  derivative this is eq. 20, the other sub-surface being the comparison's
  other operand, so every min/max is tried once (linear in their number,
  D.3).  At a silhouette the neighbour's ray reaches another part of the
  shape and those masks flip too: gated off there, they leave the hit
  flag's kernel valid.  Flips of functions of one hit point in one pair
  (the normal's mask and the shader's own material test at a crease of a
  min()) are one feature curve crossed by the hit point and count once
  in the kernel's flip count (``gradient.kernel_flips``).

Parameters the primitive depends on are excluded from random variables
(appendix D.4): ``Program.meta["raymarch_params"]``.

Occluding contours (one part of the scene over another: both rays hit,
the depth jumps) are sampled as the front part's silhouette, D.1's rule on
a virtual hit flag at the front ray's reference depth
(``adelta.transform.occlusion``).
"""

from __future__ import annotations

from adelta.diagnostics import AdeltaError
from adelta.ir.ops import COMPARES, JUMPS, Op
from adelta.ir.program import Instr, stop_gradient, tag
from adelta.parser import ast as A
from adelta.sema.types import BOOL, FLOAT, INT, ScalarType, StructType, VectorType
from adelta.sema.values import Val
from adelta.ir.ad import CREASE, NO_DIRAC, RAYMARCH_HIT as HIT, dot, reverse_ad

VEC3 = VectorType("float", 3)
HIT_TYPE = StructType("RaymarchHit", (("hit", BOOL), ("t", FLOAT), ("pos", VEC3), ("normal", VEC3)))
CONVERGENCE = 0.0004  # converged when sdf < CONVERGENCE * t (reference implementation)
CLOSEST_START = 10.0  # initial closest distance (reference implementation)
INTERIOR_STEPS = 24  # steps marching on inside the shape to find a hitting ray's deepest point
INTERIOR_MIN_STEP = 1e-3  # their least length, as a fraction of the hit distance
DEFAULT_FAR = 1e4
HIT_MARGIN = 1e-6
CLOSEST_REFINE = 10  # golden-section steps refining a missing ray's closest approach (bracket x 0.618^11)
GOLDEN = 0.6180339887
NORMAL_INSET = 1e-3  # the normal is evaluated this fraction of t inside the surface


def err(span, msg):
    return AdeltaError(msg, span)


def lower_raymarch(el, e: A.Call) -> Val:
    """Lower one ``raymarch(...)`` call with the elaborator ``el``."""
    if len(e.args) not in (4, 5):
        raise err(e.span, "raymarch() takes (sdf, ro, rd, iterations[, far])")
    fn = e.args[0]
    if not isinstance(fn, A.Name) or fn.id not in el.functions:
        raise err(fn.span, "the first argument of raymarch() must be the name of a function 'float f(vec3 p)'")
    sigs = [s for s in el.functions[fn.id] if len(s.params) == 1 and s.params[0][1] == VEC3
            and s.params[0][2] == "in" and s.return_type == FLOAT]
    if not sigs:
        raise err(fn.span, f"'{fn.id}' must be a function 'float {fn.id}(vec3 p)' to be ray-marched")
    sdf = sigs[0]
    ro = el.coerce(el.expr(e.args[1]), VEC3, e.args[1].span, "the ray origin of raymarch()")
    rd = el.coerce(el.expr(e.args[2]), VEC3, e.args[2].span, "the ray direction of raymarch()")
    n_iter = el.const_size(e.args[3], e.args[3].span)
    if n_iter > 4096:
        raise err(e.args[3].span, "raymarch() takes at most 4096 iterations")
    far = None
    if len(e.args) == 5:
        far = el.coerce(el.expr(e.args[4]), FLOAT, e.args[4].span, "the far distance of raymarch()")
    if el.frames and el.frame.name != "<global>":
        el.call_edges.setdefault(el.frame.key, []).append((sdf.describe(), e.span))
    if el.check:
        return Val(HIT_TYPE, [el.b.leaf(Op.UNIFORM, f"__raymarch.{len(el.b.program.instrs)}.{j}", c)
                              for j, c in enumerate(HIT_TYPE.comps())])
    return _march(el, sdf, ro, rd, n_iter, far, e)


def _call_sdf(el, sdf, p: list[int], e) -> int:
    result, _ = el.inline(sdf, [Val(VEC3, list(p))], e.span)
    return result.comps[0]


def _march(el, sdf, ro: Val, rd: Val, n_iter: int, far, e) -> Val:
    b = el.b
    zero, one = b.f(0.0), b.f(1.0)
    far_v = far.comps[0] if far is not None else b.f(DEFAULT_FAR)
    t = zero
    hit = b.b(False)
    t_close = zero
    d_close = b.f(CLOSEST_START)
    t_before = zero  # the sample before the closest one
    t_last = zero
    for _ in range(n_iter):
        p = [b.add(o, b.mul(t, d)) for o, d in zip(ro.comps, rd.comps)]
        dist = _call_sdf(el, sdf, p, e)
        active = b.and_(b.not_(hit), b.op(Op.LT, t, far_v))
        closer = b.and_(active, b.op(Op.LT, dist, d_close))
        d_close = b.select(closer, dist, d_close)
        t_before = b.select(closer, t_last, t_before)
        t_close = b.select(closer, t, t_close)
        t_last = t
        converged = b.and_(active, b.op(Op.LT, dist, b.mul(b.f(CONVERGENCE), t)))
        hit = b.or_(hit, converged)
        t = b.select(b.and_(active, b.not_(converged)), b.add(t, dist), t)
        el.check_size(e.span)
    # Implicit gradients at the converged (or closest) distance.
    T = stop_gradient(b, b.select(hit, t, t_close))
    label = len(b.program.instrs)
    p_star = [tag(b, b.add(o, b.mul(T, d)), (label, j)) for j, (o, d) in enumerate(zip(ro.comps, rd.comps))]
    f_star = _call_sdf(el, sdf, p_star, e)
    grad = sdf_gradient(b, f_star, p_star)
    den = dot(b, grad, rd.comps)
    t_close = _closest_approach(el, sdf, ro, rd, t_before, t_close, d_close, e)
    hit_out = _hit_flag(el, sdf, ro, rd, t, hit, t_close, e)
    hit_label = b.program.instrs[hit_out].attr[1]
    # the crease gate's per-pixel parts (``_mark_creases``): the cosine
    # between the ray and the surface, the depth
    scale = b.op(Op.SQRT, b.mul(dot(b, grad, grad), dot(b, rd.comps, rd.comps)))
    cosine = tag(b, stop_gradient(b, b.div(den, b.op(Op.MAX, scale, b.f(1e-30)))), (hit_label, "cos"))
    T = tag(b, T, (hit_label, "depth"))
    usable = b.and_(hit, b.op(Op.GT, b.op(Op.ABS, cosine), b.f(1e-6)))
    # selects inside the primitive carry no Dirac terms: its discontinuities
    # are the hit flag below and the normal's creases
    # dt/dθ = -(df/dθ)/den at f = 0 (eq. 14): den's own derivative meets
    # f's value, zero up to the convergence tolerance
    newton = b.div(f_star, b.op(Op.SELECT, usable, stop_gradient(b, den), one, attr=NO_DIRAC))
    # tagged: values computed from the hit point are found from it
    # (``KernelContext.march_gate``)
    t_out = tag(b, b.op(Op.SELECT, usable, b.sub(T, newton), T, attr=NO_DIRAC), (hit_label, "t_out"))
    pos = [b.add(o, b.mul(t_out, d)) for o, d in zip(ro.comps, rd.comps)]
    # the normal at the differentiable hit point, so that it follows the
    # surface as parameters move it; taken a hair inside the surface, where
    # CSG distance functions (max/min of sub-surfaces) have a piecewise
    # constant gradient with sharp creases, rather than outside near an
    # edge, where the Euclidean distance's gradient turns over a width of
    # the convergence tolerance
    inside = b.mul(b.f(NORMAL_INSET), T)
    label = len(b.program.instrs)
    pos_tagged = [tag(b, b.add(q, b.mul(inside, d)), (hit_label, "pos", j)) for j, (q, d) in enumerate(zip(pos, rd.comps))]
    grad_at_pos = sdf_gradient(b, _call_sdf(el, sdf, pos_tagged, e), pos_tagged, creases=True)
    _mark_creases(b, label, hit_label)
    length = b.op(Op.SQRT, dot(b, grad_at_pos, grad_at_pos))
    inv = b.div(one, b.op(Op.SELECT, b.op(Op.GT, length, b.f(1e-30)), length, one, attr=NO_DIRAC))
    # tagged: the crease gate's tangent test reads the normal too
    normal = [tag(b, b.mul(g, inv), (hit_label, "n", j)) for j, g in enumerate(grad_at_pos)]
    el.raymarch_roots.append(f_star)
    return Val(HIT_TYPE, [hit_out, t_out] + pos + normal)


def _closest_approach(el, sdf, ro: Val, rd: Val, t_before, t_close, d_close, e) -> int:
    """A missing ray's closest approach to the surface, refined from the
    march's closest sample by golden-section search between its
    neighbouring samples: the envelope theorem's point must be the
    minimum itself (sampled before it, near a box's edge, the nearest
    feature is a face, whose motion along the ray counts wrongly)."""
    b = el.b

    def at(t):
        return _call_sdf(el, sdf, [b.add(o, b.mul(t, d)) for o, d in zip(ro.comps, rd.comps)], e)

    best, f_best = golden_section(b, at, t_before, b.add(t_close, d_close), CLOSEST_REFINE)
    return b.select(b.op(Op.LT, f_best, d_close), best, t_close)


def golden_section(b, at, lo: int, hi: int, steps: int) -> tuple[int, int]:
    """(t, at(t)) of the minimum of ``at`` (a function building IR from
    an IR distance) in [lo, hi], by ``steps`` golden-section steps after
    two first evaluations (the bracket shrinks by 0.618^(steps+1))."""
    ratio = b.f(GOLDEN)
    x1 = b.sub(hi, b.mul(ratio, b.sub(hi, lo)))
    x2 = b.add(lo, b.mul(ratio, b.sub(hi, lo)))
    f1, f2 = at(x1), at(x2)
    for _ in range(steps):
        left = b.op(Op.LT, f1, f2)  # the minimum is in [lo, x2]
        lo, hi = b.select(left, lo, x1), b.select(left, x2, hi)
        new = b.select(left, b.sub(hi, b.mul(ratio, b.sub(hi, lo))), b.add(lo, b.mul(ratio, b.sub(hi, lo))))
        f_new = at(new)
        x1, x2, f1, f2 = (b.select(left, new, x2), b.select(left, x1, new),
                          b.select(left, f_new, f2), b.select(left, f1, f_new))
    return b.select(b.op(Op.LT, f1, f2), x1, x2), b.op(Op.MIN, f1, f2)


def _hit_flag(el, sdf, ro: Val, rd: Val, t_hit, hit, t_close, e) -> int:
    """The hit flag as ``g < 0``, ``g`` the distance to the surface at the
    ray's reference depth ``T``: the deepest point of a hitting ray inside
    the shape, the closest approach of a missing one (appendix D.1), its
    sign forced to the loop's verdict.  The comparison is marked HIT so
    that the gradient transform samples it pairwise: across a silhouette
    both rays are evaluated at one common depth, so that Δg is the change
    of one continuous function of the pixel position
    (``adelta.transform.context.KernelContext.pairwise``); by the envelope
    theorem dg/dθ is ∂f/∂θ at the compared point (taken on the missing
    ray's side, where the distance is smooth: inside a CSG shape it has
    creases)."""
    b = el.b
    # a hitting ray's deepest point inside the shape: march on inside
    # (steps of the distance to the surface, at least a small fraction of t)
    t_in = t_hit
    d_min = b.f(CLOSEST_START)
    t_min = t_hit
    for _ in range(INTERIOR_STEPS):
        p = [b.add(o, b.mul(t_in, d)) for o, d in zip(ro.comps, rd.comps)]
        dist = _call_sdf(el, sdf, p, e)
        deeper = b.and_(hit, b.op(Op.LT, dist, d_min))
        d_min = b.select(deeper, dist, d_min)
        t_min = b.select(deeper, t_in, t_min)
        step = b.op(Op.MAX, b.neg(dist), b.mul(b.f(INTERIOR_MIN_STEP), t_hit))
        t_in = b.select(hit, b.add(t_in, step), t_in)
    label = len(b.program.instrs)
    ro_t = [tag(b, o, (label, "ro", j)) for j, o in enumerate(ro.comps)]
    rd_t = [tag(b, d, (label, "rd", j)) for j, d in enumerate(rd.comps)]
    T = tag(b, stop_gradient(b, b.select(hit, t_min, t_close)), (label, "T"))
    points = [tag(b, b.add(o, b.mul(T, d)), (label, "p", j)) for j, (o, d) in enumerate(zip(ro_t, rd_t))]
    g = tag(b, _call_sdf(el, sdf, points, e), (label, "g"))
    zero = b.f(0.0)
    # the sign must be the loop's verdict (a hitting ray stops within the
    # convergence tolerance, usually just outside): a constant
    # (gradient-stopped) nudge where the two disagree
    wrong_hit = b.and_(hit, b.op(Op.GE, g, zero))
    wrong_miss = b.and_(b.not_(hit), b.op(Op.LE, g, zero))
    nudge = b.select(wrong_hit, b.add(g, b.f(HIT_MARGIN)), b.select(wrong_miss, b.sub(g, b.f(HIT_MARGIN)), zero))
    s = b.sub(g, stop_gradient(b, nudge))
    el.raymarch_roots.append(g)
    return b.op(Op.LT, s, zero, attr=(HIT, label))


def _mark_creases(b, start: int, hit_label) -> None:
    """Mark the comparisons and jumps of the SDF's evaluation at the hit
    point (instructions from ``start`` on: the normal's masks) as interior
    creases of march ``hit_label``: the gradient transform gives them the
    ordinary Heaviside rule only where the crease gate holds
    (``adelta.transform.context.KernelContext.crease_gate``)."""
    instrs = b.program.instrs
    for k in range(start, len(instrs)):
        ins = instrs[k]
        if ins.attr is not None or not (ins.op in COMPARES or ins.op in JUMPS):
            continue
        if ins.op in COMPARES and any(b.type_of(a) != "f" for a in ins.args):
            continue
        marked = Instr(ins.op, ins.args, ins.type, (CREASE, hit_label))
        del b._index[ins.key()]
        instrs[k] = marked
        b._index[marked.key()] = k


def sdf_gradient(b, root: int, points: list[int], creases: bool = False) -> list[int]:
    """∂root/∂points[j] as IR, by reverse-mode AD over the instructions
    between the points and the root (the taken branch of each select; no
    gradient through comparisons, as for min and max).  The result's
    piecewise-constant parts (the selects' and min/max/abs masks) carry no
    Dirac terms of their own, unless ``creases`` (the normal: its masks are
    then marked by ``_mark_creases``)."""
    program = b.program
    lo = min(points)
    targets = set(points)
    reaches = {}
    for k in range(lo, root + 1):
        ins = program.instrs[k]
        reaches[k] = k in targets or any(reaches.get(a, False) for a in ins.args if a >= lo)
    adj = reverse_ad(b, root, lambda k: k not in targets,
                     lambda x: x >= lo and reaches.get(x, False), dirac_free=not creases)
    return [adj.get(p, b.f(0.0)) for p in points]
