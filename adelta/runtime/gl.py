"""Rendering the exported GLSL through OpenGL (``render --backend gl``).

``render_gl(shader_or_glsl, size, vec, time)`` renders what a user would
paste into Shadertoy: the Shadertoy GLSL from ``adelta.translate.glsl_export`` (or any
Shadertoy GLSL string) wrapped for desktop OpenGL:

    #version 330
    #define HW_PERFORMANCE 1   (Shadertoy's predefined macro, 1 as on a desktop)
    uniform vec3 iResolution; uniform float iTime; ... (all Shadertoy uniforms)
    <the exported GLSL>
    out vec4 adelta_FragColor;
    void main() { mainImage(adelta_FragColor, gl_FragCoord.xy); }

drawn as one full-screen triangle into a float32 framebuffer on a headless
moderngl context (EGL: Mesa llvmpipe on a machine without a GPU, created
once per process and reused) and read back as float RGB: an HxWx3 float32
array, top row first, like ``Shader.render`` (a view of the rows in reverse
order: no flip copy).

Strictness.  Desktop GLSL 3.30 accepts implicit int-to-float conversions that
GLSL ES 3.00 (Shadertoy, WebGL2) rejects.  Mesa's desktop GL 4.5 context
also compiles ``#version 300 es`` shaders (ARB_ES3_compatibility), with the
ES rules, so every program is also compiled once as

    #version 300 es
    precision highp float; precision highp int;
    <the same uniforms, GLSL and main>

(``strict=True``, the default; ``check_strict(glsl)`` does only this).  A
failure there is an ``AdeltaError`` saying the code is not strict GLSL ES.

Errors.  A GL compiler error is an ``AdeltaError`` located at the ``.adsl``
line the failing GLSL line came from (through the export's line map), with
the GL info log in its notes.  A machine without EGL/libGL gets a plain
``AdeltaError`` naming the packages to install.

Compiled programs are cached by GLSL text and framebuffers by size.
``gl_frames`` does the export, compile and set-up once and returns a
``GLFrames`` whose ``render()`` is one frame of a minimal GL loop (draw,
read back float RGB into a new array); ``render --repeat --timings`` and
``benchmarks/bench_backends.py`` time exactly that, with the context kept
current across the frames (making it current and releasing it again costs
0.1-0.2 ms a frame on llvmpipe).
"""

from __future__ import annotations

import contextlib
import re
from collections import OrderedDict

import numpy as np

from adelta.diagnostics import AdeltaError, Diagnostic, SourceFile, Span
from adelta.ir.uniforms import glsl_declarations, glsl_values
from adelta.runtime.backend import to_image

__all__ = ["render_gl", "gl_frames", "GLFrames", "check_strict", "gl_context", "wrap_desktop", "wrap_es",
           "GLRenderer", "INSTALL_HINT"]

INSTALL_HINT = "apt-get install libegl1 libgl1"

UNIFORM_DECLS = "#define HW_PERFORMANCE 1\n" + glsl_declarations()

MAIN = """
out vec4 adelta_FragColor;
void main() { mainImage(adelta_FragColor, gl_FragCoord.xy); }
"""

DESKTOP_PROLOGUE = "#version 330\n" + UNIFORM_DECLS
ES_PROLOGUE = "#version 300 es\nprecision highp float;\nprecision highp int;\n" + UNIFORM_DECLS

VERTEX_DESKTOP = """#version 330
in vec2 in_pos;
void main() { gl_Position = vec4(in_pos, 0.0, 1.0); }
"""
VERTEX_ES = """#version 300 es
in vec2 in_pos;
void main() { gl_Position = vec4(in_pos, 0.0, 1.0); }
"""


def wrap_desktop(glsl: str) -> str:
    return DESKTOP_PROLOGUE + glsl + ("" if glsl.endswith("\n") else "\n") + MAIN


def wrap_es(glsl: str) -> str:
    return ES_PROLOGUE + glsl + ("" if glsl.endswith("\n") else "\n") + MAIN


# ------------------------------------------------------------------ context

_CTX = None


