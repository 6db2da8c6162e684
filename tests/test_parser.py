"""Tests of the .adsl front end: preprocessor, grammar, AST, spans, errors,
file handling and the pretty printer's round trip."""

from __future__ import annotations

import time

import lark
import pytest
from hypothesis import given, settings, strategies as st

from adelta.diagnostics import AdeltaError, FileError
from adelta.parser import GRAMMAR_PATH, ast, parse, parse_file
from adelta.parser.builder import AstBuilder
from adelta.parser.lexer import AdslLexer
from adelta.parser.preprocess import Preprocessor, preprocess
from adelta.parser.printer import ast_equal, to_source
from adelta.diagnostics import SourceFile

# A Shadertoy-style shader using most of what real shaders do.
BIG_SHADER = r"""
// big.adsl: a ray-marched scene with a 2D overlay.
// Ünïcödé and	tabs in comments are fine.
#define PI 3.14159265
#define TAU (2.0 * PI)
#define SAT(x) clamp(x, 0.0, 1.0)
#define ROT(a) mat2(cos(a), -sin(a), sin(a), cos(a))
#define SQ(x) ((x) * (x))
#if HW_PERFORMANCE == 0
#define STEPS 48
#else
#define STEPS 96
#endif
#ifdef GL_ES
precision highp float;
#endif
#ifndef AA
#define AA 1
#endif

param vec3  sun_dir = vec3(0.6, 0.7, -0.4) in [-1.0, 1.0];
param float fog     = 0.05 in [0.0, 0.3];
param vec3  tint    = vec3(1.0, 0.9, 0.8);
param float radii[4] = float[4](0.3, 0.5, 0.7, 0.9) in [0.05, 1.0];
@animate(iTime)
param vec2  offset  = vec2(0.0, -0.25) in [-1.0, 1.0];

const float EPS = 1e-3;
const int   NUM_LIGHTS = 3;
const vec3  UP = vec3(0, 1, 0);
float g_glow = 0.;
int g_steps;

struct Ray {
    vec3 origin;
    vec3 dir;
};

struct Hit {
    float t, id;
    vec3 normal;
    float weights[3];
};

struct Light { vec3 pos; vec3 color; float power; };

float hash(float n) { return fract(sin(n) * 43758.5453123); }
float hash(vec2 p) { return fract(sin(dot(p, vec2(127.1, 311.7))) * 43758.5453); }
vec2 hash2(vec2 p) {
    p = vec2(dot(p, vec2(127.1, 311.7)), dot(p, vec2(269.5, 183.3)));
    return -1.0 + 2.0 * fract(sin(p) * 43758.5453123);
}

float noise(in vec2 p) {
    vec2 i = floor(p), f = fract(p);
    vec2 u = f * f * (3. - 2. * f);
    return mix(mix(hash(i + vec2(0, 0)), hash(i + vec2(1, 0)), u.x),
               mix(hash(i + vec2(0, 1)), hash(i + vec2(1, 1)), u.x), u.y);
}

float fbm(vec2 p) {
    float v = 0., a = .5;
    mat2 m = mat2(1.6, 1.2, -1.2, 1.6);
    for (int i = 0; i < 5; ++i) {
        v += a * noise(p);
        p = m * p;
        a *= 0.5;
    }
    return v;
}

Ray makeRay(vec3 o, vec3 d) { return Ray(o, normalize(d)); }
vec3 at(Ray r, float t) { return r.origin + t * r.dir; }
float len(Ray r) { return length(r.dir); }
float len(vec3 v) { return length(v); }

float sdSphere(vec3 p, float r) { return length(p) - r; }
float sdBox(vec3 p, vec3 b) {
    vec3 q = abs(p) - b;
    return length(max(q, 0.0)) + min(max(q.x, max(q.y, q.z)), 0.0);
}
float sdTorus(vec3 p, vec2 t) {
    vec2 q = vec2(length(p.xz) - t.x, p.y);
    return length(q) - t.y;
}
float smin(float a, float b, float k) {
    float h = SAT(0.5 + 0.5 * (b - a) / k);
    return mix(b, a, h) - k * h * (1.0 - h);
}

vec2 map(vec3 p) {
    vec2 res = vec2(p.y + 1.0, 0.0);
    vec3 q = p;
    q.xz *= ROT(iTime * 0.3);
    q.xy = ROT(0.25 * PI) * q.xy;
    float d = sdBox(q, vec3(0.4));
    for (int k = 0; k < 4; k++) {
        float s = sdSphere(p - vec3(float(k) - 1.5, 0.2, 0.0), radii[k]);
        d = smin(d, s, 0.2);
        if (s < 0.0) continue;
    }
    d = min(d, sdTorus(p - vec3(0, -.5, 0), vec2(1., .1)));
    res = d < res.x ? vec2(d, 1.0) : res;
    g_glow += 0.01 / (0.01 + d * d);
    return res;
}

vec3 calcNormal(vec3 p) {
    const vec2 e = vec2(EPS, 0);
    return normalize(vec3(map(p + e.xyy).x - map(p - e.xyy).x,
                          map(p + e.yxy).x - map(p - e.yxy).x,
                          map(p + e.yyx).x - map(p - e.yyx).x));
}

float shadow(vec3 ro, vec3 rd, float tmin, float tmax) {
    float res = 1.0;
    float t = tmin;
    for (int i = 0; i < 32; i++) {
        float h = map(ro + rd * t).x;
        res = min(res, 8.0 * h / t);
        t += clamp(h, 0.02, 0.2);
        if (res < 0.001 || t > tmax) break;
    }
    return SAT(res);
}

Hit march(Ray ray) {
    Hit hit;
    hit.t = 0.0;
    hit.id = -1.0;
    hit.weights[0] = 1.0;
    int i = 0;
    @raymarch
    while (i++ < STEPS) {
        vec2 h = map(at(ray, hit.t));
        if (abs(h.x) < EPS * hit.t) { hit.id = h.y; break; }
        hit.t += h.x;
        if (hit.t > 20.0) { hit.id = -1.0; break; }
    }
    g_steps = i;
    if (hit.id >= 0.0) hit.normal = calcNormal(at(ray, hit.t));
    return hit;
}

vec3 lighting(Hit hit, Ray ray, Light lights[NUM_LIGHTS]) {
    vec3 p = at(ray, hit.t);
    vec3 col = vec3(0.0);
    for (int i = 0; i < NUM_LIGHTS; i++) {
        vec3 l = normalize(lights[i].pos - p);
        float dif = SAT(dot(hit.normal, l));
        float spe = pow(SAT(dot(reflect(ray.dir, hit.normal), l)), 32.0);
        dif *= shadow(p, l, 0.02, 5.0);
        col += lights[i].color * lights[i].power * (dif + spe);
    }
    return col;
}

vec3 sky(vec3 rd) {
    float s = SAT(dot(rd, normalize(sun_dir)));
    vec3 c = mix(vec3(0.3, 0.5, 0.9), vec3(0.9), pow(1.0 - max(rd.y, 0.0), 4.0));
    return c + vec3(1.0, 0.8, 0.5) * pow(s, 64.0);
}

vec3 overlay(vec2 uv, vec3 col) {
    float a = atan(uv.y, uv.x);
    float r = length(uv);
    float rings = 0.0;
    for (float i = 0.; i < 1.; i += .02) {
        rings += smoothstep(0.01, 0.0, abs(r - i)) * 0.1;
    }
    float k = 0.;
    for (; k < 1.;) k += 0.25;
    int n = 0, m = 7;
    do {
        n += 2;
    } while (n < 10 && m-- > 0);
    float seg = mod(a + PI, TAU / 6.0);
    vec2 cell = floor(uv * 8.0);
    bool checker = mod(cell.x + cell.y, 2.0) < 1.0;
    col = checker ? col * 0.9 : col;
    col += vec3(rings) * step(0.5, seg) * float(n % 3 == 1);
    col.rg += 0.05 * hash2(uv).xy, col.b -= 0.01;
    col = !checker && r > 0.9 ? col.bgr : col;
    return col;
}

vec3 palette(float t, vec3 a, vec3 b, vec3 c, vec3 d) {
    return a + b * cos(TAU * (c * t + d));
}

vec3 hsv2rgb(vec3 c) {
    vec3 rgb = clamp(abs(mod(c.x * 6.0 + vec3(0.0, 4.0, 2.0), 6.0) - 3.0) - 1.0, 0.0, 1.0);
    return c.z * mix(vec3(1.0), rgb, c.y);
}

float sdSegment(in vec2 p, in vec2 a, in vec2 b) {
    vec2 pa = p - a, ba = b - a;
    float h = clamp(dot(pa, ba) / dot(ba, ba), 0.0, 1.0);
    return length(pa - ba * h);
}

void accumulate(inout vec3 acc, inout float weight, const in vec3 c, float w) {
    acc += c * w;
    weight += w;
}

int countBits(int v) {
    int n = 0;
    while (v != 0) {
        if ((v & 1) == 0) { v >>= 1; continue; }
        n++;
        v = v >> 1;
    }
    return n;
}

uint mixBits(uint x) {
    x ^= x >> 16u;
    x *= 0x7feb352du;
    x ^= x >> 15u;
    return x;
}

vec3 grid(vec2 p) {
    const float widths[3] = float[3](0.01, 0.02, 0.04);
    vec3 acc = vec3(0.0);
    float weight = 0.0;
    ivec2 cell = ivec2(floor(p));
    for (int i = 0; i < widths.length(); i++) {
        vec2 f = fract(p * float(i + 1)) - 0.5;
        float d = min(abs(f.x), abs(f.y));
        float line = 1.0 - smoothstep(0.0, widths[i], d);
        accumulate(acc, weight, hsv2rgb(vec3(float(i) / 3.0, 0.5, 1.0)), line);
    }
    float tag = float(countBits(cell.x & 0xFF) + (cell.y % 2 == 0 ? 1 : 0));
    vec3 pal = palette(tag * 0.1, vec3(0.5), vec3(0.5), vec3(1.0), vec3(0.0, 0.33, 0.67));
    return weight > 0.0 ? acc / weight * pal : pal * 0.1;
}

mat3 camera(vec3 ro, vec3 ta, float roll) {
    vec3 cw = normalize(ta - ro);
    vec3 cp = vec3(sin(roll), cos(roll), 0.0);
    vec3 cu = normalize(cross(cw, cp));
    vec3 cv = cross(cu, cw);
    return mat3(cu, cv, cw);
}

vec3 render(vec2 fragCoord) {
    vec2 uv = (2.0 * fragCoord - iResolution.xy) / iResolution.y + offset;
    vec2 mo = iMouse.z > 0.0 ? iMouse.xy / iResolution.xy - 0.5 : vec2(0.0);
    vec3 ro = vec3(4.0 * cos(0.1 * iTime + 6.0 * mo.x), 1.0 + 2.0 * mo.y, 4.0 * sin(0.1 * iTime));
    mat3 ca = camera(ro, vec3(0.0), 0.0);
    Ray ray = makeRay(ro, ca * vec3(uv, 2.5));
    Light lights[NUM_LIGHTS];
    lights[0] = Light(vec3(3, 5, -2), vec3(1.0, 0.9, 0.7), 1.0);
    lights[1] = Light(vec3(-4, 3, 1), vec3(0.3, 0.4, 0.9), 0.5);
    lights[2] = Light(vec3(0, -3, 4), tint, 0.25);
    Hit hit = march(ray);
    vec3 col = sky(ray.dir);
    if (hit.id > 0.5) {
        col = lighting(hit, ray, lights) * vec3(0.9, 0.6, 0.3);
    } else if (hit.id > -0.5) {
        col = lighting(hit, ray, lights) * (0.5 + 0.5 * fbm(at(ray, hit.t).xz));
    } else {
        col = sky(ray.dir);
    }
    col = mix(col, sky(ray.dir), 1.0 - exp(-fog * SQ(hit.t)));
    col += 0.02 * g_glow * vec3(0.4, 0.6, 1.0);
    col += 0.1 * grid(uv * 4.0) * float(mixBits(uint(iFrame)) & 1u);
    col = mix(col, vec3(1.0, 0.2, 0.1), 1.0 - smoothstep(0.0, 0.01, sdSegment(uv, vec2(-1), vec2(1))));
    return overlay(uv, col);
}

vec4 tonemap(vec3 c) {
    c = c / (1.0 + c);
    c = pow(c, vec3(1.0 / 2.2));
    mat2 m = mat2(vec4(1.0, 0.0, 0.0, 1.0));
    c.xy = m * c.xy;
    return vec4(c, 1.0);
}

void mainImage(out vec4 O, vec2 U) {
    vec3 tot = vec3(0.0);
#if AA > 1
    for (int m = 0; m < AA; m++)
    for (int n = 0; n < AA; n++) {
        vec2 o = vec2(float(m), float(n)) / float(AA) - 0.5;
        tot += render(U + o);
    }
    tot /= float(AA * AA);
#else
    tot = render(U);
#endif
    float vig = 0.5 + 0.5 * pow(16.0 * U.x * U.y * (1.0 - U.x) * (1.0 - U.y), 0.1);
    int frame = iFrame % 4;
    switch (frame) {
        case 0: vig *= 1.0; break;
        default: break;
    }
    O = tonemap(tot * vig);
    O.a = 1.;
}
"""


