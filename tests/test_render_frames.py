"""The render path that `render --repeat --timings` and the benchmarks time
(issue 20, item 19): one call, ``Shader.frames(...).render``, for both; and
a GL frame that does what a minimal GL loop does, nothing more.  No
timings: the tests count calls, builds, context switches and copies."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import moderngl
import numpy as np
import pytest

from adelta import api
from adelta.api import Shader
from adelta.cli import main
from adelta.runtime import gl as glmod

ROOT = Path(__file__).resolve().parents[1]
SIZE = (24, 16)


def _bench_backends():
    spec = importlib.util.spec_from_file_location("bench_backends", ROOT / "benchmarks" / "bench_backends.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def frame_calls(monkeypatch):
    """Counts of ``Frames.render`` (numpy, OpenCL) and ``GLFrames.render``."""
    calls = {"frames": 0, "gl": 0}

    def counting(cls, key):
        original = cls.render

        def render(self):
            calls[key] += 1
            return original(self)
        monkeypatch.setattr(cls, "render", render)
    counting(api.Frames, "frames")
    counting(glmod.GLFrames, "gl")
    return calls


@pytest.mark.parametrize("backend, key", [("numpy", "frames"), ("opencl", "frames"), ("gl", "gl")])
def test_render_command_times_the_frames_the_benchmark_times(tmp_path, frame_calls, backend, key):
    status = main(["render", str(ROOT / "corpus" / "star.adsl"), "--size", "24x16", "--backend", backend,
                   "--repeat", "3", "--timings", str(tmp_path / "t.json"), "-o", str(tmp_path / "x.png")])
    assert status == 0
    assert frame_calls[key] == 4                       # the warm-up and the three timed frames
    cases = _bench_backends().render_cases(Shader.load(str(ROOT / "corpus" / "star.adsl")), SIZE)
    bench_key = {"numpy": "np", "opencl": "cl", "gl": "gl"}[backend]
    before = dict(frame_calls)
    cases[bench_key]()
    assert frame_calls[key] == before[key] + 1         # the benchmark's case is the same call


class _Counts:
    """moderngl object creation, uniform writes and context switches."""

    def __init__(self, monkeypatch):
        self.made = 0
        self.uniforms = 0
        self.switches = 0
        for name in ("program", "texture", "framebuffer", "vertex_array", "buffer"):
            original = getattr(moderngl.Context, name)

            def made(ctx, *a, _original=original, **k):
                self.made += 1
                return _original(ctx, *a, **k)
            monkeypatch.setattr(moderngl.Context, name, made)
        value = moderngl.Uniform.value

        def set_value(u, v, _set=value.fset):
            self.uniforms += 1
            _set(u, v)
        monkeypatch.setattr(moderngl.Uniform, "value", property(value.fget, set_value))
        write = moderngl.Uniform.write

        def counted_write(u, data, _write=write):
            self.uniforms += 1
            _write(u, data)
        monkeypatch.setattr(moderngl.Uniform, "write", counted_write)
        enter = moderngl.Context.__enter__

        def counted_enter(ctx, _enter=enter):
            self.switches += 1
            return _enter(ctx)
        monkeypatch.setattr(moderngl.Context, "__enter__", counted_enter)


@pytest.mark.parametrize("uniforms", [False, True], ids=["constants", "uniforms"])
def test_gl_frames_build_nothing_and_set_no_uniforms_per_frame(monkeypatch, uniforms):
    shader = Shader.load(str(ROOT / "corpus" / "star.adsl"))
    frames = glmod.gl_frames(shader, SIZE, uniforms=uniforms)
    first = frames.render()
    counts = _Counts(monkeypatch)
    with frames:
        images = [frames.render() for _ in range(5)]
    assert counts.made == 0                            # no program, texture, framebuffer or buffer made
    assert counts.uniforms == 0                        # the program still holds this setting's uniforms
    assert counts.switches == 1                        # the context made current once for the block
    for img in images:
        np.testing.assert_array_equal(img, first)
    counts.switches = 0
    glmod.render_gl(shader, SIZE, uniforms=uniforms)   # the one-shot form reuses the compiled program
    assert counts.made == 0


def test_gl_frames_reset_uniforms_when_another_setting_used_the_program(monkeypatch):
    shader = Shader.load(str(ROOT / "corpus" / "star.adsl"))
    vec = shader.layout.init_vector()
    moved = vec.copy()
    moved[0] += 0.2                                    # center.x
    a = glmod.gl_frames(shader, SIZE, vec, uniforms=True)
    b = glmod.gl_frames(shader, SIZE, moved, uniforms=True)
    assert a.prog is b.prog                            # one program for every value
    first = a.render()
    counts = _Counts(monkeypatch)
    assert not np.array_equal(b.render(), first)
    assert counts.uniforms > 0                         # b's values written over a's
    np.testing.assert_array_equal(a.render(), first)


def test_gl_frame_is_the_readback_itself_not_a_flipped_copy():
    src = "void mainImage(out vec4 c, in vec2 p) { c = vec4(p / iResolution.xy, 0.25, 1.0); }"
    img = glmod.gl_frames(src, SIZE).render()
    w, h = SIZE
    assert img.shape == (h, w, 3) and img.dtype == np.float32
    base = img.base                                    # the array GL read the pixels into
    assert base is not None and base.base is None and base.flags.c_contiguous and base.shape == (h, w, 3)
    assert img.strides[0] < 0                          # top row first by a view
    np.testing.assert_allclose(img[0, :, 1], (h - 0.5) / h)  # the top row is gl_FragCoord.y = h - 0.5
    np.testing.assert_allclose(img[:, 0, 0], 0.5 / w)


def test_gl_frames_survive_eviction_of_their_program_and_framebuffer(monkeypatch):
    r = glmod.renderer()
    monkeypatch.setattr(r, "MAX_PROGRAMS", 1)
    monkeypatch.setattr(r, "MAX_FRAMEBUFFERS", 1)
    src = "void mainImage(out vec4 c, in vec2 p) { c = vec4(p / iResolution.xy, %s, 1.0); }"
    frames = glmod.gl_frames(src % "0.25", SIZE)
    first = frames.render()
    glmod.render_gl(src % "0.75", (5, 7))              # evicts (and releases) both of frames' objects
    builds = dict(r.builds)
    again = frames.render()                            # rebuilt, not drawn with released ones
    assert r.builds["program"] > builds["program"] and r.builds["framebuffer"] == builds["framebuffer"] + 1
    np.testing.assert_array_equal(again, first)


def test_every_shadertoy_uniform_reads_the_same_in_every_backend(tmp_path):
    """One table (``adelta.ir.uniforms``) gives the elaborator its types,
    the renders their values and the GL prologue its declarations: a shader
    that reads every uniform renders alike on numpy, OpenCL and GL."""
    from adelta.ir.uniforms import SHADERTOY
    src = ("void mainImage(out vec4 o, in vec2 f) {\n"
           "    o = vec4(iResolution.x / 100.0 + iTime, iTimeDelta * 30.0 + iFrameRate / 120.0,\n"
           "             float(iFrame) + iMouse.x + iMouse.w + iDate.y + iDate.w + iSampleRate + 0.25, 1.0);\n"
           "}\n")
    import re
    assert {u.name for u in SHADERTOY} <= set(re.findall(r"\bi[A-Z][A-Za-z]*", src))
    for u in SHADERTOY:
        assert f"uniform {u.glsl_type} {u.name};" in glmod.DESKTOP_PROLOGUE
    s = Shader.from_source(src, str(tmp_path / "u.adsl"))
    ref = s.render((8, 4), backend="numpy", time=0.25)
    assert np.allclose(ref[..., :3], [0.33, 1.0, 0.25], atol=1e-6)
    for backend in ("opencl", "gl"):
        np.testing.assert_allclose(s.render((8, 4), backend=backend, time=0.25), ref, atol=1.5 / 255)
