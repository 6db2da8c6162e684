"""adelta.source (positions, edits, the literal writer) and the one rule by
which the GLSL export and fitted.adsl write values into initialisers."""

import numpy as np
import pytest

from adelta.api import Shader
from adelta.diagnostics import Span
from adelta.source import SourceText, glsl_float
from adelta.translate.fitted import fitted_source
from adelta.translate.glsl_export import export_glsl

SRC = ("param vec2 c = vec2(0.50, -0.5);  // centre\n"
       "param float r = 0.250 in [0.0, 1.0];\n"
       "param vec3 k[2] = vec3[2](vec3(1.0), vec3(0.1, 0.2, 0.3)) in [0.0, 1.0];\n"
       "void mainImage(out vec4 o, in vec2 f) { o = vec4(k[0] * r + k[1] * c.x, 1.0); }\n")


def test_offsets_and_spans_follow_the_parser_positions():
    tx = SourceText("ab\ncde\n\nf")
    assert tx.off(1, 1) == 0 and tx.off(2, 2) == 4 and tx.off(4, 1) == 8
    assert tx.off(9, 1) == len(tx.text) and tx.off(0, 5) == 0
    assert tx.span(Span(None, 2, 1, 2, 4)) == (3, 6)
    assert tx.line_of(4) == 2 and tx.line_start(4) == 3 and tx.line_end(4) == 6


def test_splice_applies_edits_in_offset_order_and_refuses_overlaps():
    tx = SourceText("0123456789")
    assert tx.splice([(7, 8, "x"), (2, 4, ""), (5, 5, "<"), (5, 5, ">")]) == "014<>56x89"
    with pytest.raises(ValueError):
        tx.splice([(2, 5, "a"), (4, 6, "b")])


def test_fitted_adsl_and_the_export_write_a_value_alike():
    shader = Shader.from_source(SRC, "t.adsl")
    vec = shader.layout.init_vector().copy()
    vec[shader.layout.component("c.y")] = 1e-6
    fitted = fitted_source(shader, vec).splitlines()
    glsl = export_glsl(shader, vec)
    # an unchanged literal keeps its spelling in both; a changed one is written by glsl_float
    assert fitted[0] == f"param vec2 c = vec2(0.50, {glsl_float(1e-6)});  // centre"
    assert f"const vec2 c = vec2(0.50, {glsl_float(1e-6)});  // centre" in glsl
    assert fitted[1] == "param float r = 0.250 in [0.0, 1.0];"
    assert "const float r = 0.250;" in glsl
    # a splat whose components stay equal stays a splat
    assert "vec3[2](vec3(1.0), vec3(0.1, 0.2, 0.3))" in fitted[2]
    again = Shader.from_source("\n".join(fitted) + "\n", "t.adsl")
    assert np.array_equal(again.layout.init_vector(), vec)
