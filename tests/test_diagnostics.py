"""Each diagnostic class through the command line: FILE:LINE:COL: error:
MESSAGE, the source line and a caret, exit status 2, no traceback."""

import re

import pytest

from adelta.cli import main

MAIN = "void mainImage(out vec4 fragColor, in vec2 fragCoord) {\n"


def run(tmp_path, capsys, text, name="bad.adsl", args=("info",), raw=False):
    path = tmp_path / name
    if raw:
        path.write_bytes(text)
    else:
        path.write_text(text)
    code = main([args[0], str(path), *args[1:]])
    err = capsys.readouterr().err
    return code, err, str(path)


CASES = [
    # (source, line, col, message regex)
    ("param float r = 0.5 in [0.0, 1.0];\n" + MAIN + "  fragColor = vec4(q);\n}\n",
     3, 20, r"unknown name 'q'"),
    ("param float r = 0.5;\n" + MAIN + "  vec3 c = vec2(1.0);\n  fragColor = vec4(c, 1.0);\n}\n",
     3, 12, r"initial value of 'c' has type vec2, expected vec3"),
    ("float f(float a, float b) { return a + b; }\n" + MAIN + "  fragColor = vec4(f(1.0));\n}\n",
     3, 20, r"'f' takes 2 arguments, got 1"),
    (MAIN + "  fragColor = texture(iChannel0, fragCoord);\n}\n",
     2, 15, r"texture\(\) is not supported"),
    ("float f(float x) { return g(x); }\nfloat g(float x) { return f(x); }\n" + MAIN
     + "  fragColor = vec4(f(1.0));\n}\n", 2, 27, r"recursion is not supported"),
    (MAIN + "  float t = fragCoord.x;\n  while (t < 10.0) { t += 0.0; }\n  fragColor = vec4(t);\n}\n",
     3, 3, r"trip count must be bounded by a compile-time constant"),
    ("param float radius = 0.5 in [0.0, 1.0];\n" + MAIN + "  radius = 0.2;\n  fragColor = vec4(radius);\n}\n",
     3, 3, r"cannot assign to parameter 'radius': parameters are read-only"),
    ("param vec2 c = 0.5;\n" + MAIN + "  fragColor = vec4(c, 0.0, 1.0);\n}\n",
     1, 16, r"initial value of parameter 'c' has type float, expected vec2"),
    ("param float r = 0.5 in [0.5, 0.5];\n" + MAIN + "  fragColor = vec4(r);\n}\n",
     1, 25, r"empty range"),
    ("param float r = 0.5 in [1.0, 0.0];\n" + MAIN + "  fragColor = vec4(r);\n}\n",
     1, 25, r"inverted range"),
    ("param float r = 0.5;\nparam float r = 0.2;\n" + MAIN + "  fragColor = vec4(r);\n}\n",
     2, 1, r"redefinition of 'r'"),
    ("param float r = 0.5;\nvoid main() { }\n", 1, 1, r"no mainImage function"),
    ("void mainImage(out vec3 c, in vec2 p) { c = vec3(1.0); }\n", 1, 1, r"mainImage has the wrong signature"),
    ("param float r = iTime;\n" + MAIN + "  fragColor = vec4(r);\n}\n", 1, 17, r"must be a constant expression"),
    (MAIN + "  fragColor = vec4(1.0) + vec3(1.0);\n}\n", 2, 15, r"operator '\+' cannot combine vec4 and vec3"),
    (MAIN + "  float x = 1.0 % 2.0;\n  fragColor = vec4(x);\n}\n", 2, 13, r"use mod\(\)"),
    (MAIN + "  switch (1) { default: break; }\n  fragColor = vec4(1.0);\n}\n", 2, 3, r"switch statements are not supported"),
    (MAIN + "  fragColor = vec4(1.0).xyzq;\n}\n", 2, 15, r"not a valid swizzle"),
    (MAIN + "  float a[3];\n  fragColor = vec4(a[3]);\n}\n", 3, 22, r"index 3 is out of range"),
    (MAIN + "  fragColor = vec4(foo(1.0));\n}\n", 2, 20, r"unknown function 'foo'"),
    (MAIN + "  fragColor = vec4(1.0);\n  @bogus { fragColor = vec4(0.0); }\n}\n", 3, 3, r"unknown annotation '@bogus'"),
    ("uniform float k;\n" + MAIN + "  fragColor = vec4(k);\n}\n", 1, 1, r"uniform declarations are not supported"),
]


