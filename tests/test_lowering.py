"""Lowering of every construct of spec section 1, checked by rendering tiny
images on the numpy backend against values computed by hand, plus the IR
verifier after every pass."""

import math

import numpy as np
import pytest

from adelta.api import Shader
from adelta.ir.passes import eliminate_dead_code, rebuild
from adelta.ir.verify import VerifyError, verify
from adelta.ir.program import Builder, Instr, Program
from adelta.ir.ops import Op
from adelta.transform.gradient import Wrt, add_random_variables, gradient_program

W, H = 8, 4


def shade(body, prelude="", size=(W, H), params=None):
    src = prelude + "\nvoid mainImage(out vec4 fragColor, in vec2 fragCoord) {\n" + body + "\n}\n"
    s = Shader.from_source(src, "t.adsl")
    verify(s.program)
    img = s.render(size, params, backend="numpy", fp64=True)
    return img[::-1]  # bottom row first: img[y, x] with y = fragCoord.y - 0.5


def coords(size=(W, H)):
    x, y = np.meshgrid(np.arange(size[0]) + 0.5, np.arange(size[1]) + 0.5)
    return x, y


def test_constant_colour_and_uniforms():
    img = shade("fragColor = vec4(iResolution.x / 10.0, iResolution.y / 10.0, iTime + 0.25, 1.0);")
    np.testing.assert_allclose(img[0, 0], [0.8, 0.4, 0.25])


def test_ternary_and_if_else_are_selects():
    img = shade("""
    float v;
    if (fragCoord.x < 3.0) v = 0.1; else if (fragCoord.x < 5.0) v = 0.2; else v = 0.3;
    float w = fragCoord.y > 2.0 ? 1.0 : 0.0;
    fragColor = vec4(v, w, 0.0, 1.0);""")
    x, y = coords()
    np.testing.assert_allclose(img[..., 0], np.where(x < 3, 0.1, np.where(x < 5, 0.2, 0.3)))
    np.testing.assert_allclose(img[..., 1], (y > 2).astype(float))


def test_functions_out_inout_overloads_early_return():
    prelude = """
    float f(float x) { if (x < 2.0) return 1.0; return 2.0; }
    float f(vec2 p) { return p.x + p.y; }
    void g(in float a, out float b, inout float c) { b = a * 2.0; c += 1.0; }
    """
    img = shade("""
    float b; float c = 0.5;
    g(fragCoord.x, b, c);
    fragColor = vec4(f(fragCoord.x), f(vec2(1.0, 2.0)), b, c);""", prelude)
    x, y = coords()
    np.testing.assert_allclose(img[..., 0], np.where(x < 2, 1.0, 2.0))
    np.testing.assert_allclose(img[..., 1], 3.0)
    np.testing.assert_allclose(img[..., 2], 2 * x)


def test_loops_break_continue_while_do():
    img = shade("""
    float s = 0.0;
    for (int i = 0; i < 10; i++) {
        if (i == 2) continue;
        if (float(i) > fragCoord.x) break;
        s += float(i);
    }
    float t = 0.0; int k = 0;
    while (k < 4) { t += 0.5; k++; }
    float u = 0.0;
    do { u += 1.0; } while (u < 3.0);
    float acc = 0.0;
    for (float q = 0.; q < 1.; q += .25) acc += q;
    fragColor = vec4(s, t, u + acc, 1.0);""")
    x, _ = coords()
    want = np.zeros_like(x)
    for px in range(W):
        s = 0
        for i in range(10):
            if i == 2:
                continue
            if i > px + 0.5:
                break
            s += i
        want[:, px] = s
    np.testing.assert_allclose(img[..., 0], want)
    np.testing.assert_allclose(img[0, 0, 1:], [2.0, 4.5])


def test_dynamic_loop_exit_like_ray_marching():
    img = shade("""
    float t = 0.0; int steps = 0;
    for (int i = 0; i < 64; i++) {
        float d = 5.0 - fragCoord.x - t;
        if (d < 0.01) break;
        t += d * 0.5; steps++;
    }
    fragColor = vec4(t, float(steps), 0.0, 1.0);""")
    x, _ = coords()
    for px in range(W):
        t, steps = 0.0, 0
        for _ in range(64):
            d = 5.0 - (px + 0.5) - t
            if d < 0.01:
                break
            t += d * 0.5
            steps += 1
        np.testing.assert_allclose(img[0, px, :2], [t, steps])


