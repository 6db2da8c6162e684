"""Occluding contours of a ray march (one part of the scene over another:
both rays hit, the depth jumps), sampled as the front surface's silhouette
(``adelta.transform.occlusion``), against supersampled renders."""

import numpy as np

from adelta.api import Shader
from adelta.evaluate.reference import box3, supersampled_difference

S = (64, 64)

# A flat-coloured sphere wholly in front of a larger box: its whole outline
# is an occluding contour (no silhouette against the background).
SPHERE_OVER_BOX = """
param vec3  sphere_center = vec3(0.0, 0.0, 3.5) in [-2.0, 6.0];
param float sphere_radius = 0.6 in [0.1, 1.5];
param vec3  box_center    = vec3(0.3, 0.1, 5.0) in [-2.0, 6.0];
param vec3  box_half      = vec3(1.4, 1.2, 0.5) in [0.1, 1.5];

float sdSphere(vec3 p) { return length(p - sphere_center) - sphere_radius; }
float sdBox(vec3 p) {
    vec3 q = abs(p - box_center) - box_half;
    return length(max(q, 0.0)) + min(max(q.x, max(q.y, q.z)), 0.0);
}
float sdScene(vec3 p) { return min(sdSphere(p), sdBox(p)); }

void mainImage(out vec4 fragColor, in vec2 fragCoord) {
    vec2 uv = (fragCoord - 0.5 * iResolution.xy) / iResolution.y;
    vec3 rd = normalize(vec3(uv, 1.0));
    RaymarchHit h = raymarch(sdScene, vec3(0.0), rd, 96);
    vec3 col = vec3(0.95, 0.95, 0.92);
    if (h.hit) col = sdSphere(h.pos) < sdBox(h.pos) ? vec3(0.8, 0.4, 0.3) : vec3(0.3, 0.6, 0.9);
    fragColor = vec4(col, 1.0);
}
"""

# Two shaded boxes overlapping in depth (the front one's back face is
# behind the back one's front face), the front one covering a corner of the
# other.  Written after the rule, not used while designing it.
TWO_BOXES = """
param vec3 front_center = vec3(-0.25, -0.1, 4.0) in [-2.0, 6.0];
param vec3 front_half   = vec3(0.45, 0.45, 0.45) in [0.1, 1.5];
param vec3 back_center  = vec3(0.5, 0.2, 5.0) in [-2.0, 6.0];
param vec3 back_half    = vec3(0.6, 0.6, 0.6) in [0.1, 1.5];

float sdBoxAt(vec3 p, vec3 c, vec3 b) {
    vec3 q = abs(p - c) - b;
    return length(max(q, 0.0)) + min(max(q.x, max(q.y, q.z)), 0.0);
}
float sdFront(vec3 p) { return sdBoxAt(p, front_center, front_half); }
float sdBack(vec3 p) { return sdBoxAt(p, back_center, back_half); }
float sdScene(vec3 p) { return min(sdFront(p), sdBack(p)); }

void mainImage(out vec4 fragColor, in vec2 fragCoord) {
    vec2 uv = (fragCoord - 0.5 * iResolution.xy) / iResolution.y;
    vec3 rd = normalize(vec3(uv, 1.0));
    RaymarchHit h = raymarch(sdScene, vec3(0.0), rd, 96);
    vec3 col = vec3(1.0);
    if (h.hit) {
        vec3 albedo = sdFront(h.pos) < sdBack(h.pos) ? vec3(0.2, 0.6, 0.3) : vec3(0.7, 0.3, 0.6);
        col = albedo * (0.4 + 0.6 * abs(dot(h.normal, normalize(vec3(0.2, 0.3, -1.0)))));
    }
    fragColor = vec4(col, 1.0);
}
"""