def _parse(src: str) -> ast.TranslationUnit:
    return parse(src, "test.adsl")


def _main_body(src: str) -> list[ast.Stmt]:
    unit = _parse("void main() {\n" + src + "\n}")
    return unit.decls[0].body.stmts


def _expr(src: str) -> ast.Expr:
    return _main_body(src + ";")[0].expr


def _error(src: str) -> AdeltaError:
    with pytest.raises(AdeltaError) as info:
        _parse(src)
    assert len(info.value.diagnostics) == 1
    return info.value


def _where(err: AdeltaError) -> tuple[int, int]:
    return err.span.line, err.span.col


# ------------------------------------------------------------------ grammar

def test_grammar_loads_in_strict_lalr_mode():
    parser = lark.Lark(GRAMMAR_PATH.read_text(), parser="lalr", strict=True, lexer=AdslLexer,
                       transformer=AstBuilder(), keep_all_tokens=True, maybe_placeholders=True)
    assert parser.options.strict


def test_node_children_table_matches_classes():
    classes = ast.node_classes()
    assert set(classes) == set(ast.NODE_CHILDREN)
    for name, cls in classes.items():
        assert set(ast.NODE_CHILDREN[name]) <= set(ast.node_fields(cls)), name


# ------------------------------------------------------------------ constructs

