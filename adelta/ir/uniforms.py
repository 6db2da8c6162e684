"""The Shadertoy uniforms, listed once.

Every layer that knows them reads this table: the elaborator (their types
and the IR leaves of their components, ``adelta.sema.lower``; the texture
uniforms it refuses, ``TEXTURES``), the values a
render gives them (``values``: ``Shader.uniforms``, every backend), and the
GL prologue and uniform values of the exported GLSL's renderer
(``adelta.runtime.gl``).  A component is one scalar leaf of the IR,
``Op.UNIFORM`` with the component's name (``iResolution.x``); a uniform a
render does not set reads as 0.
"""

from __future__ import annotations

from dataclasses import dataclass

FRAME_RATE = 60.0


@dataclass(frozen=True)
class Uniform:
    name: str
    glsl_type: str               # "float", "int", "vec3", "vec4"
    components: tuple[str, ...]  # the IR leaves' names, in order
    kind: str                    # the components' IR type: "f" or "i"


def _vector(name: str, glsl_type: str, n: int) -> Uniform:
    return Uniform(name, glsl_type, tuple(f"{name}.{c}" for c in "xyzw"[:n]), "f")


SHADERTOY: tuple[Uniform, ...] = (
    _vector("iResolution", "vec3", 3),
    Uniform("iTime", "float", ("iTime",), "f"),
    Uniform("iTimeDelta", "float", ("iTimeDelta",), "f"),
    Uniform("iFrameRate", "float", ("iFrameRate",), "f"),
    Uniform("iFrame", "int", ("iFrame",), "i"),
    _vector("iMouse", "vec4", 4),
    _vector("iDate", "vec4", 4),
    Uniform("iSampleRate", "float", ("iSampleRate",), "f"),
)
BY_NAME = {u.name: u for u in SHADERTOY}

# The texture uniforms, what the elaborator calls each when it refuses it
# by name (the language has no textures); the arrays among them are
# declared in the GL prologue for pasted Shadertoy code that names them.
TEXTURES = {
    **{f"iChannel{i}": "texture channels (iChannel0..3)" for i in range(4)},
    "iChannelResolution": "texture channels (iChannelResolution)",
    "iChannelTime": "texture channels (iChannelTime)",
}
TEXTURE_DECLARATIONS = ("uniform float iChannelTime[4];", "uniform vec3 iChannelResolution[4];")


def values(width: int, height: int, time: float = 0.0) -> dict[str, float]:
    """The components a render sets (``iResolution`` from the image size,
    ``iTime``, the first frame at FRAME_RATE); the mouse, the date and the
    sample rate stay 0."""
    return {"iResolution.x": float(width), "iResolution.y": float(height), "iResolution.z": 1.0,
            "iTime": float(time), "iFrame": 0, "iTimeDelta": 1.0 / FRAME_RATE, "iFrameRate": FRAME_RATE}


def glsl_values(width: int, height: int, time: float = 0.0) -> dict:
    """Every uniform's value as a GL program takes it: a number or a tuple
    per uniform (ints for ``int`` uniforms), the unset components 0."""
    comp = values(width, height, time)
    out = {}
    for u in SHADERTOY:
        vals = [comp.get(c, 0) for c in u.components]
        vals = [int(v) for v in vals] if u.kind == "i" else [float(v) for v in vals]
        out[u.name] = vals[0] if len(vals) == 1 else tuple(vals)
    return out


def glsl_declarations() -> str:
    """The ``uniform`` lines of a Shadertoy-compatible GLSL prologue."""
    lines = [f"uniform {u.glsl_type} {u.name};" for u in SHADERTOY] + list(TEXTURE_DECLARATIONS)
    return "\n".join(lines) + "\n"