# A shaded sphere sunk in a floor plane, seen from above (written after the
# rule, not used while designing it): where the sphere meets the floor the
# hit point crosses a crease of one min() (appendix D.2), at which both
# the normal's sub-surface mask and the shader's own material test flip.
SPHERE_IN_FLOOR = """
param vec3  ball_center = vec3(0.15, -0.05, 4.0) in [-2.0, 6.0];
param float ball_radius = 0.55 in [0.05, 1.5];
param float floor_height = -0.35 in [-2.0, 2.0];

float sdBall(vec3 p) { return length(p - ball_center) - ball_radius; }
float sdFloor(vec3 p) { return p.y - floor_height; }
float sdScene(vec3 p) { return min(sdBall(p), sdFloor(p)); }

void mainImage(out vec4 fragColor, in vec2 fragCoord) {
    vec2 uv = (fragCoord - 0.5 * iResolution.xy) / iResolution.y;
    vec3 ro = vec3(0.0, 1.2, 0.0);
    vec3 fw = normalize(vec3(0.0, -0.6, 1.0));
    vec3 rt = normalize(cross(vec3(0.0, 1.0, 0.0), fw));
    vec3 up = cross(fw, rt);
    vec3 rd = normalize(uv.x * rt + uv.y * up + 1.3 * fw);
    RaymarchHit h = raymarch(sdScene, ro, rd, 128, 40.0);
    vec3 col = vec3(0.85, 0.9, 1.0);
    if (h.hit) {
        vec3 albedo = sdBall(h.pos) < sdFloor(h.pos) ? vec3(0.8, 0.25, 0.25) : vec3(0.45, 0.6, 0.4);
        col = albedo * (0.35 + 0.65 * max(dot(h.normal, normalize(vec3(-0.4, 0.8, -0.5))), 0.0));
    }
    fragColor = vec4(col, 1.0);
}
"""


# A shaded capsule in front of a box (written after the rule, not used
# while designing it): the capsule's lower outline against the background
# runs beside the box's edge, so a missing ray there passes closest to the
# box, not to the capsule its neighbour hits.
CAPSULE_OVER_BOX = """
param vec3  cap_center = vec3(-0.1, 0.05, 3.2) in [-2.0, 6.0];
param float cap_radius = 0.28 in [0.05, 1.0];
param float cap_half   = 0.55 in [0.05, 1.5];
param vec3  box_center = vec3(0.25, -0.1, 4.6) in [-2.0, 6.0];
param vec3  box_half   = vec3(0.7, 0.55, 0.4) in [0.1, 1.5];

float sdCapsule(vec3 p) {
    vec3 a = cap_center - vec3(cap_half, 0.0, 0.0);
    vec3 pa = p - a;
    float h = clamp(pa.x / (2.0 * cap_half), 0.0, 1.0);
    return length(pa - vec3(2.0 * cap_half * h, 0.0, 0.0)) - cap_radius;
}
float sdBox(vec3 p) {
    vec3 q = abs(p - box_center) - box_half;
    return length(max(q, 0.0)) + min(max(q.x, max(q.y, q.z)), 0.0);
}
float sdScene(vec3 p) { return min(sdCapsule(p), sdBox(p)); }

void mainImage(out vec4 fragColor, in vec2 fragCoord) {
    vec2 uv = (fragCoord - 0.5 * iResolution.xy) / iResolution.y;
    vec3 rd = normalize(vec3(uv, 1.2));
    RaymarchHit h = raymarch(sdScene, vec3(0.0), rd, 96);
    vec3 col = vec3(0.9, 0.92, 0.95);
    if (h.hit) {
        vec3 albedo = sdCapsule(h.pos) < sdBox(h.pos) ? vec3(0.9, 0.55, 0.2) : vec3(0.25, 0.35, 0.7);
        float diffuse = max(dot(h.normal, normalize(vec3(0.3, 0.5, -1.0))), 0.0);
        col = albedo * (0.3 + 0.7 * diffuse);
    }
    fragColor = vec4(col, 1.0);
}
"""


