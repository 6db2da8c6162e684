"""Shadertoy GLSL export (adelta.translate.glsl_export), the OpenGL backend
(adelta.runtime.gl) and `adelta import` (adelta.translate.glsl_import).

These tests need Mesa's EGL and GL (apt-get install libegl1 libgl1): without
them they fail, they are not skipped.  Strictness is checked by compiling
every export as ``#version 300 es`` (GLSL ES 3.00, Shadertoy's dialect) on
the same context.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from adelta.api import Shader
from adelta.diagnostics import AdeltaError
from adelta.source import glsl_float
from adelta.translate.glsl_export import HEADER_MARK, build_export, export_glsl, strip_header
from adelta.translate.glsl_import import import_glsl, infer_range, parse_param_spec
from adelta.parser import ast as A
from adelta.runtime import gl as glmod
from adelta.runtime.gl import check_strict, render_gl

ROOT = Path(__file__).resolve().parents[1]
CORPUS = sorted((ROOT / "corpus").glob("*.adsl"))
PLAIN = ROOT / "corpus" / "shadertoy_plain.glsl"
SIZES = [(64, 48), (97, 31)]
TOL = 2.0 / 255.0
MAX_EDGE_FRACTION = 0.005
PY = sys.executable


def _ids(paths):
    return [p.stem for p in paths]


def mismatch_fraction(a: np.ndarray, b: np.ndarray) -> float:
    """Fraction of pixels where some channel differs by more than 2/255."""
    assert a.shape == b.shape
    return float(np.mean(np.max(np.abs(a - b), axis=-1) > TOL))


def perturbed(shader: Shader, seed: int = 0, amount: float = 0.02) -> np.ndarray:
    """The initial values moved by up to `amount` of each range (0.1 when unbounded)."""
    rng = np.random.default_rng(seed)
    vec = shader.layout.init_vector()
    lo, hi = shader.layout.lo_hi()
    width = np.where(np.isnan(hi - lo), 0.1, hi - lo)
    return vec + rng.uniform(-amount, amount, vec.size) * width


def body(text: str) -> str:
    return strip_header(text)


def write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def run_cli(*args):
    return subprocess.run([PY, "-m", "adelta.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=ROOT)


# ------------------------------------------------------------------ the GL backend itself

def test_egl_context_works():
    ctx = glmod.gl_context()  # fails (does not skip) without libegl1/libgl1
    assert ctx.version_code >= 330
    img = render_gl("void mainImage(out vec4 c, in vec2 p) { c = vec4(p / iResolution.xy, 0.25, 1.0); }",
                    (4, 2))
    assert img.shape == (2, 4, 3) and img.dtype == np.float32
    # top row first: the top row has fragCoord.y = 1.5 of 2
    assert img[0, 0, 1] == pytest.approx(0.75) and img[1, 0, 1] == pytest.approx(0.25)
    assert img[0, 3, 0] == pytest.approx(3.5 / 4)
    assert np.all(img[..., 2] == np.float32(0.25))


def test_missing_egl_is_a_plain_error(monkeypatch):
    import moderngl

    def broken(*a, **k):
        raise Exception("libEGL.so: cannot open shared object file")

    monkeypatch.setattr(moderngl, "create_context", broken)
    monkeypatch.setattr(glmod, "_CTX", None)
    with pytest.raises(AdeltaError) as info:
        glmod.gl_context()
    assert "apt-get install libegl1 libgl1" in str(info.value)


# ------------------------------------------------------------------ GL vs numpy

EDGE_REPORT: dict = {}


@pytest.mark.parametrize("size", SIZES, ids=lambda s: f"{s[0]}x{s[1]}")
@pytest.mark.parametrize("path", CORPUS, ids=_ids(CORPUS))
def test_gl_matches_numpy(path, size):
    shader = Shader.load(str(path))
    for vec in (None, perturbed(shader, 1)):
        ref = shader.render(size, vec)
        img = render_gl(shader, size, vec)
        assert img.shape == ref.shape == (size[1], size[0], 3)
        frac = mismatch_fraction(ref, img)
        EDGE_REPORT[(path.stem, size, vec is None)] = frac
        print(f"{path.stem} {size[0]}x{size[1]} {'init' if vec is None else 'perturbed'}: "
              f"{100 * frac:.3f}% pixels differ by more than 2/255")
        assert frac <= MAX_EDGE_FRACTION, f"{path.stem}: {100 * frac:.2f}% of pixels differ"


@pytest.mark.parametrize("size", SIZES, ids=lambda s: f"{s[0]}x{s[1]}")
def test_gl_matches_numpy_plain_shadertoy(size):
    # The plain Shadertoy shader's blob radii come from a sin-based hash
    # (fract(sin(x) * 43758.5453)) of loop-constant arguments.  adelta's IR
    # folds those constants in float64 (adelta.ir.ops) while the GPU computes
    # them in float32; the hash amplifies the difference (x 43758), the radii
    # differ by ~1e-4 and pixels on the blob rims change colour (1-4% of the
    # pixels here).  With the hash's argument made a run-time value (so that
    # nothing is folded) GL and numpy agree on every pixel.
    shader = Shader.load(str(PLAIN))
    frac = mismatch_fraction(shader.render(size), render_gl(shader, size))
    print(f"shadertoy_plain {size[0]}x{size[1]}: {100 * frac:.3f}% pixels differ by more than 2/255 "
          f"(constant folding in float64)")
    assert frac <= 0.05
    text = PLAIN.read_text().replace("hash(vec2(fi, 1.0))", "hash(vec2(fi, 1.0 + min(iTime, 0.0)))")
    assert text != PLAIN.read_text()
    unfolded = Shader.from_source(text, "unfolded.glsl")
    frac = mismatch_fraction(unfolded.render(size), render_gl(unfolded, size))
    print(f"shadertoy_plain, hash not folded: {100 * frac:.3f}%")
    assert frac <= MAX_EDGE_FRACTION


def test_render_time_uniform():
    src = "void mainImage(out vec4 c, in vec2 p) { c = vec4(fract(iTime), iResolution.z, 0.0, 1.0); }"
    img = render_gl(src, (3, 3), time=2.25)
    assert np.allclose(img[..., 0], 0.25) and np.allclose(img[..., 1], 1.0)


# ------------------------------------------------------------------ what the export keeps

def _comments(text: str) -> list[str]:
    return [m.group().rstrip() for m in re.finditer(r"//[^\n]*", text)]


@pytest.mark.parametrize("path", CORPUS + [PLAIN], ids=_ids(CORPUS + [PLAIN]))
def test_export_keeps_names_comments_and_is_shadertoy(path):
    shader = Shader.load(str(path))
    out = export_glsl(shader, perturbed(shader, 2) if shader.params else None)
    assert out.startswith(HEADER_MARK + str(path))
    code = body(out)
    # every comment of the source, in order
    comments = _comments(path.read_text())
    pos = 0
    for c in comments:
        k = code.find(c, pos)
        assert k >= 0, f"comment lost: {c!r}"
        pos = k + len(c)
    # every function (with its name), every #define, mainImage
    for d in shader.unit.decls:
        if isinstance(d, A.FunctionDef):
            assert re.search(rf"\b{d.name}\s*\(", code), d.name
    for line in path.read_text().splitlines():
        if line.startswith("#define"):
            assert line in code
    assert "void mainImage(out vec4 fragColor, in vec2 fragCoord)" in code
    # pasteable: no #version, no uniforms, no params or annotations left
    assert "#version" not in out
    assert not re.search(r"^\s*uniform\b", out, re.M)
    assert not re.search(r"^\s*param\b", code, re.M)
    assert "@" not in code
    for p in shader.params:
        assert re.search(rf"^const {p.base}\s+{p.name}\b", code, re.M), p.name


@pytest.mark.parametrize("path", CORPUS + [PLAIN], ids=_ids(CORPUS + [PLAIN]))
def test_export_is_strict_glsl_es(path):
    shader = Shader.load(str(path))
    check_strict(export_glsl(shader))
    check_strict(export_glsl(shader, perturbed(shader, 3)))


def test_strict_checker_rejects_implicit_int_to_float():
    for bad in ("float x = 1;", "float x = 1.0 * 2;", "float x = pow(2.0, 2);", "float x = 1.0; x += 1;"):
        src = f"void mainImage(out vec4 c, in vec2 p) {{ {bad} c = vec4(x); }}"
        with pytest.raises(AdeltaError, match="not strict GLSL ES 3.00"):
            check_strict(src)
        render_gl(src, (2, 2), strict=False)  # desktop GLSL 3.30 takes it
    check_strict("void mainImage(out vec4 c, in vec2 p) { c = vec4(vec2(1, 2), 0, 1); }")


LENIENT = """\
// lenient.adsl: int where GLSL ES wants float
#define TWO 2
#define K 3
#define SQ(x) ((x) * (x))
#define SCALE(v) ((v) * 2)
param float radius = 0.25 in [0.05, 0.5];
param vec3 fill = vec3(1, 0.5, 0) in [0.0, 1.0];  // int literals in a param init