def test_param_declarations():
    unit = _parse("""
        param vec2  center = vec2(0.5, 0.5) in [0.0, 1.0];
        param float r[3] = float[3](0.1, 0.2, 0.3) in [-0.5, 0.5];
        param vec3  back = vec3(1.0);
        @animate param float t = 0.0 in [-1.0, 1.0];
    """)
    center, r, back, t = unit.decls
    assert isinstance(center, ast.ParamDecl) and center.name == "center"
    assert center.type.name == "vec2" and not center.type.is_array
    assert isinstance(center.init, ast.Call) and center.init.callee.name == "vec2"
    assert center.lo.value == 0.0 and center.hi.value == 1.0
    assert r.type.is_array and r.type.array_size.value == 3
    assert r.init.callee.is_array and r.init.callee.array_size.value == 3
    assert isinstance(r.lo, ast.Unary) and r.lo.op == "-" and r.lo.operand.value == 0.5
    assert back.lo is None and back.hi is None
    assert [a.name for a in t.annotations] == ["animate"]


def test_param_stays_an_identifier_outside_top_level_declarations():
    unit = _parse("float param = 1.0;\nfloat f(float param) { float x = param; return x; }")
    assert isinstance(unit.decls[0], ast.VarDecl) and unit.decls[0].declarators[0].name == "param"
    assert unit.decls[1].params[0].name == "param"