# A flat-coloured box seen face on, alone against the background: its
# outline is straight edges along the pixel grid, and each edge is a crease
# of the box's SDF (g is kinked across it).
FLAT_BOX = """
param vec3 box_center = vec3(0.25, -0.1, 4.6) in [-2.0, 6.0];
param vec3 box_half   = vec3(0.7, 0.55, 0.4) in [0.1, 1.5];

float sdBox(vec3 p) {
    vec3 q = abs(p - box_center) - box_half;
    return length(max(q, 0.0)) + min(max(q.x, max(q.y, q.z)), 0.0);
}

void mainImage(out vec4 fragColor, in vec2 fragCoord) {
    vec2 uv = (fragCoord - 0.5 * iResolution.xy) / iResolution.y;
    vec3 rd = normalize(vec3(uv, 1.2));
    RaymarchHit h = raymarch(sdBox, vec3(0.0), rd, 96);
    fragColor = vec4(h.hit ? vec3(0.25, 0.35, 0.7) : vec3(0.9, 0.92, 0.95), 1.0);
}
"""

# A shaded tall box seen from off its axis (one side face visible), another
# light and camera: written after the silhouette's first-order Δg and the
# missing pixel's plain dg/dθ, not used while designing them.
TALL_BOX = """
param vec3 c  = vec3(-0.35, 0.15, 5.5) in [-2.0, 8.0];
param vec3 hb = vec3(0.4, 0.9, 0.5) in [0.1, 1.5];
float sdB(vec3 p) { vec3 q = abs(p - c) - hb; return length(max(q, 0.0)) + min(max(q.x, max(q.y, q.z)), 0.0); }
void mainImage(out vec4 fragColor, in vec2 fragCoord) {
    vec2 uv = (fragCoord - 0.5 * iResolution.xy) / iResolution.y;
    vec3 rd = normalize(vec3(uv, 1.5));
    RaymarchHit h = raymarch(sdB, vec3(0.1, -0.2, 0.0), rd, 96);
    vec3 col = vec3(0.1, 0.1, 0.15);
    if (h.hit) col = vec3(0.9, 0.8, 0.3) * (0.5 + 0.5 * max(dot(h.normal, normalize(vec3(-0.5, 0.4, -1.0))), 0.0));
    fragColor = vec4(col, 1.0);
}
"""


# A shaded torus, tilted, lit from the upper left with a specular term,
# against a graded background, from an off-axis camera (written after the
# silhouette's virtual hit, ``adelta.transform.limb``, not used while
# designing it): its outline is a smooth limb all round, the inner rim's
# partly over the torus's far side.
SHADED_TORUS = """
param vec3  torus_center = vec3(0.1, -0.05, 4.0) in [-2.0, 6.0];
param float torus_major = 0.75 in [0.2, 1.5];
param float torus_minor = 0.22 in [0.05, 0.6];

float sdTorus(vec3 p) {
    vec3 q = p - torus_center;
    vec3 r = vec3(q.x, 0.8253356 * q.y - 0.5646425 * q.z, 0.5646425 * q.y + 0.8253356 * q.z);
    vec2 t = vec2(length(r.xz) - torus_major, r.y);
    return length(t) - torus_minor;
}

void mainImage(out vec4 fragColor, in vec2 fragCoord) {
    vec2 uv = (fragCoord - 0.5 * iResolution.xy) / iResolution.y;
    vec3 ro = vec3(0.3, 0.4, 0.0);
    vec3 rd = normalize(vec3(uv.x - 0.07, uv.y - 0.1, 1.4));
    RaymarchHit h = raymarch(sdTorus, ro, rd, 128);
    vec3 col = vec3(0.12, 0.1, 0.2) + 0.1 * uv.y;
    if (h.hit) {
        vec3 l = normalize(vec3(-0.6, 0.7, -0.4));
        float diff = max(dot(h.normal, l), 0.0);
        vec3 hv = normalize(l - rd);
        float spec = pow(max(dot(h.normal, hv), 0.0), 8.0);
        col = vec3(0.3, 0.75, 0.5) * (0.2 + 0.8 * diff) + 0.3 * spec;
    }
    fragColor = vec4(col, 1.0);
}
"""