float twice(float x) { return x * 2; }          // int operand
float half_(float x) { return x / TWO; }       // object-like macro, all uses converted

void mainImage(out vec4 fragColor, in vec2 fragCoord) {
    vec2 uv = fragCoord / iResolution.y;
    float f = 1;                                  // int initialiser
    float s = 0.0;
    for (int i = 0; i < K; i++) {                 // K is an int here...
        s += 0.1 * float(i);
    }
    s += 0.01 * K;                                // ... and converted here
    float r = twice(radius) / 2 + pow(uv.x, 2) * 0.0 + SQ(1) - 1 + SCALE(0.5) - 1.0;
    float d = length(uv - vec2(0.5)) - half_(r * 2);
    int n = 2;
    float g = n * 0.1 + uv.x * -2 * 0.0;          // int variable times float, negative int
    vec3 col = d < 0.0 ? fill * f : vec3(s + g > 0.0 ? 1 : 0);
    fragColor = vec4(col, 1);
}
"""


def test_implicit_conversions_are_written_out(tmp_path):
    path = write(tmp_path, "lenient.adsl", LENIENT)
    shader = Shader.load(str(path))
    assert shader._elab.conversions  # adelta accepted int where float was needed
    out = export_glsl(shader)
    with pytest.raises(AdeltaError, match="not strict"):
        check_strict(strip_header(path.read_text().replace("param", "const")
                                  .replace(" in [0.05, 0.5]", "").replace(" in [0.0, 1.0]", "")))
    check_strict(out)  # the export is strict
    code = body(out)
    assert "return x * 2.0;" in code
    assert "#define TWO 2.0" in code            # every use of TWO was converted
    assert "#define K 3\n" in code              # K is also used as an int: wrap its float use
    assert "0.01 * float(K)" in code
    assert "float f = 1.0;" in code
    assert "float(SQ(1))" in code
    assert "pow(uv.x, 2.0)" in code
    assert "float(n) * 0.1 + uv.x * -2.0 * 0.0" in code
    assert "const vec3 fill = vec3(1.0, 0.5, 0.0);" in code
    for size in SIZES:
        assert mismatch_fraction(shader.render(size), render_gl(shader, size)) <= MAX_EDGE_FRACTION


# ------------------------------------------------------------------ literals

def test_float_literals():
    assert glsl_float(0.21) == "0.21"
    assert glsl_float(1.0) == "1.0"
    assert glsl_float(1) == "1.0"
    assert glsl_float(-2.5) == "-2.5"
    assert glsl_float(1e-06) == "1.0e-06"
    assert glsl_float(1.5e-07) == "1.5e-07"
    assert glsl_float(1e16) == "1.0e+16"
    assert glsl_float(0.1 + 0.2) == "0.30000000000000004"
    with pytest.raises(AdeltaError):
        glsl_float(float("nan"))


@settings(max_examples=300, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False, width=64))
def test_float_literals_are_repr_exact(v):
    text = glsl_float(v)
    assert "." in text or "e" in text
    assert re.fullmatch(r"-?\d+\.\d+(e[-+]\d+)?", text), text
    assert float(text) == v


def test_parameter_values_round_trip_exactly(tmp_path):
    src = """param float a = 0.5 in [0.0, 1.0];