def test_globals_consts_and_unsupported_declarations():
    unit = _parse("""
        const float PI = 3.14, TAU = 6.28;
        float g;
        highp vec3 h = vec3(1);
        uniform float u;
        in vec2 uv;
        out vec4 color;
        layout(location = 0) out vec4 c2;
        uniform Block { float x; } blk;
        flat in vec3 n;
        precision mediump float;
        ;
    """)
    const, g, h, *rest = unit.decls
    assert const.const and [d.name for d in const.declarators] == ["PI", "TAU"]
    assert not g.const and g.declarators[0].init is None
    assert h.type.precision == "highp"
    assert [u.what for u in rest] == ["uniform declarations", "in declarations", "out declarations",
                                      "layout qualifiers", "uniform declarations", "in declarations"]
    assert all(isinstance(u, ast.Unsupported) for u in rest)


def test_types_and_arrays_in_both_spellings():
    unit = _parse("""
        float a[3];
        float[3] b;
        vec4 m[2] = vec4[2](vec4(0), vec4(1));
        float[] c = float[](1.0, 2.0);
        mat2x3 q; uvec2 w; bvec4 bb; ivec3 iv; mat4 m4; uint k = 3u;
    """)
    a, b, m, c = unit.decls[:4]
    assert a.declarators[0].is_array and a.declarators[0].array_size.value == 3 and not a.type.is_array
    assert b.type.is_array and b.type.array_size.value == 3
    assert m.declarators[0].init.callee.name == "vec4" and m.declarators[0].init.callee.is_array
    assert c.type.is_array and c.type.array_size is None
    assert c.declarators[0].init.callee.array_size is None
    assert [d.type.name for d in unit.decls[4:10]] == ["mat2x3", "uvec2", "bvec4", "ivec3", "mat4", "uint"]


def test_structs_declarations_and_constructors():
    unit = _parse("""
        struct S { float a; vec2 b, c; float w[2]; };
        struct T { S inner; } t0;
        S make(S s) { S t = S(1.0, vec2(0), vec2(1), float[2](0.0, 1.0)); return t; }
    """)
    s, t, t0, make = unit.decls
    assert isinstance(s, ast.StructDecl) and [f.name for f in s.fields] == ["a", "b", "c", "w"]
    assert s.fields[2].type.name == "vec2" and s.fields[3].type.is_array
    assert t.fields[0].type.name == "S"
    assert isinstance(t0, ast.VarDecl) and t0.type.name == "T" and t0.declarators[0].name == "t0"
    assert make.return_type.name == "S" and make.params[0].type.name == "S"
    decl = make.body.stmts[0]
    assert isinstance(decl, ast.VarDecl) and decl.type.name == "S"
    assert isinstance(decl.declarators[0].init, ast.Call) and decl.declarators[0].init.callee.name == "S"


def test_functions_prototypes_and_qualifiers():
    unit = _parse("""
        float f(float);
        float g(void);
        void h(in float a, out vec2 b, inout vec3 c, const in float d, highp float e, float arr[4]);
        mediump vec3 k(vec3 x) { return x; }
    """)
    f, g, h, k = unit.decls
    assert f.body is None and f.params[0].name == "" and f.params[0].type.name == "float"
    assert g.params == []
    assert [(p.qualifier, p.const) for p in h.params] == \
        [("in", False), ("out", False), ("inout", False), ("in", True), ("", False), ("", False)]
    assert h.params[4].type.precision == "highp"
    assert h.params[5].type.is_array and h.params[5].type.array_size.value == 4
    assert k.return_type.precision == "mediump" and isinstance(k.body, ast.Block)


def test_statements():
    stmts = _main_body("""
        if (a) b = 1; else if (c) b = 2; else { b = 3; }
        for (int i = 0, j = 1; i < 3; i++, j--) ;
        for (;;) break;
        for (i = 0; i < 2; ) continue;
        while (x < 1.0) x += 0.5;
        do x--; while (x > 0.0);
        return;
        discard;
        switch (n) { case 0: x = 1.0; break; default: break; }
        { ; }
        struct L { float v; };
        precision highp float;
    """)
    kinds = [type(s).__name__ for s in stmts]
    assert kinds == ["If", "For", "For", "For", "While", "DoWhile", "Return", "Discard", "Switch",
                     "Block", "StructDecl"]
    chain = stmts[0]
    assert isinstance(chain.otherwise, ast.If) and isinstance(chain.otherwise.otherwise, ast.Block)
    two_vars = stmts[1]
    assert isinstance(two_vars.init, ast.VarDecl) and len(two_vars.init.declarators) == 2
    assert isinstance(two_vars.step, ast.Comma) and len(two_vars.step.exprs) == 2
    assert isinstance(two_vars.body, ast.EmptyStmt)
    forever = stmts[2]
    assert forever.init is None and forever.cond is None and forever.step is None
    assert isinstance(forever.body, ast.Break)
    assert isinstance(stmts[3].init, ast.ExprStmt) and stmts[3].step is None
    assert isinstance(stmts[5].body, ast.ExprStmt) and isinstance(stmts[5].cond, ast.Binary)
    assert stmts[6].value is None
    assert isinstance(stmts[8].body, ast.Block)