# A small shaded ball wholly in front of a larger one, another camera and
# light (written after the occluding contour's virtual hit, not used while
# designing it): the front ball's whole outline is an occluding contour
# whose front side is a shaded limb.
BALL_OVER_BALL = """
param vec3  front_center = vec3(-0.2, 0.1, 3.0) in [-2.0, 6.0];
param float front_radius = 0.35 in [0.05, 1.5];
param vec3  back_center = vec3(0.25, -0.15, 5.0) in [-2.0, 8.0];
param float back_radius = 0.9 in [0.05, 2.0];

float sdFront(vec3 p) { return length(p - front_center) - front_radius; }
float sdBack(vec3 p) { return length(p - back_center) - back_radius; }
float sdScene(vec3 p) { return min(sdFront(p), sdBack(p)); }

void mainImage(out vec4 fragColor, in vec2 fragCoord) {
    vec2 uv = (fragCoord - 0.5 * iResolution.xy) / iResolution.y;
    vec3 ro = vec3(-0.1, 0.2, -0.3);
    vec3 rd = normalize(vec3(uv.x + 0.05, uv.y - 0.04, 1.1));
    RaymarchHit h = raymarch(sdScene, ro, rd, 128);
    vec3 col = vec3(0.95, 0.9, 0.8);
    if (h.hit) {
        vec3 albedo = sdFront(h.pos) < sdBack(h.pos) ? vec3(0.85, 0.8, 0.25) : vec3(0.3, 0.45, 0.8);
        float d = max(dot(h.normal, normalize(vec3(0.7, 0.3, -0.6))), 0.0);
        col = albedo * (0.25 + 0.75 * d);
    }
    fragColor = vec4(col, 1.0);
}
"""

# The capsule of CAPSULE_OVER_BOX alone (the box moved far behind, out of
# the picture): its whole outline is a shaded limb against the background.
SHADED_CAPSULE = CAPSULE_OVER_BOX.replace("vec3(0.25, -0.1, 4.6)", "vec3(0.25, -0.1, 40.6)")


def _reference(s, comp, backend="numpy"):
    """The supersampled render's derivative, 4x4 sub-samples on a 16-point
    lattice of offsets (64 sample positions per pixel along each axis; a
    plain 6x6 render's difference is quantised at edges along the pixel
    grid: ``test_reference_is_not_quantised_at_edges_along_the_pixel_grid``)."""
    return supersampled_difference(s, comp, S, k=4, h=1e-2, backend=backend, jitter=16)


def _against_supersampled(source, comp, backend="numpy"):
    s = Shader.from_source(source, "occlusion.adsl")
    g = s.grad(S, comp, backend=backend).astype(np.float64)
    fd = _reference(s, comp, backend)
    return g, fd, np.corrcoef(box3(fd).ravel(), box3(g).ravel())[0, 1]


def test_reference_is_not_quantised_at_edges_along_the_pixel_grid():
    """A box's straight edges moving 0.2 px cross whole columns of a 6x6
    render's sub-samples at once: its difference was 1.38x the converged
    one (k=16, h=0.05, edges moving a pixel); the lattice's is within 5%
    (measured 1.00x)."""
    s = Shader.from_source(FLAT_BOX, "box.adsl")
    fine = supersampled_difference(s, "box_half.x", S, k=16, h=5e-2, backend="numpy").sum()
    assert abs(_reference(s, "box_half.x").sum() - fine) <= 0.05 * abs(fine), fine


def test_box_edge_against_the_background_takes_the_whole_edge_motion():
    """The missing pixel's dg/dθ is the plain derivative of the SDF at its
    closest approach, not the forward g's under the kernel's rules (whose
    composition rule paired max(q, 0) with the hitting neighbour's, taking
    half the motion), and Δg is first order from the missing side
    (measured 0.98x, corr 0.91; before 0.85x, corr 0.87)."""
    g, fd, corr = _against_supersampled(FLAT_BOX, "box_half.x")
    assert abs(g.sum() - fd.sum()) <= 0.1 * abs(fd.sum()), (g.sum(), fd.sum())
    assert corr > 0.9, corr


def test_shaded_box_off_axis_silhouette_written_after_the_rule():
    """Held out: measured 0.94x, corr 0.95 (before 1.57x, corr 0.80)."""
    g, fd, corr = _against_supersampled(TALL_BOX, "hb.x")
    assert abs(g.sum() - fd.sum()) <= 0.1 * abs(fd.sum()), (g.sum(), fd.sum())
    assert corr > 0.9, corr