def gl_context():
    """The process's headless moderngl context (EGL), created on first use."""
    global _CTX
    if _CTX is not None:
        return _CTX
    try:
        import moderngl
    except ImportError as e:
        raise AdeltaError(f"the gl backend needs moderngl ({e}): pip install moderngl; "
                          f"and Mesa's EGL and GL: {INSTALL_HINT}") from None
    try:
        _CTX = moderngl.create_context(standalone=True, backend="egl")
    except Exception as e:  # moderngl/glcontext raise plain Exceptions
        raise AdeltaError(f"cannot create a headless OpenGL context through EGL ({e}); "
                          f"install Mesa's EGL and GL: {INSTALL_HINT}") from None
    return _CTX


# ------------------------------------------------------------------ errors

_LOG_LINE = re.compile(r"^\s*(\d+):(\d+)\((\d+)\):\s*(error|warning):\s*(.*)$")
# NVIDIA style "0(12) : error C0000: ..."
_LOG_LINE_NV = re.compile(r"^\s*(\d+)\((\d+)\)\s*:\s*(error|warning)\s*\w*:\s*(.*)$")


def _first_error(log: str):
    for line in log.splitlines():
        m = _LOG_LINE.match(line)
        if m and m.group(4) == "error":
            return int(m.group(2)), int(m.group(3)), m.group(5)
        m = _LOG_LINE_NV.match(line)
        if m and m.group(3) == "error":
            return int(m.group(2)), 0, m.group(4)
    return None


def _compile_error(exc: Exception, glsl: str, prologue: str, export, what: str) -> AdeltaError:
    log = str(exc)
    cleaned = "\n".join(line for line in log.splitlines()
                        if line.strip() and not set(line.strip()) <= {"="}
                        and line.strip() not in ("GLSL Compiler failed", "fragment_shader", "vertex_shader"))
    first = _first_error(log)
    skip = prologue.count("\n")
    notes = []
    if first is None:
        span = Span(export.source if export is not None else SourceFile("<glsl>", glsl), 0, 0)
        return AdeltaError(Diagnostic(span, f"{what}: {cleaned or log}"))
    gl_line, gl_col, message = first
    out_line = gl_line - skip
    glsl_lines = glsl.splitlines()
    out_text = glsl_lines[out_line - 1] if 1 <= out_line <= len(glsl_lines) else ""
    if export is not None:
        src_line = export.source_line(out_line)
        source = export.source
        notes.append(f"line {out_line} of the exported GLSL: {out_text.strip()}")
    else:
        src_line = out_line if 1 <= out_line <= len(glsl_lines) else None
        source = SourceFile("<glsl>", glsl)
    # Mesa's columns are not reliable enough to underline a token: point at
    # the start of the statement on that line.
    col = 1
    if src_line is not None:
        text = source.line_text(src_line)
        col = len(text) - len(text.lstrip()) + 1 if text.strip() else 1
    notes.append("GL info log (lines of the wrapped shader; the GLSL starts at line "
                 f"{skip + 1}):\n" + "\n".join("    " + ln for ln in cleaned.splitlines()))
    span = Span(source, src_line, col) if src_line else Span(source, 0, 0)
    return AdeltaError(Diagnostic(span, f"{what}: {message}", notes=notes))


# ------------------------------------------------------------------ renderer

