"""The evaluation backends' one protocol: inputs, the calls, and the lookup.

A backend evaluates an IR program over a ``width`` x ``height`` pixel grid:

    backend.evaluate(program, width, height, inputs, dtype=np.float32,
                     outputs=None, reduce=False) -> {output name: array}

Arrays are ``[y, x]`` with ``y = 0`` the bottom row (Shadertoy's
``fragCoord``), for every backend and in both directions (the seed planes of
``inputs.seeds`` as much as the outputs); ``reduce=True`` returns each
output summed over the image instead (a float).  ``input_array(shape,
dtype)`` gives an array to fill and pass as an input (a backend may keep it
aligned for its kernels).  Images turn top-row-first only in
``adelta.api`` (files and the user's arrays).

Backends: ``numpy`` (the reference interpreter, ``adelta.runtime.numpy``)
and ``opencl`` (``adelta.runtime.opencl``, kernels on PoCL), made once per
process by :func:`get_backend`; the ``gl`` path of ``Shader.render`` renders
the exported GLSL instead and is not an IR backend.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from adelta.diagnostics import AdeltaError

__all__ = ["EvalInputs", "Backend", "get_backend", "default_backend", "BACKENDS"]

BACKENDS = ("opencl", "numpy")


@dataclass
class EvalInputs:
    """Everything a program reads besides pixel coordinates."""

    params: np.ndarray
    uniforms: dict[str, float] = field(default_factory=dict)
    scales: np.ndarray | None = None  # random-variable scale per component
    seed: int = 0
    iteration: int = 0
    # dL/d(output channel) per image pixel, [y, x] bottom row first.
    seeds: dict[str, np.ndarray] = field(default_factory=dict)


class Backend(Protocol):
    name: str

    def evaluate(self, program, width: int, height: int, inputs: EvalInputs, dtype=np.float32,
                 outputs=None, reduce: bool = False) -> dict: ...

    def input_array(self, shape, dtype=np.float32) -> np.ndarray: ...


_MADE: dict[str, Backend] = {}


def get_backend(name: str) -> Backend:
    """The evaluation backend by name: 'numpy' (reference) or 'opencl'."""
    if name in _MADE:
        return _MADE[name]
    if name == "numpy":
        from adelta.runtime.numpy import NumpyBackend
        backend = NumpyBackend()
    elif name == "opencl":
        from adelta.runtime.opencl import OpenCLRuntime
        backend = OpenCLRuntime()
    else:
        raise AdeltaError(f"unknown backend '{name}' (choose opencl or numpy)")
    _MADE[name] = backend
    return backend


def default_backend() -> str:
    """The backend a command uses when none is named: $ADELTA_BACKEND or opencl."""
    return os.environ.get("ADELTA_BACKEND", "opencl")