def test_occluding_contour_of_a_sphere_over_a_box_gets_its_silhouette_gradient():
    """The sphere's outline over the box is its silhouette: the radius's
    total matches the supersampled render's derivative (measured 0.97x,
    corr 0.98; before the rule 0.10x: the contour had no gradient)."""
    g, fd, corr = _against_supersampled(SPHERE_OVER_BOX, "sphere_radius")
    assert abs(g.sum() - fd.sum()) <= 0.1 * abs(fd.sum()), (g.sum(), fd.sum())
    assert corr > 0.9, corr


def test_front_box_position_over_a_back_box_overlapping_in_depth():
    """Moving the front box sideways moves its occluding contour over the
    back box (before the rule 1.50x, the back box's face choice and
    difference quotients firing across the depth jump).  Measured 0.95x,
    corr 0.90 against the lattice reference."""
    g, fd, _ = _against_supersampled(TWO_BOXES, "front_center.x")
    assert abs(g.sum() - fd.sum()) <= 0.1 * abs(fd.sum()), (g.sum(), fd.sum())


def test_untaken_min_branch_of_the_normal_does_not_take_the_axis_choice():
    """At the front box's hit points the normal's computation evaluates the
    back box's branch of the min() too; the sign of its local y flips
    between two rows there with a factor of 0 on both rays.  Counted as a
    flip (the factor, read at the neighbour, was taken for continuous by
    the liveness pass), it took those pixels' axis choice from the front
    box's edge: front_half.x 0.69x, corr 0.81; measured now 0.91x, 0.90."""
    g, fd, corr = _against_supersampled(TWO_BOXES, "front_half.x")
    assert abs(g.sum() - fd.sum()) <= 0.1 * abs(fd.sum()), (g.sum(), fd.sum())
    assert corr > 0.85, corr


def test_shaded_limb_takes_the_jump_at_the_outline_not_at_the_pixel_centre():
    """Near a curved object's limb the shading changes fast (the normal
    turns like the square root of the distance to the limb): the jump's
    inside value is the outputs at a virtual hit of the missing ray just
    inside the outline (``adelta.transform.limb``), not the hitting
    pixel's.  The capsule alone, diffusely shaded: measured 0.93x, corr
    0.89 (before 0.85x, corr 0.88; with a flat colour 1.00x: what is left
    is the shading's own derivative, singular at the limb, sampled at the
    pixel centres)."""
    g, fd, corr = _against_supersampled(SHADED_CAPSULE, "cap_radius")
    assert 0.9 * fd.sum() >= g.sum() >= 1.1 * fd.sum(), (g.sum(), fd.sum())   # both negative
    assert corr > 0.85, corr


def test_shaded_torus_silhouette_written_after_the_virtual_hit():
    """Held out: a specular torus from an off-axis camera.  Measured:
    minor radius 1.02x, corr 0.96; major radius 1.05x, corr 0.99 (before
    the virtual hit 1.19x and 1.15x: the pixel-centre colours over-counted
    the jump to the dark background)."""
    g, fd, corr = _against_supersampled(SHADED_TORUS, "torus_minor")
    assert abs(g.sum() - fd.sum()) <= 0.1 * abs(fd.sum()), (g.sum(), fd.sum())
    assert corr > 0.9, corr
    g, fd, corr = _against_supersampled(SHADED_TORUS, "torus_major")
    assert abs(g.sum() - fd.sum()) <= 0.1 * abs(fd.sum()), (g.sum(), fd.sum())
    assert corr > 0.9, corr


def test_occluding_contour_takes_the_front_limbs_shading_written_after_the_rule():
    """Held out: the jump across an occluding contour has its front side's
    value at a virtual hit of the back ray just inside the front part's
    outline (``adelta.transform.limb``).  Measured: the front radius 0.99x,
    corr 0.97 (before 0.74x, corr 0.97, with the front pixel's centre colour);
    its height 1.04x, corr 0.97 (before 1.02x)."""
    g, fd, corr = _against_supersampled(BALL_OVER_BALL, "front_radius")
    assert 0.9 * fd.sum() >= g.sum() >= 1.1 * fd.sum(), (g.sum(), fd.sum())   # both negative
    assert corr > 0.9, corr
    g, fd, corr = _against_supersampled(BALL_OVER_BALL, "front_center.y")
    assert 0.9 * fd.sum() >= g.sum() >= 1.1 * fd.sum(), (g.sum(), fd.sum())
    assert corr > 0.9, corr