def test_structs_arrays_dynamic_index_swizzle_writes():
    prelude = "struct Ray { vec3 o; vec3 d; };\nRay mk(float a) { return Ray(vec3(a), vec3(0.0, 1.0, 2.0)); }\n"
    img = shade("""
    Ray r = mk(0.25);
    float a[4] = float[4](0.1, 0.2, 0.3, 0.4);
    int i = int(fragCoord.x) % 4;
    a[1] = 0.7;
    vec4 c = vec4(0.0);
    c.zx = vec2(r.o.x, a[i]);
    c.y += r.d.z;
    c.w = vec3(1.0, 2.0, 3.0).bgr.x;
    fragColor = vec4(c.x, c.y + c.w, c.z, 1.0);""", prelude)
    x, _ = coords()
    arr = np.array([0.1, 0.7, 0.3, 0.4])
    np.testing.assert_allclose(img[..., 0], arr[(x.astype(int)) % 4])
    np.testing.assert_allclose(img[0, 0, 1:], [5.0, 0.25])


def test_matrices():
    img = shade("""
    float a = 0.5;
    mat2 m = mat2(cos(a), sin(a), -sin(a), cos(a));
    vec2 p = m * vec2(1.0, 0.0);
    vec2 q = vec2(1.0, 0.0) * m;
    mat3 k = mat3(1, 0, 0, 0, 2, 0, 0, 0, 4);
    mat2 n = mat2(vec4(1.0, 2.0, 3.0, 4.0));
    p *= mat2(1.0);
    fragColor = vec4(p.y, q.y, determinant(k) + (inverse(n) * n)[1][1], 1.0);""")
    np.testing.assert_allclose(img[0, 0], [math.sin(0.5), -math.sin(0.5), 9.0], atol=1e-6)


def test_macros_and_int_ops_and_incdec():
    prelude = "#define SQ(x) ((x)*(x))\n#define N 3\n#if HW_PERFORMANCE == 1\n#define Q 2.0\n#else\n#define Q 5.0\n#endif\n"
    img = shade("""
    int i = 7; int j = i++ + ++i; // 7 + 9
    int m = j % N; int d = -7 / 2;
    fragColor = vec4(SQ(Q), float(j), float(m) * 10.0 + float(d), 1.0);""", prelude)
    np.testing.assert_allclose(img[0, 0], [4.0, 16.0, 7.0])


def test_builtins_match_numpy():
    img = shade("""
    float x = fragCoord.x / 8.0;
    fragColor = vec4(smoothstep(0.2, 0.8, x), mix(1.0, 3.0, x) + step(0.5, x),
                     fract(x * 3.0) + mod(x * 5.0, 2.0) + 10.0 * (atan(x - 0.3, 0.5) + pow(x, 1.5)), 1.0);""")
    x = (np.arange(W) + 0.5) / 8.0
    t = np.clip((x - 0.2) / 0.6, 0, 1)
    np.testing.assert_allclose(img[0, :, 0], t * t * (3 - 2 * t))
    np.testing.assert_allclose(img[0, :, 1], 1 + 2 * x + (x >= 0.5))
    np.testing.assert_allclose(img[0, :, 2], (x * 3) % 1 + (x * 5) % 2
                               + 10 * (np.arctan2(x - 0.3, 0.5) + x ** 1.5), atol=1e-5)


def test_global_mutable_and_const_and_params():
    prelude = "param float k = 0.5 in [0.0, 1.0];\nconst float TWO = 2.0;\nfloat counter = 1.0;\nvoid bump() { counter += TWO; }\n"
    img = shade("bump(); bump(); fragColor = vec4(counter, k * TWO, 0.0, 1.0);", prelude, params={"k": 0.25})
    np.testing.assert_allclose(img[0, 0, :2], [5.0, 0.5])


def test_reading_out_parameter_before_writing_and_other_names():
    src = "void mainImage(out vec4 O, vec2 U) { O += vec4(U.x, 0.0, 0.0, 1.0); }"
    s = Shader.from_source(src, "t.adsl")
    img = s.render((4, 1), backend="numpy")
    np.testing.assert_allclose(img[0, :, 0], np.arange(4) + 0.5)


def test_plain_shadertoy_file_is_accepted():
    s = Shader.load("corpus/shadertoy_plain.glsl")
    img = s.render((32, 16), backend="numpy")
    assert np.all(np.isfinite(img))