class GLRenderer:
    """Programs, framebuffers and the one vertex buffer on the shared
    context, each made once and reused (``builds`` counts what was made);
    the least recently used are released beyond these counts."""

    MAX_PROGRAMS = 32
    MAX_FRAMEBUFFERS = 8

    def __init__(self):
        self.ctx = gl_context()
        self.programs: OrderedDict[str, tuple] = OrderedDict()
        self.fbos: dict[tuple[int, int], object] = {}
        self.strict_ok: set[str] = set()
        self.held = 0            # > 0 while ``current()`` has our context current
        self.bound: dict = {}    # program -> the GLFrames whose uniforms it holds
        self.builds = {"program": 0, "framebuffer": 0}
        with self.current():
            self.vbo = self.ctx.buffer(np.array([-1.0, -1.0, 3.0, -1.0, -1.0, 3.0], dtype="f4").tobytes())

    @contextlib.contextmanager
    def current(self):
        """Our context current for the block: another GL context in the
        process (a test's, a user's) may be current and is restored after.
        Nested uses do not switch again (a held context costs nothing a
        frame: ``GLFrames`` as a context manager)."""
        if self.held:
            yield
            return
        with self.ctx:
            self.held += 1
            try:
                yield
            finally:
                self.held -= 1

    def check_strict(self, glsl: str, export=None):
        if glsl in self.strict_ok:
            return
        with self.current():
            try:
                prog = self.ctx.program(vertex_shader=VERTEX_ES, fragment_shader=wrap_es(glsl))
            except Exception as e:
                raise _compile_error(e, glsl, ES_PROLOGUE, export,
                                     "not strict GLSL ES 3.00 (Shadertoy would reject it)") from None
            self.builds["program"] += 1
            prog.release()
        self.strict_ok.add(glsl)

    def program(self, glsl: str, export=None, strict: bool = True):
        hit = self.programs.get(glsl)
        if hit is not None:
            self.programs.move_to_end(glsl)
            return hit
        with self.current():
            try:
                prog = self.ctx.program(vertex_shader=VERTEX_DESKTOP, fragment_shader=wrap_desktop(glsl))
            except Exception as e:
                raise _compile_error(e, glsl, DESKTOP_PROLOGUE, export, "GLSL compile error") from None
            self.builds["program"] += 1
            if strict:
                self.check_strict(glsl, export)
            vao = self.ctx.vertex_array(prog, [(self.vbo, "2f", "in_pos")])
            self.programs[glsl] = (prog, vao)
            while len(self.programs) > self.MAX_PROGRAMS:
                _, (old_prog, old_vao) = self.programs.popitem(last=False)
                self.bound.pop(old_prog, None)
                old_vao.release()
                old_prog.release()
        return prog, vao

    def fbo(self, w: int, h: int):
        """A float32 framebuffer of ``w`` x ``h``: RGB where the driver
        renders to RGB32F (Mesa does; GL 3.3 does not require it), RGBA
        otherwise; read back as RGB either way."""
        fbo = self.fbos.get((w, h))
        if fbo is None:
            with self.current():
                fbo = None
                for components in (3, 4):
                    tex = self.ctx.texture((w, h), components, dtype="f4")
                    try:
                        fbo = self.ctx.framebuffer(color_attachments=[tex])
                        break
                    except Exception:  # moderngl: "the framebuffer is not complete"
                        tex.release()
                        if components == 4:
                            raise
                self.builds["framebuffer"] += 1
                self.fbos[(w, h)] = fbo
                while len(self.fbos) > self.MAX_FRAMEBUFFERS:
                    old = self.fbos.pop(next(iter(self.fbos)))
                    for att in old.color_attachments:
                        att.release()
                    old.release()
        return fbo


class GLFrames:
    """Frames of one compiled program at one size and one set of uniform
    values: the lean per-frame path of ``render_gl``, ``render --backend gl
    --repeat`` and ``benchmarks/bench_backends.py``.  A frame is what a
    minimal GL loop does: bind the framebuffer, draw one triangle, read the
    float RGB back into a new array; it is returned top row first as a view
    (``adelta.runtime.backend.to_image``, no flip copy).  Uniforms are set again only when another ``GLFrames``
    used the same program since.  The program and framebuffer are looked up
    in the renderer's caches each frame (a dictionary hit), so a frame after
    either was evicted rebuilds it instead of drawing with a released one.
    Used as a context manager, it keeps the context current across the
    frames in the block."""

    def __init__(self, r: GLRenderer, glsl: str, export, strict: bool, size, uniforms: dict,
                 params: dict | None = None):
        self.r, self.glsl, self.export, self.strict = r, glsl, export, strict
        self.w, self.h = size
        self.uniforms, self.params = uniforms, params or {}
        self.prog, self.vao = r.program(glsl, export, strict)
        self._values = self._uniform_values()
        r.fbo(self.w, self.h)
        self._stack: list = []

    def _uniform_values(self) -> list:
        prog = self.prog
        values = [(prog[name], value) for name, value in self.uniforms.items() if name in prog]
        for name, flat in self.params.items():
            if name in prog:
                u = prog[name]
                values.append((u, np.asarray(flat, dtype="f4")[:u.array_length * u.dimension].tobytes()))
        return values

    def __enter__(self) -> "GLFrames":
        stack = contextlib.ExitStack()
        stack.enter_context(self.r.current())
        self._stack.append(stack)
        return self

    def __exit__(self, *exc) -> None:
        self._stack.pop().close()

    def render(self) -> np.ndarray:
        """One frame: HxWx3 float32, top row first."""
        if self.r.held:
            return self._frame()
        with self.r.current():
            return self._frame()

    def _frame(self) -> np.ndarray:
        r = self.r
        prog, vao = r.program(self.glsl, self.export, self.strict)
        if prog is not self.prog:   # evicted and rebuilt since
            self.prog, self.vao = prog, vao
            self._values = self._uniform_values()
        if r.bound.get(prog) is not self:
            for u, value in self._values:
                if isinstance(value, bytes):
                    u.write(value)
                else:
                    u.value = value
            r.bound[prog] = self
        fbo = r.fbo(self.w, self.h)
        fbo.use()
        r.ctx.viewport = (0, 0, self.w, self.h)
        vao.render(vertices=3)
        img = np.empty((self.h, self.w, 3), dtype=np.float32)
        fbo.read_into(img, components=3, dtype="f4")   # rows bottom first, as GL stores them
        return to_image(img)


