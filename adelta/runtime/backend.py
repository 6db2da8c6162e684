"""The evaluation backends' one protocol: inputs, the calls, and the lookup.

A backend evaluates an IR program over a ``width`` x ``height`` pixel grid:

    backend.evaluate(program, width, height, inputs, dtype=np.float32,
                     outputs=None, reduce=False) -> {output name: array}

Arrays are ``[y, x]`` with ``y = 0`` the bottom row (Shadertoy's
``fragCoord``), for every backend and in both directions (the seed planes of
``inputs.seeds`` as much as the outputs); ``reduce=True`` returns each
output summed over the image instead (a float).  ``input_array(shape,
dtype)`` gives an array to fill and pass as an input (a backend may keep it
aligned for its kernels).

Pictures (files, the user's arrays, targets, gradient seeds and maps) are
top row first.  The two orders meet in one place, the pair below:
:func:`to_image` (backend planes -> a picture) and :func:`from_image` (a
picture -> backend planes); everyone above the backends goes through them,
most through ``adelta.runtime.evaluator.Evaluator`` (what
``Shader.evaluator`` gives).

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

__all__ = ["EvalInputs", "Backend", "get_backend", "default_backend", "BACKENDS", "to_image", "from_image"]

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


def to_image(planes, dtype=None) -> np.ndarray:
    """The picture of backend planes: one array, bottom row first (an HxW
    plane, or HxWxN rows as OpenGL reads them back), as the same top row
    first; a list of N HxW planes as HxWxN (pixel-interleaved).

    The flip costs no copy where it can: one array comes back as a
    reversed view; N planes of one dtype, evenly spaced in one allocation
    (as the OpenCL runtime allocates its outputs), as a strided view of
    that block.  Otherwise (or to change the dtype to ``dtype``) it is one
    copy, the flip and the interleave together."""
    if not isinstance(planes, (list, tuple)):
        plane = planes[::-1]
        return plane if dtype is None or plane.dtype == dtype else plane.astype(dtype)
    first = planes[0]
    h, w = first.shape
    dtype = first.dtype if dtype is None else np.dtype(dtype)
    if h and w and first.dtype == dtype and all(
            p.shape == (h, w) and p.dtype == dtype and p.flags.c_contiguous for p in planes):
        starts = [p.__array_interface__["data"][0] for p in planes]
        step = starts[1] - starts[0] if len(planes) > 1 else first.nbytes
        base = first.base
        if step > 0 and step % first.itemsize == 0 and base is not None and \
                all(p.base is base for p in planes) and \
                all(b - a == step for a, b in zip(starts, starts[1:])):
            return np.lib.stride_tricks.as_strided(
                first[::-1], shape=(h, w, len(planes)),
                strides=(-w * first.itemsize, first.itemsize, step))
    img = np.empty((h, w, len(planes)), dtype=dtype)
    for k, p in enumerate(planes):
        img[:, :, k] = p[::-1]
    return img


def from_image(image, out=None, dtype=np.float32):
    """Backend planes (bottom row first) of a picture (top row first): an
    HxW array gives one plane, an HxWxN array a list of N.  With ``out``
    (a plane or a list of them, e.g. from ``input_array``) the values are
    written there, the flip in the copy; otherwise new ``dtype`` arrays."""
    image = np.asarray(image)
    if image.ndim == 2:
        if out is None:
            return np.ascontiguousarray(image[::-1]).astype(dtype, copy=False)
        np.copyto(out, image[::-1], casting="same_kind")
        return out
    n = image.shape[2]
    if out is None:
        return [np.ascontiguousarray(image[::-1, :, k]).astype(dtype, copy=False) for k in range(n)]
    for k in range(n):
        np.copyto(out[k], image[::-1, :, k], casting="same_kind")
    return list(out)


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