param vec2 b = vec2(0.5) in [0.0, 1.0];
param float r[3] = float[3](0.1, 0.2, 0.3) in [0.0, 1.0];
void mainImage(out vec4 fragColor, in vec2 fragCoord) {
    fragColor = vec4(a, b.x - b.y + r[0] + r[1] + r[2], 0.0, 1.0);
}
"""
    shader = Shader.from_source(src, str(write(tmp_path, "v.adsl", src)))
    vec = np.array([1e-06, 1.0 / 3.0, 2.0, 0.21, -0.0, 1e-30])
    code = body(export_glsl(shader, vec))
    assert "const float a = 0.000001;" in code or "const float a = 1.0e-06;" in code
    assert "const vec2 b = vec2(0.3333333333333333, 2.0);" in code
    assert "const float r[3] = float[3](0.21, -0.0, 1.0e-30);" in code


# ------------------------------------------------------------------ import and fixed point

@pytest.mark.parametrize("path", CORPUS, ids=_ids(CORPUS))
def test_export_import_fixed_point(path, tmp_path):
    shader = Shader.load(str(path))
    vec = perturbed(shader, 4)
    ex = build_export(shader, vec)
    glsl = write(tmp_path, path.stem + ".glsl", ex.text)
    names = [p.name for p in shader.params if p.name not in ex.dropped_params]
    adsl = tmp_path / (path.stem + "_back.adsl")
    result = import_glsl(glsl, names, adsl)
    assert adsl.read_text() == result.text
    # every byte but the declarations' keyword and range is kept
    assert re.sub(r"\bparam\b", "const", re.sub(r" in \[[^\]]*\]", "", result.text)) == ex.text
    back = Shader.load(str(adsl))
    assert [p.name for p in back.params] == names
    again = export_glsl(back)
    assert body(again) == body(ex.text)
    # .adsl -> GLSL -> .adsl renders identically (numpy backend)
    for size in SIZES:
        np.testing.assert_array_equal(back.render(size), shader.render(size, vec))


def test_import_ranges_and_defines(tmp_path):
    src = """// my shader
