"""Per-pixel uniform noise for random variables (paper section 7.2).

``u = hash(seed, iteration, component, px, py)`` mapped to [-0.5, 0.5).
The hash is integer-only (a PCG-style permutation on uint32), so the numpy
reference and the OpenCL kernels produce bit-identical draws: a fit is
deterministic for a given seed and iteration, and a backend can be checked
against the reference with noise switched on.  ``px``, ``py`` are integer
pixel indices (``fragCoord - 0.5``), including the one-pixel margin (-1).

The permutations nest one dimension at a time, the pixel's innermost
(``pcg(h_c + pcg(px + pcg(py)))``, the nesting Jarzynski and Olano's
"Hash Functions for GPU Rendering" (2020) recommend for PCG): the pixel
part is the same for every component, so a kernel computes it once per
pixel however many parameters are noisy (the compiler shares the common
subexpression), and each component costs one permutation.
"""

from __future__ import annotations

import numpy as np

_M = np.uint32(0xFFFFFFFF)


def _pcg(v: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore"):
        state = v * np.uint32(747796405) + np.uint32(2891336453)
        word = ((state >> ((state >> np.uint32(28)) + np.uint32(4))) ^ state) * np.uint32(277803737)
        return (word >> np.uint32(22)) ^ word


def hash_uniform(seed: int, iteration: int, component: int, px, py) -> np.ndarray:
    """Uniform values in [-0.5, 0.5) for integer pixel indices px, py."""
    px = np.asarray(px).astype(np.int64).astype(np.uint32)
    py = np.asarray(py).astype(np.int64).astype(np.uint32)
    with np.errstate(over="ignore"):
        h0 = _pcg(np.uint32(seed & 0xFFFFFFFF) ^ _pcg(np.uint32(iteration & 0xFFFFFFFF)
                                                      + np.uint32(component * 0x9E3779B9 & 0xFFFFFFFF)))
        h = _pcg(h0 + _pcg(px + _pcg(py)))
    return (h >> np.uint32(8)).astype(np.float64) * (1.0 / 16777216.0) - 0.5


OPENCL_SOURCE = r"""
inline uint adelta_pcg(uint v) {
    uint state = v * 747796405u + 2891336453u;
    uint word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}
inline float adelta_noise(uint seed, uint iteration, uint component, int px, int py) {
    const uint h0 = adelta_pcg(seed ^ adelta_pcg(iteration + component * 0x9E3779B9u));
    const uint h = adelta_pcg(h0 + adelta_pcg((uint)px + adelta_pcg((uint)py)));
    return (float)(h >> 8u) * (1.0f / 16777216.0f) - 0.5f;
}
"""
