"""targets/celtic_knot.png: the corpus Celtic knot at its true parameters.

The target is written by scripts/make_targets.py from the numpy reference
(tests/scenes.py); here adelta's own numpy backend renders
corpus/celtic_knot.adsl at the true parameters, supersampled the same way
(4 x 4 samples at the stratum centres of each pixel, box filter), and must
agree with the 8-bit file to within 1/255.

Supersampling with the backend: uv = fragCoord / iResolution.y, so a render
at 4x the resolution puts its pixel centres exactly on the stratum centres.
Only the bottom-left quarter (320x320 pixels, uv in [0, 0.5]^2, rings 2-5 and
their crossings) is rendered: the program is evaluated on a 1280x1280 grid
with the uniforms of the full 2560x2560 image, so every sample's uv is the
one the full render would compute.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

from adelta import api

import scenes

ROOT = Path(__file__).resolve().parent.parent
TARGET = ROOT / "targets" / "celtic_knot.png"
SIZE = 640
CROP = 320  # bottom-left crop, in target pixels


def _make_targets():
    spec = importlib.util.spec_from_file_location(
        "adelta_make_targets_celtic", ROOT / "scripts" / "make_targets.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_celtic_target_matches_adelta_numpy_render():
    mt = _make_targets()
    assert TARGET.exists(), "run scripts/make_targets.py"
    raw = mt.read_png(TARGET)
    assert raw.shape == (SIZE, SIZE, 3) and raw.dtype == np.uint8
    target = raw.astype(np.float64) / 255.0

    spp = mt.CELTIC_SPP
    shader = api.load(str(ROOT / "corpus" / "celtic_knot.adsl"))
    n = CROP * spp   # the bottom-left n x n pixels of the SIZE*spp square render
    ev = shader.evaluator((n, n), "numpy", fp64=True)
    fine = ev.render(shader.values(mt.celtic_params()), uniforms=shader.uniforms(SIZE * spp, SIZE * spp),
                     image_dtype=np.float64)   # top row first
    mine = fine.reshape(CROP, spp, CROP, spp, 3).mean(axis=(1, 3))

    crop = target[SIZE - CROP:, :CROP]
    err = np.abs(mine - crop)
    assert err.max() <= 1.0 / 255.0 + 1e-9, float(err.max() * 255)
    # the crop is not blank: ink strokes and partially covered edge pixels
    assert 0.05 < float(np.mean(crop < 0.5)) < 0.5
    assert np.any((crop > 0.05) & (crop < 0.95))

    # the fit has work to do: the file's initial values are far from the target
    init = scenes.render_celtic_knot(SIZE // 4, SIZE // 4, **scenes.CORPUS_INIT["celtic_knot"])
    small = raw.astype(np.float64).reshape(SIZE // 4, 4, SIZE // 4, 4, 3).mean(axis=(1, 3)) / 255.0
    assert float(np.mean((init - small) ** 2)) > 0.05


def test_celtic_true_parameters_flip_every_crossing():
    """At both crossings of each pair of neighbouring rings the front ring of
    the target is the back ring of the corpus file's initial values."""
    mt = _make_targets()

    def crossings(p, k, j):
        c0, c1 = np.array(p["centers"][k], float), np.array(p["centers"][j], float)
        r0, r1 = p["radii"][k], p["radii"][j]
        d = np.linalg.norm(c1 - c0)
        e = (c1 - c0) / d
        nrm = np.array([-e[1], e[0]])
        a = (d * d + r0 * r0 - r1 * r1) / (2 * d)
        h = np.sqrt(r0 * r0 - a * a)
        pts = [c0 + a * e + h * nrm, c0 + a * e - h * nrm]
        return sorted(pts, key=lambda q: -np.linalg.norm(q - 0.5))  # outer first

    def front(p, k, j, q):
        zk = np.dot(p["tilts"][k], q - np.array(p["centers"][k]))
        zj = np.dot(p["tilts"][j], q - np.array(p["centers"][j]))
        return k if zk > zj else j

    init, true = scenes.CORPUS_INIT["celtic_knot"], mt.CELTIC_TRUE
    for k in range(10):
        j = (k + 1) % 10
        for qi, qt in zip(crossings(init, k, j), crossings(true, k, j)):
            assert front(init, k, j, qi) != front(true, k, j, qt), (k, j)