#define SPEED 0.5      // how fast
#define GAIN (-2.0)
#define STEPS 4
const vec3 TINT = vec3(0.9, 0.2, 0.1);
const float A = 1.5, B = -0.25;   // two at once
const vec2 OFF = vec2(0.25, -0.5);
void mainImage(out vec4 fragColor, in vec2 fragCoord) {
    vec2 uv = fragCoord / iResolution.y + OFF;
    float s = 0.0;
    for (int i = 0; i < STEPS; i++) s += SPEED * GAIN;
    fragColor = vec4(TINT * (A + B + s * 0.0) + vec3(uv.x * 0.0), 1.0);
}
"""
    glsl = write(tmp_path, "mine.glsl", src)
    out = tmp_path / "mine.adsl"
    res = import_glsl(glsl, ["SPEED", "GAIN=-4:0", "TINT", "B", "OFF"], out)
    text = out.read_text()
    assert "param float SPEED = 0.5 in [0.0, 1.0];      // how fast" in text
    assert "param float GAIN = -2.0 in [-4.0, 0.0];" in text
    assert "#define STEPS 4" in text
    assert "param vec3 TINT = vec3(0.9, 0.2, 0.1) in [0.0, 1.0];" in text
    assert "const float A = 1.5;\nparam float B = -0.25 in [-1.25, 0.75];   // two at once" in text
    assert "param vec2 OFF = vec2(0.25, -0.5) in [-1.5, 1.25];" in text
    assert text.startswith("// my shader\n")
    inferred = " ".join(res.notes)
    for name in ("SPEED", "TINT", "B", "OFF"):
        assert f"'{name}'" in inferred
    assert "'GAIN'" not in inferred
    sh = Shader.load(str(out))
    assert [p.name for p in sh.params] == ["SPEED", "GAIN", "TINT", "B", "OFF"]
    np.testing.assert_array_equal(sh.render((16, 8)), Shader.load(str(glsl)).render((16, 8)))


def test_infer_range():
    assert infer_range("float", [0.25])[:2] == (0.0, 0.5)
    assert infer_range("float", [-0.25])[:2] == (-1.25, 0.75)
    assert infer_range("float", [0.0])[:2] == (-1.0, 1.0)
    assert infer_range("vec3", [0.9, 0.2, 0.1])[:2] == (0.0, 1.0)
    assert infer_range("vec2", [0.5, 3.0])[:2] == (0.0, 6.0)
    assert parse_param_spec("x=-1:2.5").lo == -1.0


IMPORT_SRC = """#define PI 3.14159265
#define N 8
#define ROT(a) mat2(cos(a), sin(a), -sin(a), cos(a))
#define WORD hello
const int COUNT = 3;
const float R = 0.3;
float glob = 0.5;
float f(float x) { return x; }
void mainImage(out vec4 fragColor, in vec2 fragCoord) {
    fragColor = vec4(f(R) * glob + PI * 0.0 + float(N + COUNT) * 0.0, 0.0, 0.0, 1.0);
}
"""


@pytest.mark.parametrize("spec, message", [
    ("NOPE", "no global const or #define named 'NOPE'"),
    ("RR", "did you mean 'R'"),
    ("glob", "'glob' is a global variable, not a constant"),
    ("f", "'f' is a function, not a constant"),
    ("mainImage", "is a function, not a constant"),
    ("COUNT", "'COUNT' has type int"),
    ("N", "'N' is an integer #define"),
    ("ROT", "'ROT' is a function-like macro"),
    ("WORD", "does not expand to a number"),
    ("R=1:0", "lower bound must be below"),
    ("R=0", "LO:HI"),
    ("R=a:b", "LO:HI"),
])
def test_import_errors(tmp_path, spec, message):
    glsl = write(tmp_path, "in.glsl", IMPORT_SRC)
    proc = run_cli("import", glsl, "--param", spec, "-o", tmp_path / "out.adsl")
    assert proc.returncode == 2, proc.stderr
    assert message in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "out.adsl").exists()


def test_import_error_locations_and_subset(tmp_path):
    glsl = write(tmp_path, "in.glsl", IMPORT_SRC)
    proc = run_cli("import", glsl, "--param", "glob", "-o", tmp_path / "out.adsl")
    assert f"{glsl}:7:" in proc.stderr  # FILE:LINE:COL: error: at the declaration
    tex = write(tmp_path, "tex.glsl", "const float K = 0.5;\n"
                "void mainImage(out vec4 c, in vec2 p) {\n    c = texture(iChannel0, p / K);\n}\n")
    proc = run_cli("import", tex, "--param", "K", "-o", tmp_path / "tex.adsl")
    assert proc.returncode == 2
    assert f"{tex}:3:9: error: texture() is not supported" in proc.stderr
    proc = run_cli("import", tmp_path / "missing.glsl", "--param", "K", "-o", tmp_path / "x.adsl")
    assert proc.returncode == 2 and "no such file" in proc.stderr
    proc = run_cli("import", glsl, "--param", "R", "--param", "R", "-o", tmp_path / "x.adsl")
    assert proc.returncode == 2 and "given twice" in proc.stderr
    proc = run_cli("import", glsl, "--param", "R", "-o", glsl)
    assert proc.returncode == 2


def test_import_cli_success(tmp_path):
    glsl = write(tmp_path, "in.glsl", IMPORT_SRC)
    out = tmp_path / "out.adsl"
    proc = run_cli("import", glsl, "--param", "R", "--param", "PI=3:3.5", "-o", out)
    assert proc.returncode == 0, proc.stderr
    assert "inferred range [0.0, 0.6]" in proc.stderr and "'R'" in proc.stderr
    text = out.read_text()
    assert "param float R = 0.3 in [0.0, 0.6];" in text
    assert "param float PI = 3.14159265 in [3.0, 3.5];" in text
    proc = run_cli("info", out, "--json")
    assert proc.returncode == 0 and '"R"' in proc.stdout


# ------------------------------------------------------------------ animation hooks

ANIMATED = """// animated.adsl
param vec2 center = vec2(0.5, 0.5) in [0.0, 1.0];
param float radius = 0.25 in [0.05, 0.5];