def test_opencl_kernels_sample_the_occluding_contour_as_numpy_does():
    s = Shader.from_source(SPHERE_OVER_BOX, "occlusion.adsl")
    a = s.grad(S, "sphere_radius", backend="numpy").astype(np.float64)
    b = s.grad(S, "sphere_radius", backend="opencl").astype(np.float64)
    assert abs(a.sum() - b.sum()) <= 0.02 * abs(a.sum()), (a.sum(), b.sum())
    assert np.corrcoef(a.ravel(), b.ravel())[0, 1] > 0.99


def test_crease_of_a_sphere_sunk_in_a_floor_is_one_discontinuity():
    """The floor's height moves only the crease where the sphere meets the
    floor (the floor's shading is constant).  Two flips of functions of the
    one hit point cross it between the same two rays, the normal's mask
    and the material test: counted once, the kernel stays valid (measured
    1.16x, corr 0.93; before, counted twice, every kernel there was
    discarded: 0.0x)."""
    g, fd, corr = _against_supersampled(SPHERE_IN_FLOOR, "floor_height")
    assert 0.8 * fd.sum() <= g.sum() <= 1.25 * fd.sum(), (g.sum(), fd.sum())
    assert corr > 0.85, corr


def test_silhouette_beside_another_part_takes_the_hit_parts_motion():
    """Where a missing ray's own closest approach is to another part of
    the scene (the box) than the one its neighbour hits (the capsule), the
    silhouette's Δg and dg/dθ are taken near the hitting ray's depth, not
    at the box, where both rays pass outside at almost the same distance
    (before: one pixel of -3000 against at most 46 in the supersampled
    derivative; total 8.5x, corr -0.17; then 0.37x, corr 0.82 against the
    lattice reference, the box's edges against the background taking half
    their motion; now 0.81x, corr 0.91)."""
    g, fd, corr = _against_supersampled(CAPSULE_OVER_BOX, "box_center.x")
    assert np.abs(g).max() < 2.0 * np.abs(fd).max(), (np.abs(g).max(), np.abs(fd).max())
    assert 0.7 * fd.sum() >= g.sum() >= 1.3 * fd.sum(), (g.sum(), fd.sum())   # both negative
    assert corr > 0.9, corr


def test_grazing_front_ray_that_never_enters_still_sees_the_occluding_contour():
    """At the sphere's outline over the floor the front ray converges at a
    grazing angle, its deepest point still (just) outside: by the loop's
    verdict it is inside, so the pair is an occluding contour (before, it
    was taken for one surface: difference quotients of the shading across
    the jump, spikes of 100, and no contour term; radius -0.02x, corr 0.31,
    centre.x 8.6x, corr 0.60; then 0.66x, corr 0.92 and 1.26x, corr 0.95;
    with the silhouette's jump at its virtual hit, ``adelta.transform.limb``,
    measured 0.86x, corr 0.94 and 2.16x, corr 0.95)."""
    g, fd, corr = _against_supersampled(SPHERE_IN_FLOOR, "ball_radius")
    assert 0.8 * fd.sum() >= g.sum() >= 1.2 * fd.sum(), (g.sum(), fd.sum())   # both negative
    assert corr > 0.9, corr
    # The total is a cancellation (25 of |g| 600 against the reference's
    # 11.4): each half of the ball (its lit left limb, its dark right one)
    # is checked instead.  Measured 0.95x and 0.79x (before the virtual
    # hit 0.65x and 0.57x, whose cancellation gave the better total).
    g, fd, corr = _against_supersampled(SPHERE_IN_FLOOR, "ball_center.x")
    for half in (np.s_[:, :35], np.s_[:, 35:]):
        assert abs(g[half].sum() - fd[half].sum()) <= 0.25 * abs(fd[half].sum()), (g[half].sum(), fd[half].sum())
    assert corr > 0.9, corr