def test_dangling_else_binds_to_nearest_if():
    outer = _main_body("if (a) if (b) x = 1; else x = 2;")[0]
    assert outer.otherwise is None and outer.then.otherwise is not None


def test_annotations_on_statements_and_functions():
    unit = _parse("""
        @inline @animate("spin", 2.0) float f() { return 1.0; }
        void main() {
            @prune("ring 3") { x = 1.0; }
            @raymarch @keep for (int i = 0; i < 3; i++) {}
            @tag (x) = 2.0;
        }
    """)
    f, main = unit.decls
    assert [a.name for a in f.annotations] == ["inline", "animate"]
    assert isinstance(f.annotations[1].args[0], ast.StringLit)
    assert f.annotations[1].args[0].value == "spin" and f.annotations[1].args[1].value == 2.0
    prune, loop, tagged = main.body.stmts
    assert isinstance(prune, ast.Annotated) and isinstance(prune.stmt, ast.Block)
    assert prune.annotations[0].args[0].value == "ring 3"
    assert [a.name for a in loop.annotations] == ["raymarch", "keep"] and isinstance(loop.stmt, ast.For)
    assert tagged.annotations[0].args == [] and isinstance(tagged.stmt.expr, ast.Assign)


def test_operator_precedence_and_associativity():
    e = _expr("x = a + b * c - d")
    assert isinstance(e, ast.Assign) and e.value.op == "-" and e.value.left.op == "+"
    assert e.value.left.right.op == "*"
    e = _expr("a = b = c")
    assert isinstance(e.value, ast.Assign)
    e = _expr("a || b && c == d < e << f + g * -h")
    ops = []
    while isinstance(e, ast.Binary):
        ops.append(e.op)
        e = e.right
    assert ops == ["||", "&&", "==", "<", "<<", "+", "*"] and isinstance(e, ast.Unary)
    e = _expr("a ^^ b | c ^ d & e")
    assert e.op == "^^" and e.right.op == "|" and e.right.right.op == "^" and e.right.right.right.op == "&"
    e = _expr("c ? x : y ? z : w")
    assert isinstance(e, ast.Ternary) and isinstance(e.otherwise, ast.Ternary)
    e = _expr("a, b = 1, c")
    assert isinstance(e, ast.Comma) and len(e.exprs) == 3 and isinstance(e.exprs[1], ast.Assign)
    e = _expr("!a.b[2].c++")
    assert e.op == "!" and isinstance(e.operand, ast.IncDec) and not e.operand.prefix
    assert isinstance(e.operand.target, ast.Field) and isinstance(e.operand.target.base, ast.Index)
    e = _expr("- -x")
    assert isinstance(e, ast.Unary) and isinstance(e.operand, ast.Unary)
    e = _expr("--x")
    assert isinstance(e, ast.IncDec) and e.prefix and e.op == "--"


def test_assignments_calls_and_methods():
    e = _expr("p.xz *= mat2(1, 0, 0, 1)")
    assert e.op == "*=" and isinstance(e.target, ast.Field) and e.target.name == "xz"
    e = _expr("v <<= 2")
    assert e.op == "<<="
    e = _expr("n = a.length()")
    assert isinstance(e.value, ast.MethodCall) and e.value.name == "length" and e.value.args == []
    e = _expr("f(g(1), vec3[2](a, b)[1].x)")
    assert e.callee.name == "f" and isinstance(e.args[1], ast.Field)
    assert isinstance(e.args[1].base, ast.Index) and e.args[1].base.base.callee.is_array
    cond = _main_body("while (i++ < 10) {}")[0].cond
    assert isinstance(cond.left, ast.IncDec)


@pytest.mark.parametrize("text, value", [
    ("1.", 1.0), (".5", 0.5), ("1e-3", 1e-3), ("2.5E+2", 250.0), ("1.5f", 1.5), ("3e2F", 300.0),
])
def test_float_literals(text, value):
    lit = _expr(text)
    assert isinstance(lit, ast.FloatLit) and lit.value == value and lit.text == text


@pytest.mark.parametrize("text, value, unsigned", [
    ("42", 42, False), ("0x1F", 31, False), ("017", 15, False), ("0", 0, False), ("7u", 7, True),
    ("0xFFu", 255, True),
])
def test_int_literals(text, value, unsigned):
    lit = _expr(text)
    assert isinstance(lit, ast.IntLit) and lit.value == value and lit.unsigned == unsigned
    assert lit.text == text


def test_bool_literals():
    e = _expr("b = true && !false")
    assert e.value.left.value is True and e.value.right.operand.value is False


# ------------------------------------------------------------------ spans

def test_spans_of_nodes():
    src = ("float f(float x) {\n"
           "    return x * 2.0;\n"
           "}\n"
           "param float r = 0.25 in [0.0, 1.0];\n")
    f, param = _parse(src).decls
    assert (f.span.line, f.span.col, f.span.end_line, f.span.end_col) == (1, 1, 3, 2)
    ret = f.body.stmts[0]
    assert (ret.span.line, ret.span.col, ret.span.end_col) == (2, 5, 20)
    mul = ret.value
    assert (mul.span.line, mul.span.col, mul.span.end_col) == (2, 12, 19)
    assert (mul.right.span.col, mul.right.span.end_col) == (16, 19)
    assert (param.init.span.line, param.init.span.col, param.init.span.end_col) == (4, 17, 21)
    assert str(param.span) == "test.adsl:4:1"