// The disk.
float disk(vec2 p, vec2 c, float r) {
    return length(p - c) - r;
}

// Draws the disk
// at its place.
void mainImage(out vec4 fragColor, in vec2 fragCoord) {
    vec2 uv = fragCoord / iResolution.y;
    @animate vec2 c = center, off = vec2(0.0);
    @animate
    float r = radius;
    vec3 col = disk(uv, c + off, r) < 0.0 ? vec3(1.0, 0.5, 0.0) : vec3(0.0);
    fragColor = vec4(col, 1.0);
}
"""


def test_animation_hooks(tmp_path):
    path = write(tmp_path, "animated.adsl", ANIMATED)
    shader = Shader.load(str(path))
    ex = build_export(shader)
    assert ex.hooks == ["animate_c_14", "animate_r_16"]
    code = body(ex.text)
    hook_c = "void animate_c_14(inout vec2 c, inout vec2 off) {\n    /* edit to animate with iTime */\n}"
    hook_r = "void animate_r_16(inout float r) {"
    assert hook_c in code and hook_r in code
    # before the containing function and its leading comment, after the other function
    assert code.index("float disk(") < code.index(hook_c) < code.index("// Draws the disk") \
        < code.index("void mainImage")
    assert "    vec2 c = center, off = vec2(0.0);\n    animate_c_14(c, off);\n" in code
    assert "    float r = radius;\n    animate_r_16(r);\n" in code
    assert "@" not in code
    check_strict(ex.text)
    size = (48, 32)
    still = render_gl(ex.text, size)
    np.testing.assert_allclose(still, shader.render(size), atol=TOL)
    # a user animates by editing only the hook's body
    moving = ex.text.replace("/* edit to animate with iTime */", "c.x += 0.25 * iTime;", 1)
    assert np.array_equal(render_gl(moving, size, time=0.0), still)
    assert not np.array_equal(render_gl(moving, size, time=1.0), still)
    # and the export is a fixed point of import + export
    glsl = write(tmp_path, "animated.glsl", ex.text)
    back = import_glsl(glsl, ["center", "radius"], tmp_path / "back.adsl")
    assert body(export_glsl(Shader.from_source(back.text, "back.adsl"))) == code


# ------------------------------------------------------------------ pruning

PRUNABLE = """// prunable.adsl
param float radius = 0.25 in [0.05, 0.5];
param vec3 glow_color = vec3(0.2, 0.3, 0.9) in [0.0, 1.0];
param float glow_width = 0.1 in [0.01, 0.3];
param vec3 fill = vec3(1.0, 0.5, 0.0) in [0.0, 1.0];