_RENDERER: GLRenderer | None = None
_EXPORTS: OrderedDict = OrderedDict()


def renderer() -> GLRenderer:
    global _RENDERER
    if _RENDERER is None:
        _RENDERER = GLRenderer()
    return _RENDERER


def _export_for(shader, vec, uniforms: bool, pruned):
    from adelta.translate.glsl_export import build_export
    values = np.asarray(shader.values(vec), dtype=np.float64)
    key = (id(shader), values.tobytes() if not uniforms else b"", uniforms, tuple(sorted(pruned)))
    hit = _EXPORTS.get(key)
    if hit is not None and hit[0] is shader:
        return hit[1], values
    export = build_export(shader, values, uniforms=uniforms, pruned=pruned)
    _EXPORTS[key] = (shader, export)
    while len(_EXPORTS) > 64:
        _EXPORTS.popitem(last=False)
    return export, values


def shadertoy_uniforms(w: int, h: int, time: float = 0.0) -> dict:
    """The Shadertoy uniforms' values (those the other backends get,
    ``adelta.ir.uniforms``; the mouse, date and sample rate zero)."""
    return glsl_values(w, h, time)


def gl_frames(shader_or_glsl, size, vec=None, time: float = 0.0, *, uniforms: bool = False,
              strict: bool = True, pruned=()) -> GLFrames:
    """The ``GLFrames`` of a Shader's GLSL export (or a Shadertoy GLSL
    string) at ``size = (width, height)``; arguments as ``render_gl``.  The
    export, the compile and the framebuffer happen here, once."""
    w, h = int(size[0]), int(size[1])
    if w <= 0 or h <= 0:
        raise AdeltaError(f"bad size {w}x{h}")
    r = renderer()
    params = None
    if isinstance(shader_or_glsl, str):
        export = None
        glsl = shader_or_glsl
    else:
        shader = shader_or_glsl
        export, values = _export_for(shader, vec, uniforms, pruned)
        glsl = export.text
        if uniforms:
            params = {p.name: values[shader.layout.offsets[p.name]:shader.layout.offsets[p.name] + p.size]
                      for p in shader.params}
    return GLFrames(r, glsl, export, strict, (w, h), shadertoy_uniforms(w, h, time), params)


def render_gl(shader_or_glsl, size, vec=None, time: float = 0.0, *, uniforms: bool = False,
              strict: bool = True, pruned=()) -> np.ndarray:
    """Render a Shader's GLSL export (or a Shadertoy GLSL string) at
    ``size = (width, height)``: HxWx3 float32, top row first (a view).

    ``vec``: parameter values (flat vector, dict or None) for a Shader.
    ``uniforms=True`` exports the parameters as uniforms and sets them (one
    program for all values).  ``strict``: also compile as GLSL ES 3.00.
    ``pruned``: @prunable labels to drop from the export.  Repeated frames
    of one setting: ``gl_frames(...).render()``."""
    return gl_frames(shader_or_glsl, size, vec, time, uniforms=uniforms, strict=strict,
                     pruned=pruned).render()


def check_strict(glsl: str, export=None) -> None:
    """Raise AdeltaError unless ``glsl`` (Shadertoy GLSL) compiles as GLSL ES 3.00."""
    renderer().check_strict(glsl, export)