@pytest.mark.parametrize("source,line,col,pattern", CASES, ids=[re.sub(r"\W+", "_", c[3])[:40] for c in CASES])
def test_located_error(tmp_path, capsys, source, line, col, pattern):
    code, err, path = run(tmp_path, capsys, source)
    assert code == 2, err
    first = err.splitlines()[0]
    m = re.match(r"(.+):(\d+):(\d+): error: (.*)", first)
    assert m, err
    assert m.group(1) == path
    assert re.search(pattern, m.group(4)), err
    assert (int(m.group(2)), int(m.group(3))) == (line, col), err
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) >= 3 and lines[2].strip().startswith("^"), err


@pytest.mark.parametrize("content,pattern", [
    (b"", r"empty"),
    (b"   \n// only a comment\n", r"empty"),
    (b"\x00\x01\x02binary\xff", r"(binary|UTF-8|text)"),
    (b"\xff\xfe\xfa not utf8", r"(UTF-8|text)"),
])
def test_bad_files(tmp_path, capsys, content, pattern):
    code, err, path = run(tmp_path, capsys, content, raw=True)
    assert code == 2
    assert err.startswith(path + ":")
    assert re.search(pattern, err), err
    assert "Traceback" not in err


def test_missing_file(tmp_path, capsys):
    code = main(["info", str(tmp_path / "nope.adsl")])
    err = capsys.readouterr().err
    assert code == 2 and "nope.adsl" in err and "Traceback" not in err


def test_syntax_error_is_located(tmp_path, capsys):
    code, err, path = run(tmp_path, capsys, MAIN + "  fragColor = vec4(1.0)\n}\n")
    assert code == 2
    assert re.match(re.escape(path) + r":\d+:\d+: error: .*';'", err), err


def test_bad_option_exits_2(tmp_path, capsys):
    p = tmp_path / "ok.adsl"
    p.write_text(MAIN + "  fragColor = vec4(1.0);\n}\n")
    assert main(["render", str(p), "--size", "10by10", "-o", str(tmp_path / "o.png")]) == 2
    assert "bad size" in capsys.readouterr().err
    assert main(["grad", str(p), "--size", "4x4", "--param", "nope", "-o", str(tmp_path / "g.npy")]) == 2
    assert "unknown parameter" in capsys.readouterr().err


@pytest.mark.parametrize("source,line,col,message", [
    ("param float r = 0.5 in [0.0, 1.0]\n" + MAIN + "  fragColor = vec4(r);\n}\n", 1, 34, "expected ';' before 'void'"),
    ("param float r = 0.5;\n" + MAIN + "  float x = r * 2.0\n  fragColor = vec4(x);\n}\n", 3, 20,
     "expected ';' after expression"),
    ("param float r = 0.5;\n" + MAIN + "  float x;\n  x = r   // a comment\n\n  fragColor = vec4(x);\n}\n", 4, 8,
     "expected ';' after expression"),
])
def test_missing_semicolon_is_located_after_the_previous_token(tmp_path, capsys, source, line, col, message):
    code, err, path = run(tmp_path, capsys, source)
    assert code == 2, err
    assert err.startswith(f"{path}:{line}:{col}: error: {message}"), err


def test_a_whole_vector_where_a_component_is_wanted_lists_the_components(tmp_path, capsys):
    p = tmp_path / "ok.adsl"
    p.write_text("param vec2 center = vec2(0.5) in [0.0, 1.0];\n" + MAIN
                 + "  fragColor = vec4(center, 0.0, 1.0);\n}\n")
    code = main(["grad", str(p), "--size", "4x4", "--param", "center", "-o", str(tmp_path / "g.npy")])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "not a component of parameter 'center'" not in err, err
    assert "'center' is a vec2" in err and "center.x, center.y" in err, err


def test_info_warns_about_an_initial_value_outside_its_range(tmp_path, capsys):
    code, err, path = run(tmp_path, capsys, "param float r = 1.5 in [0.0, 1.0];\nparam vec2 c = vec2(0.5, -2.0) "
                          "in [0.0, 1.0];\nparam float ok = 0.5 in [0.0, 1.0];\n" + MAIN
                          + "  fragColor = vec4(r + c.x + ok);\n}\n")
    assert code == 0, err
    lines = [ln for ln in err.splitlines() if ": warning: " in ln]
    assert len(lines) == 2, err
    assert lines[0].startswith(f"{path}:1:17: warning: ") and "'r'" in lines[0] and "[0.0, 1.0]" in lines[0], err
    assert lines[1].startswith(f"{path}:2:16: warning: ") and "c.y = -2.0" in lines[1], err
    assert "'ok'" not in err
