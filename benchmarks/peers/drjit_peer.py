"""Dr.Jit (LLVM backend, ``drjit.llvm.ad``) transcriptions of the 2D
corpus shaders.

``make(name, theta, width, height)`` gives ``(render, grad)``:

* ``render()``: the image, HxWx3 float32, top row first, as a numpy array
  (traced, compiled once and then found in Dr.Jit's kernel cache on every
  call; ``dr.eval`` and the numpy conversion included);
* ``grad()``: the loss L = sum(R+G+B) and dL / d theta for all parameter
  components, ``(float, numpy vector)`` (``dr.backward`` of the same
  function; ``AllowNoGrad`` for celtic_knot, whose parameters are all
  geometric, so that nothing reaches them).

The parameters are ``dr.opaque`` scalars (kernel arguments, not literals
baked into the kernel: one kernel for all values, as adelta's).  The edges
are hard selects, so the gradient of every geometric parameter is zero: a
speed peer, not a method peer.

Needs an LLVM the Dr.Jit build can use: Debian 12's LLVM 15 fails
(``Cannot select ... fmaximum``); ``apt-get install libllvm19`` and
``DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1``.
"""

from __future__ import annotations

import types

import drjit as dr
import numpy as np
from drjit.llvm.ad import Array3f, Float, TensorXf, UInt32

from shaders import SHADERS

OPS = types.SimpleNamespace(
    sqrt=dr.sqrt, abs=dr.abs, floor=dr.floor, sin=dr.sin, cos=dr.cos,
    atan2=dr.atan2, maximum=dr.maximum, where=dr.select,
    const=lambda x: Float(x), logical_and=lambda a, b: a & b)

VERSION = f"Dr.Jit {dr.__version__} (LLVM backend, {dr.thread_count()} threads)"


def make(name: str, theta, width: int, height: int):
    shade, n = SHADERS[name]
    theta = [float(x) for x in np.asarray(theta, dtype=np.float32)]
    assert len(theta) == n, (name, len(theta), n)

    def coords():
        idx = dr.arange(UInt32, width * height)
        row = idx // width                       # row 0 is the top
        col = idx - row * width
        fx = Float(col) + 0.5
        fy = Float(height - 1 - row) + 0.5
        return fx / float(height), fy / float(height)

    def render():
        p = [dr.opaque(Float, x) for x in theta]
        u, v = coords()
        r, g, b = shade(OPS, u, v, p)
        img = TensorXf(dr.ravel(Array3f(r, g, b)), shape=(height, width, 3))
        dr.eval(img)
        return img.numpy()

    def grad():
        p = [dr.opaque(Float, x) for x in theta]
        for q in p:
            dr.enable_grad(q)
        u, v = coords()
        r, g, b = shade(OPS, u, v, p)
        loss = dr.sum(r + g + b)
        dr.backward(loss, flags=dr.ADFlag.Default | dr.ADFlag.AllowNoGrad)
        grads = [dr.grad(q) for q in p]
        dr.eval(loss, *grads)
        return float(loss.numpy()[0]), np.array([g.numpy()[0] for g in grads], dtype=np.float32)

    return render, grad
