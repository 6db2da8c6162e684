"""Image losses for fitting, each with its exact adjoint dL/d(render).

Two losses, same interface (``value``, ``value_and_grad``, ``n_stages``):

``L2Loss``
    The contract's L2 (spec section 2): the mean over pixels and RGB
    channels of (render - target)^2.  One stage.

``PyramidLoss``
    The paper's multi-scale L2 (section 8.2, and the reference
    implementation's defaults): the image is average-pooled by 2 four times
    (five levels, full resolution = level 0) and the coarsest level (4) is
    also Gaussian-blurred at sigma 5, 2, 1 and 0.5.  The nine terms, in the
    order the stages add them, are::

        0: level 4 blurred, sigma 5      5: level 3
        1: level 4 blurred, sigma 2      6: level 2
        2: level 4 blurred, sigma 1      7: level 1
        3: level 4 blurred, sigma 0.5    8: level 0 (full resolution)
        4: level 4

    Stage ``s`` (0..8) is the sum of terms 0..s, each the mean squared
    difference over its own pixels and channels: stage 0 is the coarsest
    level blurred at sigma 5 only, stage 8 the sum of all nine.

Pooling and odd sizes: a level of size n is pooled to floor(n/2) by
averaging pairs; when n is odd the last row (column) of the array is
dropped (cropped) at that level only.  The full-resolution term still sees
every pixel.  An axis already of length 1 is not pooled further, so tiny
images work too.  The fitting code passes pictures (top row first, as the
evaluator gives them), so the crop drops the bottom row of an odd-height
image, and the right-hand column of an odd-width one.

Blur: a separable Gaussian with 2*ceil(sigma)+1 taps (weights
exp(-k^2 / (2 sigma^2)), normalised to sum 1), with zero padding outside
the image and each output renormalised by the sum of the weights that fell
inside (a normalised convolution), so edges are not darkened.  Applied to
render and target alike; as a matrix ``B = D^-1 K`` per axis its transpose
is ``K^T D^-1`` (K is symmetric).

Every operator here is linear, so the adjoint of a term is the transpose of
the pyramid operator applied to 2 (P r - P t) / size; ``value_and_grad``
returns it in the input's shape and orientation.  All maths in float64.
"""

from __future__ import annotations

import math

import numpy as np

N_LEVELS = 5
SIGMAS = (5.0, 2.0, 1.0, 0.5)
N_TERMS = len(SIGMAS) + N_LEVELS  # nine
N_STAGES = N_TERMS


def _as_image(a) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 2:
        arr = arr[:, :, None]
    if arr.ndim != 3 or arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ValueError(f"an image must be HxWxC with pixels, got shape {np.shape(a)}")
    return arr


# ------------------------------------------------------------------ pooling

def _factors(h: int, w: int) -> tuple[int, int, int, int]:
    fy = 2 if h >= 2 else 1
    fx = 2 if w >= 2 else 1
    return fy, fx, h // fy, w // fx


def _blocks(img: np.ndarray, fy: int, fx: int, h2: int, w2: int) -> np.ndarray:
    """The (h2, fy, w2, fx, C) view of the pooled part of ``img``."""
    return img[:h2 * fy, :w2 * fx].reshape(h2, fy, w2, fx, img.shape[2])


def pool2(img: np.ndarray) -> np.ndarray:
    """Average-pool an HxWxC array by 2 on each axis of length >= 2; an odd
    last row/column is cropped."""
    h, w, _ = img.shape
    fy, fx, h2, w2 = _factors(h, w)
    v = _blocks(img, fy, fx, h2, w2)
    acc = None
    for dy in range(fy):          # the sources in row-major order, as a loop over them would add
        for dx in range(fx):
            part = v[:, dy, :, dx]
            acc = part.copy() if acc is None else acc + part
    return acc * (1.0 / (fy * fx))


