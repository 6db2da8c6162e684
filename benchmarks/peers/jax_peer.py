"""JAX (XLA on the CPU) transcriptions of the 2D corpus shaders.

``make(name, theta, width, height)`` gives ``(render, grad)``:

* ``render()``: the image, HxWx3 float32, top row first, as a numpy array
  (jit-compiled, the three planes stacked on the host; ``block_until_ready``
  and the numpy conversion included);
* ``grad()``: the loss L = sum(R+G+B) and dL / d theta for all parameter
  components, ``(float, numpy vector)`` (``jax.value_and_grad`` of the same
  function, jit-compiled; the value keeps XLA from dropping the forward
  pass where the gradient is identically zero, as for celtic_knot, whose
  parameters are all geometric).

The parameters are a runtime argument (one compiled program for all
values, as adelta's kernels).  The edges are hard selects, so the gradient
of every geometric parameter is zero: a speed peer, not a method peer.
"""

from __future__ import annotations

import os
import types

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from shaders import SHADERS  # noqa: E402

OPS = types.SimpleNamespace(
    sqrt=jnp.sqrt, abs=jnp.abs, floor=jnp.floor, sin=jnp.sin, cos=jnp.cos,
    atan2=jnp.arctan2, maximum=jnp.maximum, where=jnp.where,
    const=jnp.float32, logical_and=jnp.logical_and)

VERSION = f"JAX {jax.__version__} (jaxlib {getattr(jax.lib, '__version__', '?')}, {jax.devices()[0].platform})"


def make(name: str, theta, width: int, height: int):
    shade, n = SHADERS[name]
    theta = np.asarray(theta, dtype=np.float32)
    assert theta.size == n, (name, theta.size, n)

    def planes(th):
        # fragCoord = pixel centre, origin bottom left; row 0 is the top.
        fx = jnp.arange(width, dtype=jnp.float32) + 0.5
        fy = (height - 1 - jnp.arange(height, dtype=jnp.float32)) + 0.5
        u = (fx / jnp.float32(height))[None, :]
        v = (fy / jnp.float32(height))[:, None]
        u, v = jnp.broadcast_arrays(u, v)
        return tuple(jnp.broadcast_to(c, u.shape) for c in shade(OPS, u, v, th))

    def loss(th):
        r, g, b = planes(th)
        return jnp.sum(r + g + b)

    # Three planes out of the jit, stacked on the host: a jnp.stack(..., -1)
    # inside the jit makes XLA recompute the whole shader once per channel
    # (measured: star 11 ms against 5 ms, celtic_knot 14 ms against 1.5 ms).
    fwd = jax.jit(planes)
    grd = jax.jit(jax.value_and_grad(loss))
    th = jnp.asarray(theta)

    def render():
        out = jax.block_until_ready(fwd(th))
        return np.stack([np.asarray(c) for c in out], axis=-1)

    def grad():
        value, g = jax.block_until_ready(grd(th))
        return float(value), np.asarray(g)

    return render, grad