def _passes(program):
    yield "lowered", program, "forward"
    dce = eliminate_dead_code(program)
    yield "dce", dce, "forward"
    yield "rebuild", rebuild(program), "forward"
    rv = add_random_variables(program, list(range(program.meta.get("param_count", 0))))
    yield "random-vars", rv, "forward"
    wrt = [Wrt(Op.PARAM, i) for i in range(program.meta.get("param_count", 0))]
    yield "grad-ad", gradient_program(program, wrt, "ad"), "gradient"
    yield "grad-adelta", gradient_program(rv, wrt, "adelta"), "gradient"


@pytest.mark.parametrize("path", ["corpus/disk.adsl", "corpus/ring.adsl", "corpus/rect.adsl",
                                  "corpus/star.adsl", "corpus/olympic_rings.adsl",
                                  "corpus/shadertoy_plain.glsl"])
def test_verifier_after_every_pass(path):
    s = Shader.load(path)
    for name, program, stage in _passes(s.program):
        verify(program, stage=stage)


def _bad(instrs, outputs=(("r", 0),)):
    p = Program(instrs, [None] * len(instrs), list(outputs))
    return p


@pytest.mark.parametrize("program,message", [
    (_bad([Instr(Op.ADD, (1, 0), "f")]), "before it is defined"),
    (_bad([Instr(Op.CONST, (), "f", ("f", "1.0")), Instr(Op.SIN, (0, 0), "f")]), "takes 1 operands"),
    (_bad([Instr(Op.CONST, (), "b", True), Instr(Op.SIN, (0,), "f")]), "does not take operands"),
    (_bad([Instr(Op.CONST, (), "f", ("f", "1.0")), Instr(Op.LT, (0, 0), "f")]), "gives b"),
    (_bad([Instr(Op.CONST, (), "f", None)]), "const without a value"),
    (_bad([Instr(Op.CONST, (), "f", ("f", "1.0"))], outputs=(("r", 5),)), "does not exist"),
    (_bad([Instr(Op.CONST, (), "f", ("f", "1.0")), Instr(Op.NB, (0,), "f", 0)]), "nb outside"),
    (_bad([Instr(Op.SEED, (), "f", "r")]), "seed in a forward"),
])
def test_verifier_rejects(program, message):
    program.spans = [None] * len(program.instrs)
    with pytest.raises(VerifyError, match=message):
        verify(program)


def test_builder_folds_and_shares():
    b = Builder()
    x = b.leaf(Op.COORD, 0)
    assert b.add(x, b.f(0.0)) == x
    assert b.mul(b.f(2.0), b.f(3.0)) == b.f(6.0)
    assert b.op(Op.SIN, x) == b.op(Op.SIN, x)
    assert b.select(b.b(True), x, b.f(1.0)) == x


def test_builder_absorbs_repeated_boolean_operands():
    b = Builder()
    x, y = b.leaf(Op.COORD, 0), b.leaf(Op.COORD, 1)
    p, q, r = (b.op(Op.LT, x, b.f(c)) for c in (1.0, 2.0, 3.0))
    chain = b.or_(p, b.or_(q, r))
    assert b.or_(r, chain) == chain           # r | (p | (q | r))
    assert b.or_(chain, q) == chain
    assert b.and_(p, b.and_(q, p)) == b.and_(q, p)
    assert b.or_(p, b.and_(p, q)) == p        # absorption
    assert b.and_(p, b.or_(p, q)) == p
    assert b.or_(p, b.and_(q, r)) not in (p, b.and_(q, r))
    assert b.op(Op.LT, y, x) not in (p, q, r)


def test_counted_loop_inside_dynamic_if_and_counter_declared_outside():
    img = shade("""
    float s = 0.0; int i = 100;
    if (fragCoord.x > 4.0) {
        for (i = 0; i < 6; i++) {
            if (float(i) > fragCoord.y) break;
            s += 1.0;
        }
    }
    fragColor = vec4(s, float(i), 0.0, 1.0);""")
    x, y = coords()
    for py in range(H):
        for px in range(W):
            s, i = 0.0, 100
            if px + 0.5 > 4.0:
                i = 0
                while i < 6:
                    if i > py + 0.5:
                        break
                    s += 1
                    i += 1
            np.testing.assert_allclose(img[py, px, :2], [s, i])