def pool2_adjoint(g: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
    """The transpose of ``pool2`` from an array of ``shape``: each coarse
    adjoint spread equally over its (up to four) source pixels, zero on
    cropped ones."""
    h, w, _ = shape
    fy, fx, h2, w2 = _factors(h, w)
    out = np.zeros(shape, dtype=np.float64) if (h2 * fy, w2 * fx) != (h, w) else np.empty(shape, np.float64)
    _blocks(out, fy, fx, h2, w2)[...] = (g * (1.0 / (fy * fx)))[:, None, :, None, :]
    return out


# ------------------------------------------------------------------ blur

def gaussian_taps(sigma: float) -> np.ndarray:
    """2*ceil(sigma)+1 normalised Gaussian weights."""
    r = int(math.ceil(sigma))
    k = np.arange(-r, r + 1, dtype=np.float64)
    w = np.exp(-k * k / (2.0 * sigma * sigma))
    return w / w.sum()


def blur_matrix(n: int, sigma: float) -> np.ndarray:
    """The n x n matrix of the normalised 1-D convolution along one axis."""
    taps = gaussian_taps(sigma)
    r = len(taps) // 2
    m = np.zeros((n, n), dtype=np.float64)
    for i in range(n):
        lo, hi = max(0, i - r), min(n, i + r + 1)
        m[i, lo:hi] = taps[lo - i + r:hi - i + r]
    return m / m.sum(axis=1, keepdims=True)


def _apply_separable(my: np.ndarray, mx: np.ndarray, img: np.ndarray) -> np.ndarray:
    # out[y, x, c] = sum_ij my[y, i] img[i, j, c] mx[x, j]
    rows = np.tensordot(my, img, axes=(1, 0))   # [y, j, c]
    return np.matmul(mx, rows)                  # [y, x, c]


# ------------------------------------------------------------------ losses

class L2Loss:
    """The spec's L2 against a fixed target (HxWxC, any orientation)."""

    n_stages = 1

    def __init__(self, target):
        self.target = _as_image(target)
        self.shape = self.target.shape

    def value(self, render, stage: int = 0) -> float:
        d = _as_image(render) - self.target
        return float(np.mean(d * d))

    def value_and_grad(self, render, stage: int = 0) -> tuple[float, np.ndarray]:
        d = _as_image(render) - self.target
        return float(np.mean(d * d)), (2.0 / d.size) * d


def l2(render, target) -> float:
    """The spec's L2: mean over pixels and channels of (render - target)^2."""
    d = _as_image(render) - _as_image(target)
    return float(np.mean(d * d))


class PyramidLoss:
    """The paper's multi-scale L2 (see the module docstring); ``stage`` in
    0..8 selects how many of the nine terms are summed."""

    n_stages = N_STAGES

    def __init__(self, target, levels: int = N_LEVELS, sigmas=SIGMAS):
        self.target = _as_image(target)
        self.shape = self.target.shape
        self.levels = int(levels)
        self.sigmas = tuple(float(s) for s in sigmas)
        self.n_stages = len(self.sigmas) + self.levels
        shapes = [self.shape]
        for _ in range(self.levels - 1):
            h, w, c = shapes[-1]
            shapes.append((*_factors(h, w)[2:], c))
        self.level_shapes = shapes
        ch, cw, _ = shapes[-1]
        self._blur = [(blur_matrix(ch, s), blur_matrix(cw, s)) for s in self.sigmas]
        self._target_terms = self.terms(self.target)

    # term index -> what it is
    def term_name(self, t: int) -> str:
        nb = len(self.sigmas)
        if t < nb:
            return f"level {self.levels - 1} blurred sigma {self.sigmas[t]:g}"
        return f"level {self.levels - 1 - (t - nb)}"

    def _needed_levels(self, stage: int) -> int:
        """The finest pyramid level index that the stage's terms use."""
        nb = len(self.sigmas)
        if stage < nb:
            return self.levels - 1
        return self.levels - 1 - (stage - nb)

    def terms(self, img, stage: int | None = None) -> list[np.ndarray]:
        """The images compared by terms 0..stage (all nine by default)."""
        stage = self.n_stages - 1 if stage is None else int(stage)
        img = _as_image(img)
        pyr = [img]
        for _ in range(self.levels - 1):
            pyr.append(pool2(pyr[-1]))
        coarse = pyr[-1]
        out = []
        for t in range(stage + 1):
            if t < len(self.sigmas):
                my, mx = self._blur[t]
                out.append(_apply_separable(my, mx, coarse))
            else:
                out.append(pyr[self.levels - 1 - (t - len(self.sigmas))])
        return out

    def terms_adjoint(self, grads: list[np.ndarray]) -> np.ndarray:
        """The transpose of ``terms``: term adjoints (for terms 0..len-1)
        to the adjoint of the input image."""
        nb = len(self.sigmas)
        direct: dict[int, np.ndarray] = {}
        coarse = None
        for t, g in enumerate(grads):
            if t < nb:
                my, mx = self._blur[t]
                part = _apply_separable(my.T, mx.T, g)
                coarse = part if coarse is None else coarse + part
            else:
                direct[self.levels - 1 - (t - nb)] = g
        acc = coarse if coarse is not None else np.zeros(self.level_shapes[-1])
        if self.levels - 1 in direct:
            acc = acc + direct[self.levels - 1]
        for lev in range(self.levels - 2, -1, -1):
            acc = pool2_adjoint(acc, self.level_shapes[lev])
            if lev in direct:
                acc += direct[lev]
        return acc

    def _check_stage(self, stage: int) -> int:
        stage = int(stage)
        if not 0 <= stage < self.n_stages:
            raise ValueError(f"stage {stage} out of range 0..{self.n_stages - 1}")
        return stage

    def value(self, render, stage: int) -> float:
        stage = self._check_stage(stage)
        total = 0.0
        for r, t in zip(self.terms(render, stage), self._target_terms):
            d = r - t
            total += float(np.vdot(d, d)) / d.size
        return total

    def value_and_grad(self, render, stage: int) -> tuple[float, np.ndarray]:
        stage = self._check_stage(stage)
        total = 0.0
        grads = []
        for r, t in zip(self.terms(render, stage), self._target_terms):
            d = r - t
            total += float(np.vdot(d, d)) / d.size
            d *= 2.0 / d.size
            grads.append(d)
        return total, self.terms_adjoint(grads)


LOSSES = ("multiscale", "l2")


def make_loss(kind: str, target):
    """``"multiscale"`` (PyramidLoss) or ``"l2"`` (L2Loss)."""
    if kind == "multiscale":
        return PyramidLoss(target)
    if kind == "l2":
        return L2Loss(target)
    raise ValueError(f"unknown loss '{kind}' (choose {', '.join(LOSSES)})")