void mainImage(out vec4 fragColor, in vec2 fragCoord) {
    vec2 uv = fragCoord / iResolution.y;
    float d = length(uv - vec2(0.5)) - radius;
    vec3 col = d < 0.0 ? fill : vec3(0.0);
    // a glow around the disk
    @prunable(glow)
    {
        col += glow_color * (d > 0.0 && d < glow_width ? 1.0 : 0.0);
    }
    if (d < -0.1) @prunable(core) col = vec3(1.0);
    fragColor = vec4(col, 1.0);
}
"""


def test_pruning_drops_block_and_unused_params(tmp_path):
    path = write(tmp_path, "prunable.adsl", PRUNABLE)
    shader = Shader.load(str(path))
    full = body(export_glsl(shader))
    assert "col += glow_color" in full and "const vec3 glow_color" in full
    ex = build_export(shader, pruned=["glow", "core"])
    code = body(ex.text)
    assert "glow_color" not in code and "glow_width" not in code
    assert sorted(ex.dropped_params) == ["glow_color", "glow_width"]
    assert "col +=" not in code
    assert "    // a glow around the disk\n    if (d < -0.1) {}\n    fragColor" in code
    assert "const float radius = 0.25;" in code and "const vec3 fill" in code
    assert "Pruned blocks: core, glow" in ex.text
    check_strict(ex.text)
    pruned_shader = Shader.load(str(path), pruned={"glow", "core"})
    size = (64, 48)
    img = render_gl(ex.text, size)
    assert mismatch_fraction(img, pruned_shader.render(size)) <= MAX_EDGE_FRACTION
    assert mismatch_fraction(render_gl(shader, size, pruned=("glow",)),
                             Shader.load(str(path), pruned={"glow"}).render(size)) <= MAX_EDGE_FRACTION
    with pytest.raises(AdeltaError, match="unknown @prunable label 'glo'"):
        export_glsl(shader, pruned=["glo"])


# ------------------------------------------------------------------ uniforms

@pytest.mark.parametrize("path", CORPUS, ids=_ids(CORPUS))
def test_uniforms_export(path):
    shader = Shader.load(str(path))
    out = export_glsl(shader, uniforms=True)
    code = body(out)
    for p in shader.params:
        arr = f"[{p.array_len}]" if p.array_len is not None else ""
        assert f"uniform {p.base} {p.name}{arr};" in code
    assert "glUniform" in out  # how to set them
    check_strict(out)
    vec = perturbed(shader, 5)
    size = (64, 48)
    np.testing.assert_array_equal(render_gl(shader, size, vec, uniforms=True), render_gl(shader, size, vec))


# ------------------------------------------------------------------ errors and the command line

def test_gl_compile_error_points_at_the_adsl_line(tmp_path):
    src = """// reserved word