def test_param_init_span_slices_the_init_text():
    src = ("param vec3 col = vec3(0.9,\n"
           "                      0.2, 0.1) in [0.0, 1.0];\n"
           "param float r = (0.5) in [0.0, 1.0];\n")
    lines = src.splitlines()
    for decl, expected in zip(_parse(src).decls, ["vec3(0.9,\n                      0.2, 0.1)", "(0.5)"]):
        s = decl.init.span
        if s.line == s.end_line:
            text = lines[s.line - 1][s.col - 1:s.end_col - 1]
        else:
            text = "\n".join([lines[s.line - 1][s.col - 1:]] + lines[s.line:s.end_line - 1]
                             + [lines[s.end_line - 1][:s.end_col - 1]])
        assert text == expected


def test_span_after_macro_expansion_is_the_use_site():
    src = ("#define SCALE 2.0\n"
           "#define TWICE(v) ((v) * SCALE)\n"
           "float f(float x) { return TWICE(x + 1.0); }\n")
    ret = _parse(src).decls[0].body.stmts[0]
    use = ret.value
    assert isinstance(use, ast.Binary) and use.op == "*"
    assert (use.span.line, use.span.col, use.span.end_line, use.span.end_col) == (3, 27, 3, 41)
    assert (use.right.span.line, use.right.span.col) == (3, 27)


def test_span_on_a_line_after_a_multiline_comment():
    src = ("/* a comment\n"
           "   over three\n"
           "   lines */ float a = 1.0;\n"
           "\tfloat b = 2.0; // tab before\n")
    a, b = _parse(src).decls
    assert (a.span.line, a.span.col) == (3, 13)
    assert (b.span.line, b.span.col) == (4, 2)
    assert (b.declarators[0].init.span.line, b.declarators[0].init.span.col) == (4, 12)


def test_every_node_has_a_span():
    unit = _parse(BIG_SHADER)
    for node in ast.walk(unit):
        assert node.span.line > 0 and node.span.source is not None, type(node).__name__
        assert (node.span.end_line, node.span.end_col) > (node.span.line, node.span.col), node


def test_crlf_line_endings_keep_columns():
    a, b = _parse("float a;\r\n  float b;\r\n").decls
    assert (b.span.line, b.span.col) == (2, 3)


# ------------------------------------------------------------------ preprocessor

def _texts(src: str) -> list[str]:
    return [t.text for t in preprocess(SourceFile("pp.adsl", src))]


def test_object_and_function_like_macros():
    assert _texts("#define N 3\nint a = N;") == ["int", "a", "=", "3", ";"]
    assert _texts("#define ADD(a, b) (a + b)\nx = ADD(1, f(2, 3));") == \
        ["x", "=", "(", "1", "+", "f", "(", "2", ",", "3", ")", ")", ";"]
    assert _texts("#define F (x)\nF") == ["(", "x", ")"]  # a space: object-like
    assert _texts("#define G(x) x\nG") == ["G"]  # no arguments: not a use
    assert _texts("#define E() 7\nE()") == ["7"]


def test_nested_expansion_and_self_reference():
    assert _texts("#define A B\n#define B 4\nA") == ["4"]
    assert _texts("#define X X + 1\nX") == ["X", "+", "1"]
    assert _texts("#define P Q\n#define Q P\nP Q") == ["P", "Q"]
    assert _texts("#define f(x) f(x * 2)\nf(f(1))") == ["f", "(", "f", "(", "1", "*", "2", ")", "*", "2", ")"]
    assert _texts("#define SQ(x) ((x)*(x))\n#define D(x) SQ(x) + SQ(x)\nD(a)") == \
        "( ( a ) * ( a ) ) + ( ( a ) * ( a ) )".split()


def test_macro_arguments_may_span_lines_and_undef():
    assert _texts("#define M(a, b) a b\nM(x,\n  y)\n#undef M\nM(1, 2)") == \
        ["x", "y", "M", "(", "1", ",", "2", ")"]


def test_conditionals_with_predefined_macros():
    src = ("#if HW_PERFORMANCE == 0\nlow\n#else\nhigh\n#endif\n"
           "#ifdef GL_ES\nes\n#endif\n"
           "#ifndef NOPE\nnope\n#endif\n"
           "#if __VERSION__ >= 300 && defined(GL_ES) && defined HW_PERFORMANCE\nv300\n#endif\n")
    assert _texts(src) == ["high", "es", "nope", "v300"]


def test_if_zero_blocks_elif_and_nesting():
    src = ("#if 0\nnever\n#if 1\nnested\n#endif\n#elif 1\nfirst\n#elif 1\nsecond\n#else\nthird\n#endif\n"
           "#define LEVEL 2\n#if LEVEL * 2 > 3 ? !0 : 0\ncomputed\n#endif\n"
           "#if (7 / 2 == 3) && (-7 % 3 == -1) && (1 << 3 == 8) && (0x10 == 16) && (010 == 8)\narith\n#endif\n")
    assert _texts(src) == ["first", "computed", "arith"]


def test_ignored_directives_and_line_continuations():
    src = ("#version 300 es\n#extension GL_OES_standard_derivatives : enable\n#pragma optimize(on)\n"
           "#line 10\n#\n#define LONG 1 + \\\n 2\nLONG\n// a comment \\\nstill the comment\nend")
    assert _texts(src) == ["1", "+", "2", "end"]


