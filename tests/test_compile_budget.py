"""A compile budget that never hangs (issue 23, item 3): a program too large
to build as OpenCL kernels stops, before any build, with an error located
at the loop or function that built most of it and what to do; the front
end's own budget names that loop too.  No timings: the limits count IR
instructions and characters, the tests count builds."""

from __future__ import annotations

import pytest

from adelta.api import Shader
from adelta.diagnostics import AdeltaError
from adelta.runtime import kernel_cache
from adelta.runtime.opencl import shared_runtime

MAIN = "void mainImage(out vec4 fragColor, in vec2 fragCoord) {\n"


def dots(trips: int) -> str:
    """A loop of dot products (the issue's 256-iteration example), its loop
    on line 7."""
    return ("param vec2 center = vec2(0.5, 0.5) in [0.0, 1.0];\n"
            "param float radius = 0.25 in [0.02, 0.6];\n"
            "\n" + MAIN +
            "    vec2 uv = fragCoord / iResolution.y;\n"
            "    float acc = 0.0;\n"
            f"    for (int i = 0; i < {trips}; i++) {{\n"
            "        vec2 d = uv - center - vec2(float(i) * 0.001, 0.0);\n"
            f"        acc += dot(d, d) < radius * radius ? {1 / trips!r} : 0.0;\n"
            "    }\n"
            "    fragColor = vec4(vec3(acc), 1.0);\n}\n")


def test_a_gradient_too_large_to_build_names_the_loop_and_builds_nothing(tmp_path, monkeypatch):
    """(With the limit lowered, so that the test does not differentiate a
    program the size of the real limit's.)"""
    monkeypatch.setattr(kernel_cache, "MAX_KERNEL_INSTRUCTIONS", 20_000)
    path = tmp_path / "dots.adsl"
    path.write_text(dots(320))
    shader = Shader.load(str(path))
    assert len(shader.program) < kernel_cache.MAX_KERNEL_INSTRUCTIONS   # the render builds...
    runtime = shared_runtime()
    builds = runtime.builds
    with pytest.raises(AdeltaError) as info:                            # ...its gradient does not
        shader.grad((8, 8), "radius", backend="opencl")
    assert runtime.builds == builds
    error = info.value
    assert (error.span.path, error.span.line) == (str(path), 7)
    assert "too large to build as OpenCL kernels" in error.message
    assert "the loop at line 7 (320 iterations unrolled): reduce its trip count" in error.message
    assert "--backend numpy" in error.message


def test_kernels_past_the_opencl_size_limit_are_not_built(monkeypatch):
    shader = Shader.load("corpus/disk.adsl")
    runtime = shared_runtime()
    monkeypatch.setattr(kernel_cache, "MAX_KERNEL_CHARS", 1000)
    builds = runtime.builds
    with pytest.raises(AdeltaError, match=r"MB of OpenCL C .* over the 0.001 MB a program's kernels may have"):
        shader.render((8, 8), backend="opencl")
    assert runtime.builds == builds


def test_the_size_error_names_a_function_called_many_times(tmp_path, monkeypatch):
    path = tmp_path / "calls.adsl"
    path.write_text("float bump(vec2 p, float k) { return sin(p.x * k) * cos(p.y * k); }\n" + MAIN +
                    "    vec2 uv = fragCoord / iResolution.y;\n"
                    "    float acc = bump(uv, 1.0) + bump(uv, 2.0) + bump(uv, 3.0) + bump(uv, 4.0);\n"
                    "    fragColor = vec4(vec3(acc), 1.0);\n}\n")
    shader = Shader.load(str(path))
    monkeypatch.setattr(kernel_cache, "MAX_KERNEL_INSTRUCTIONS", 10)
    with pytest.raises(AdeltaError) as info:
        shader.render((8, 8), backend="opencl")
    assert info.value.span.line == 1
    assert "function 'bump' (4 calls inlined): call it fewer times" in info.value.message


def test_the_corpus_is_under_the_opencl_size_limit():
    """The largest program the corpus builds (the ray-marched TF logo's
    fitting gradient) with room to spare."""
    from adelta.ir.ops import Op
    from adelta.transform.gradient import Wrt
    shader = Shader.load("corpus/raymarch/tf_logo_march.adsl")
    rv = shader.random_variable_components
    wrt = [Wrt(Op.PARAM, i) for i in range(shader.layout.size)] + [Wrt(Op.SCALE, i) for i in rv]
    assert len(shader.gradient_program(wrt, "adelta", bool(rv))) < 0.8 * kernel_cache.MAX_KERNEL_INSTRUCTIONS


def test_the_front_end_budget_names_the_loop_that_builds_most(tmp_path):
    from adelta.parser import parse_file
    from adelta.sema.lower import elaborate
    path = tmp_path / "loops.adsl"
    path.write_text(MAIN + "  float x = 0.0;\n  for (int i = 0; i < 4000; i++)\n"
                    "    for (int j = 0; j < 4000; j++) x += fragCoord.x;\n  fragColor = vec4(x);\n}\n")
    with pytest.raises(AdeltaError) as info:
        elaborate(parse_file(str(path)))
    assert "exceeds the compile budget" in info.value.message
    assert "most of it comes from the loop at line 4" in info.value.message
    assert "reduce its trip count" in info.value.message