param float radius = 0.25 in [0.0, 1.0];

void mainImage(out vec4 fragColor, in vec2 fragCoord) {
    float filter = radius;
    fragColor = vec4(filter);
}
"""
    path = write(tmp_path, "reserved.adsl", src)
    with pytest.raises(AdeltaError) as info:
        render_gl(Shader.load(str(path)), (8, 8))
    err = info.value
    assert err.span.line == 5 and err.span.path == str(path)
    assert "filter" in err.format() and "GL info log" in err.format()
    proc = run_cli("render", path, "--size", "8x8", "--backend", "gl", "-o", tmp_path / "o.npy")
    assert proc.returncode == 2 and f"{path}:5:5: error:" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_cli_compile_and_render_gl(tmp_path):
    disk = ROOT / "corpus" / "disk.adsl"
    proc = run_cli("compile", disk, "--emit", "glsl")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == export_glsl(Shader.load(str(disk)))
    params = write(tmp_path, "p.json", '{"radius": 0.3, "center": [0.4, 0.6]}')
    out = tmp_path / "disk.glsl"
    proc = run_cli("compile", disk, "--emit", "glsl", "--params", params, "-o", out)
    assert proc.returncode == 0, proc.stderr
    assert "const float radius = 0.3;" in out.read_text()
    assert "const vec2  center = vec2(0.4, 0.6);" in out.read_text()
    proc = run_cli("compile", disk, "--emit", "glsl", "--uniforms")
    assert "uniform float radius;" in proc.stdout
    npy = tmp_path / "disk.npy"
    timings = tmp_path / "t.json"
    proc = run_cli("render", disk, "--size", "40x30", "--backend", "gl", "--params", params,
                   "--repeat", "3", "--timings", timings, "-o", npy)
    assert proc.returncode == 0, proc.stderr
    img = np.load(npy)
    shader = Shader.load(str(disk))
    ref = shader.render((40, 30), {"radius": 0.3, "center": [0.4, 0.6]})
    assert img.shape == (30, 40, 3) and mismatch_fraction(img, ref) <= MAX_EDGE_FRACTION
    assert '"frames": 3' in timings.read_text()


def test_export_replaces_a_previous_header_and_version(tmp_path):
    src = (HEADER_MARK + "old.adsl\n// Parameter values:\n//   float a = 1.0;\n\n#version 300 es\n"
           "// mine\nvoid mainImage(out vec4 c, in vec2 p) { c = vec4(1.0); }\n")
    path = write(tmp_path, "h.glsl", src)
    out = export_glsl(Shader.load(str(path)))
    assert out.count(HEADER_MARK) == 1 and "old.adsl" not in out and "#version" not in out
    assert body(out) == "// mine\nvoid mainImage(out vec4 c, in vec2 p) { c = vec4(1.0); }\n"


IDIOMS = """// Shadertoy idioms: macros taking int arguments, #if HW_PERFORMANCE, structs,
// int loop counters in conditions, float loops, int % and mainImage(out vec4 O, vec2 U)
#define R iResolution
#define S(a, b, t) smoothstep(a, b, t)
#define T (iTime * 2)
#if HW_PERFORMANCE == 0
#define STEPS 4
#else
#define STEPS 8
#endif
const float EPS = 1e-3;
float gScale = 1.0;   // a mutable global