def test_predefined_macros_are_known():
    macros = Preprocessor(SourceFile("x", "")).macros
    assert {"HW_PERFORMANCE", "GL_ES", "__VERSION__"} <= set(macros)


def test_if_hw_performance_in_a_real_program():
    unit = _parse("#if HW_PERFORMANCE==0\n#define AA 1\n#else\n#define AA 2\n#endif\nconst int aa = AA;")
    assert unit.decls[0].declarators[0].init.value == 2


@pytest.mark.parametrize("src, message, line, col", [
    ("#include \"common.glsl\"", "#include is not supported", 1, 1),
    ("#error too slow", "#error too slow", 1, 1),
    ("#if 1\nfloat x;", "unterminated conditional directive (missing #endif)", 1, 1),
    ("#endif", "#endif without #if", 1, 1),
    ("#if 1\n#else\n#elif 1\n#endif", "#elif after #else", 3, 1),
    ("#if UNDEFINED_THING\n#endif", "'UNDEFINED_THING' is not defined", 1, 5),
    ("#if 1 / 0\n#endif", "division by zero in #if", 1, 7),
    ("#frobnicate", "unknown preprocessor directive '#frobnicate'", 1, 1),
    ("#define F(x) x\nfloat y = F(1, 2);", "macro 'F' takes 1 argument(s), 2 given", 2, 11),
    ("#define F(x) x\nfloat y = F(1;", "unterminated argument list of macro 'F'", 2, 11),
    ("#define CAT(a, b) a ## b", "'##' in a macro is not supported", 1, 21),
    ("\n  /* never closed\nfloat x;", "unterminated comment", 2, 3),
])
def test_preprocessor_errors(src, message, line, col):
    err = _error(src)
    assert err.message.startswith(message)
    assert _where(err) == (line, col)


# ------------------------------------------------------------------ syntax errors

@pytest.mark.parametrize("src, message, line, col", [
    ("void f() {\n    float x = 1.0\n    x += 2.0;\n}", "expected ';' after expression", 2, 18),
    ("void f() { if (a) x; y; else z; }", "unexpected 'else'", 1, 25),
    ("void f() {\n    float x = 1.0;\n", "unexpected end of input (missing '}'?)", 2, 19),
    ("void f() { int a b; }", "expected ';' after declaration", 1, 18),
    ("void f() { foo(a b); }", "expected ')'", 1, 18),
    ("void f() { if (x > 1 { } }", "expected ')'", 1, 22),
    ("void f() { float x = ; }", "unexpected ';' (expected an expression)", 1, 22),
    ("void f() x", "unexpected identifier 'x' (expected ';' or '{')", 1, 10),
    ("void f() { x = $; }", "unexpected character '$'", 1, 16),
    ("void f() { x = 1.0.0; }", "invalid number '1.0.0'", 1, 16),
    ("void f() { x = 09; }", "invalid number '09'", 1, 16),
    ("void f() { x = \"s\"; }", "unexpected string \"s\"", 1, 16),
    ("float x = 1.0", "unexpected end of input (missing ';'?)", 1, 14),
    ("void f() { uniform float u; }", "'uniform' is not allowed on a local variable", 1, 12),
    ("float a[2][3] = 1.0;", "arrays of arrays are not supported", 1, 11),
    ("float[2][3] a;", "arrays of arrays are not supported", 1, 9),
    ("float f(float a[2][3]);", "arrays of arrays are not supported", 1, 19),
    ("@ x float f();", "expected an annotation name after '@'", 1, 1),
    ("void f() { x = y ? 1.0 2.0; }", "expected ':'", 1, 24),
    ("void f() { Ray r; }", "unknown type 'Ray'", 1, 12),
    ("void f() { x; if (a) Ray r; }", "unknown type 'Ray'", 1, 22),
    ("Ray trace(vec3 o);", "unknown type 'Ray'", 1, 1),
    ("float f() { return 1.0; } }", "unexpected '}'", 1, 27),
])
def test_syntax_errors(src, message, line, col):
    err = _error(src)
    assert err.message == message or err.message.startswith(message)
    assert _where(err) == (line, col)
    assert "__ANON" not in err.message and "SEMICOLON" not in err.message and "IDENT" not in err.message


def test_unclosed_brace_note_and_format():
    err = _error("void f() {\n  if (x) {\n    y = 1.0;\n}\n")
    text = err.format()
    assert text.startswith("test.adsl:4:2: error: unexpected end of input (missing '}'?)")
    assert "note: the '{' at 1:10 is not closed" in text


def test_error_inside_macro_expansion_points_at_use():
    err = _error("#define BAD 1 +\nvoid f() { x = BAD; }")
    assert _where(err) == (2, 19)


def test_no_lark_exception_escapes():
    for src in ["}", "float", "void f() { for (;;", "struct", "param", "@a", "#define", ")))", "1.0"]:
        with pytest.raises(AdeltaError):
            _parse(src)


# ------------------------------------------------------------------ files

def test_parse_file_errors(tmp_path):
    with pytest.raises(FileError, match="no such file"):
        parse_file(tmp_path / "missing.adsl")
    with pytest.raises(FileError, match="directory"):
        parse_file(tmp_path)
    binary = tmp_path / "binary.adsl"
    binary.write_bytes(b"float x;\x00\x01")
    with pytest.raises(FileError, match="NUL"):
        parse_file(binary)
    latin1 = tmp_path / "latin1.adsl"
    latin1.write_bytes("// caf\xe9\nfloat x;".encode("latin-1"))
    with pytest.raises(FileError, match="UTF-8"):
        parse_file(latin1)
    for name, text in [("empty", ""), ("blank", "  \n\t\n"), ("comments", "// only\n/* comments */\n")]:
        path = tmp_path / f"{name}.adsl"
        path.write_text(text)
        with pytest.raises(FileError, match="file is empty") as info:
            parse_file(path)
        assert info.value.format().startswith(str(path))


def test_parse_file_reads_utf8_and_names_the_file(tmp_path):
    path = tmp_path / "ok.adsl"
    path.write_text("// π ≈ 3.14\nconst float PI = 3.14;\n", encoding="utf-8")
    unit = parse_file(path)
    assert unit.decls[0].span.path == str(path)
    bad = tmp_path / "bad.adsl"
    bad.write_text("float x = ;\n")
    with pytest.raises(AdeltaError) as info:
        parse_file(bad)
    assert info.value.format().startswith(f"{bad}:1:11: error:")


def test_plain_parse_of_empty_text():
    unit = parse("")
    assert unit.decls == []


# ------------------------------------------------------------------ printer

def test_round_trip_of_big_shader():
    unit = _parse(BIG_SHADER)
    text = to_source(unit)
    again = parse(text)
    assert ast_equal(unit, again)
    assert to_source(again) == text


def test_big_shader_structure():
    unit = _parse(BIG_SHADER)
    kinds = {type(d).__name__ for d in unit.decls}
    assert kinds == {"ParamDecl", "VarDecl", "StructDecl", "FunctionDef"}
    names = [d.name for d in unit.decls if isinstance(d, ast.FunctionDef)]
    assert names.count("hash") == 2 and names.count("len") == 2 and names[-1] == "mainImage"
    main = unit.decls[-1]
    assert [p.qualifier for p in main.params] == ["out", ""]
    assert len(BIG_SHADER.splitlines()) >= 280


@pytest.mark.parametrize("src", [
    "x = -(-y)", "x = - --y", "x = (a, b)", "x = (a = b) + c", "x = a - (b - c)", "x = (a ? b : c) ? d : e",
    "x = a ? b : (c, d)", "x = (1).x", "x = vec2(1)[0]", "x = !(a && b) || c", "x = a / (b * c)",
])
def test_round_trip_of_expressions(src):
    unit = _parse("void f() {\n" + src + ";\n}")
    again = parse(to_source(unit))
    assert ast_equal(unit, again), to_source(unit)


_leaves = st.one_of(
    st.sampled_from("abcd").map(ast.Name),
    st.sampled_from(["1.0", ".5", "2e3"]).map(lambda t: ast.FloatLit(float(t), t)),
    st.sampled_from(["0", "7", "0x1F"]).map(lambda t: ast.IntLit(int(t, 0), t)),
)


def _compound(children):
    return st.one_of(
        st.builds(ast.Binary, st.sampled_from(sorted(BINARY_OPS)), children, children),
        st.builds(ast.Unary, st.sampled_from(["-", "+", "!", "~"]), children),
        st.builds(ast.IncDec, st.sampled_from(["++", "--"]), children, st.booleans()),
        st.builds(ast.Assign, st.sampled_from(["=", "+=", "*=", "<<="]), children, children),
        st.builds(ast.Ternary, children, children, children),
        st.builds(ast.Comma, st.lists(children, min_size=2, max_size=3)),
        st.builds(ast.Index, children, children),
        st.builds(ast.Field, children, st.sampled_from(["x", "yz"])),
        st.builds(lambda args: ast.Call(ast.TypeSpec("f"), args), st.lists(children, max_size=2)),
    )


# A few operators per precedence level, so that trees mixing levels are common.
BINARY_OPS = {"||", "&&", "^", "==", "<", "<<", "+", "-", "*", "/"}


@settings(max_examples=400, deadline=None)
@given(st.recursive(_leaves, _compound, max_leaves=12))
def test_printed_expressions_parse_back_to_the_same_tree(expr):
    text = to_source(expr)
    assert ast_equal(_expr(text), expr), text


def test_printer_keeps_else_with_its_if():
    inner = ast.If(ast.Name("b"), ast.Break())
    outer = ast.If(ast.Name("a"), inner, ast.Continue())
    reparsed = _main_body(to_source(outer))[0]
    assert reparsed.otherwise is not None and isinstance(reparsed.otherwise, ast.Continue)


def test_ast_equal_ignores_spans_only():
    a = _expr("x + 1.0")
    b = _expr("x  +  1.0")
    c = _expr("x + 1.00")
    assert ast_equal(a, b)
    assert not ast_equal(a, c)
    assert not ast_equal(a, _expr("x - 1.0"))


# ------------------------------------------------------------------ speed

def test_parse_time_of_a_300_line_shader():
    parse(BIG_SHADER)  # builds the parser once
    runs = 5
    start = time.perf_counter()
    for _ in range(runs):
        parse(BIG_SHADER)
    per_parse = (time.perf_counter() - start) / runs
    print(f"\nparse of a {len(BIG_SHADER.splitlines())}-line shader: {per_parse * 1000:.1f} ms")