struct Ray { vec3 o; vec3 d; };

mat2 rot(float a) { float c = cos(a), s = sin(a); return mat2(c, s, -s, c); }

float sdf(vec3 p) {
    p.xz *= rot(0.3);
    return length(p) - 1;
}

void mainImage(out vec4 O, vec2 U) {
    vec2 uv = (2. * U - R.xy) / R.y;
    uv *= mat2(vec4(1, 0, 0, 1));
    Ray ray = Ray(vec3(0, 0, -3), normalize(vec3(uv, 1)));
    float t = 0.;
    int hits = 0;
    for (int i = 0; i++ < STEPS * 4;) {
        float d = sdf(ray.o + ray.d * t);
        if (d < EPS) { hits++; break; }
        t += d * gScale;
    }
    float k = 0.;
    for (float i = 0.; i < 1.; i += .25) k += i;
    int m = 7 % 3;
    float a = atan(uv.y, uv.x) + T * 0.0;
    O = vec4(S(0., 1., t / 5), hits, m * 0.5 + k * 0.1 + a * 0.0, 1);
    O.rgb = O.rgb * 1;
}
"""


def test_shadertoy_idioms_export_strictly(tmp_path):
    path = write(tmp_path, "idioms.glsl", IDIOMS)
    shader = Shader.load(str(path))
    out = export_glsl(shader)
    check_strict(out)
    code = body(out)
    assert "#define T (iTime * 2.0)" in code             # int literal in a macro body
    assert "S(0., 1., t / 5.0)" in code                  # int literal in a macro argument
    assert "return length(p) - 1.0;" in code
    assert "float(m) * 0.5" in code
    assert "#if HW_PERFORMANCE == 0" in code
    for size in SIZES:
        assert mismatch_fraction(shader.render(size), render_gl(shader, size)) <= MAX_EDGE_FRACTION


def test_export_drops_the_init_in_clause():
    """``init in [LO, HI]`` (where restarts start) is not GLSL: the export
    drops it with the range, and the result compiles as GLSL ES 3.00."""
    src = ("param vec2  center = vec2(0.5, 0.5) in [0.0, 1.0] init in [0.3, 0.7];\n"
           "param float radius = 0.25 in [0.02, 0.6]  init in [0.2, 0.3] ;  // kept comment\n"
           "param vec3  fill   = vec3(0.9, 0.2, 0.1) init in [0.0, 1.0];\n"
           "void mainImage(out vec4 fragColor, in vec2 fragCoord) {\n"
           "    vec2 uv = fragCoord / iResolution.y;\n"
           "    float init = 1.0;\n"
           "    fragColor = vec4(length(uv - center) < radius ? fill : vec3(init), 1.0);\n"
           "}\n")
    shader = Shader.from_source(src, "steered.adsl")
    for vec in (None, perturbed(shader, 1)):
        code = body(export_glsl(shader, vec))
        assert " in [" not in code and "init in" not in code
        assert re.search(r"^const float radius = [0-9.]+ ;  // kept comment$", code, re.M)
        assert re.search(r"^const vec3  fill   = vec3\([^;]*\);$", code, re.M)
        check_strict(export_glsl(shader, vec))
    assert "init in" not in export_glsl(shader, uniforms=True)
