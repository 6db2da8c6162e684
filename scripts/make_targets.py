#!/usr/bin/env python3
"""Regenerate the synthetic target images in targets/ (deterministically).

    python scripts/make_targets.py            # (re)write the targets
    python scripts/make_targets.py --check    # exit 1 if any differs on disk

Every image is an 8-bit sRGB PNG, RGB, written with OpenImageIO from the
pure-numpy reference renderers of tests/scenes.py (no adelta code is used, so
the targets do not depend on the compiler under test).  Values are the
shader's display-referred fragColor.rgb; an antialiased target averages those
values over 16 x 16 stratified samples per pixel (a box filter; 4 x 4 for
the 640x640 celtic_knot.png), then rounds to 8 bits.  The true parameters are the constants below; targets/README.md
lists them and each hard-edged scene also gets a parameter file
(targets/NAME.params.json, the format of ``adelta render --params``).

olympic_rings.png, tf_logo.png and siggraph_logo.png are copies of the project's shared targets
(not generated here); see targets/README.md.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

ROOT = Path(__file__).resolve().parent.parent
TARGETS = ROOT / "targets"
SPP = 16  # per axis: 16 x 16 = 256 samples per pixel for antialiased targets
CELTIC_SPP = 4  # per axis for celtic_knot.png (640x640, 10 rings): 4 x 4 = 16


def _load_scenes():
    """tests/scenes.py, loaded from its path (tests/ is not a package)."""
    path = ROOT / "tests" / "scenes.py"
    spec = importlib.util.spec_from_file_location("adelta_test_scenes", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# True parameters.  Colours are multiples of 0.2 (= 51/255), exact in 8 bits,
# so a hard-edged target is reproduced exactly by its shader at these values.
DISK_TRUE = dict(center=[0.55, 0.45], radius=0.21,
                 fill=[0.2, 0.4, 0.8], back=[1.0, 1.0, 0.8])
RING_TRUE = dict(center=[0.45, 0.52], radius=0.28, half_width=0.06,
                 fill=[0.8, 0.4, 0.0], back=[1.0, 1.0, 1.0])
ELLIPSE_TRUE = dict(center=(0.52, 0.47), axes=(0.28, 0.24), angle=0.4,
                    fill=(0.8, 0.2, 0.2), back=(1.0, 1.0, 1.0))
ELLIPSE_RING_TRUE = dict(center=(0.52, 0.47), axes=(0.28, 0.24), angle=0.4,
                         half_width=0.03, fill=(0.2, 0.4, 0.8), back=(1.0, 1.0, 1.0))

# The wreath of corpus/celtic_knot.adsl with the opposite weave (odd rings
# over at the outer crossings, even rings at the inner ones: every crossing
# flipped; tilts roughly the negated initial ones, slightly rotated and
# shortened) and rings moved by <= 0.01 and resized to 0.123-0.137.
CELTIC_TRUE = dict(
    centers=[[0.495, 0.792], [0.329, 0.735], [0.224, 0.588], [0.223, 0.416],
             [0.319, 0.249], [0.492, 0.194], [0.668, 0.254], [0.781, 0.401],
             [0.785, 0.588], [0.68, 0.741]],
    radii=[0.132, 0.124, 0.131, 0.133, 0.136, 0.124, 0.125, 0.125, 0.136, 0.123],
    tilts=[[-0.068, -0.964], [-0.576, 0.816], [0.874, -0.324], [-0.927, -0.373],
           [0.53, 0.767], [0.0, -1.0], [-0.588, 0.809], [0.903, -0.218],
           [-0.899, -0.308], [0.542, 0.797]],
    band_half_width=0.027, stroke_width=0.009)

# celtic_knot.adsl parameter name -> CELTIC_TRUE key (for the parameter file)
CELTIC_PARAM_NAMES = dict(ring_center="centers", ring_radius="radii",
                          ring_tilt="tilts", band_half_width="band_half_width",
                          stroke_width="stroke_width")


def celtic_params() -> dict:
    """CELTIC_TRUE as a parameter file of corpus/celtic_knot.adsl (the format
    of ``adelta render --params``; not written: the target is antialiased)."""
    return {name: CELTIC_TRUE[key] for name, key in CELTIC_PARAM_NAMES.items()}


def build(scenes) -> dict[str, object]:
    """File name -> content (an HxWx3 float image or a JSON-able dict)."""
    w = h = 256
    return {
        "disk.png": scenes.render_disk(w, h, **DISK_TRUE),
        "disk_aa.png": scenes.supersample_disk(w, h, spp=SPP, **DISK_TRUE),
        "disk.params.json": DISK_TRUE,
        "ring.png": scenes.render_ring(w, h, **RING_TRUE),
        "ring.params.json": RING_TRUE,
        "ellipse.png": scenes.supersample_ellipse(w, h, spp=SPP, **ELLIPSE_TRUE),
        "ellipse_ring.png": scenes.supersample_ellipse_outline(
            w, h, spp=SPP, **ELLIPSE_RING_TRUE),
        "celtic_knot.png": scenes.supersample_celtic_knot(
            640, 640, spp=CELTIC_SPP, **CELTIC_TRUE),
    }


def to_uint8(img: np.ndarray) -> np.ndarray:
    return np.clip(np.round(np.asarray(img, np.float64) * 255.0), 0, 255).astype(np.uint8)


def write_png(path: Path, img: np.ndarray) -> None:
    data = np.ascontiguousarray(to_uint8(img))
    height, width, channels = data.shape
    spec = oiio.ImageSpec(width, height, channels, oiio.UINT8)
    spec.attribute("oiio:ColorSpace", "sRGB")
    out = oiio.ImageOutput.create(str(path))
    if out is None:
        raise RuntimeError(f"OpenImageIO cannot write {path}: {oiio.geterror()}")
    try:
        if not out.open(str(path), spec) or not out.write_image(data):
            raise RuntimeError(f"writing {path} failed: {out.geterror()}")
    finally:
        out.close()


def read_png(path: Path) -> np.ndarray:
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise RuntimeError(f"OpenImageIO cannot read {path}: {oiio.geterror()}")
    try:
        return inp.read_image(oiio.UINT8)
    finally:
        inp.close()


def json_text(obj: dict) -> str:
    """A parameter file, one parameter per line."""
    lines = [f"  {json.dumps(key)}: {json.dumps(value)}" for key, value in obj.items()]
    return "{\n" + ",\n".join(lines) + "\n}\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true",
                    help="compare with the files on disk instead of writing")
    args = ap.parse_args(argv)

    contents = build(_load_scenes())
    TARGETS.mkdir(exist_ok=True)
    stale = []
    for name, content in contents.items():
        path = TARGETS / name
        if args.check:
            if not path.exists():
                stale.append(f"{name}: missing")
            elif name.endswith(".json"):
                if path.read_text() != json_text(content):
                    stale.append(f"{name}: differs")
            elif not np.array_equal(read_png(path), to_uint8(content)):
                stale.append(f"{name}: pixels differ")
            continue
        if name.endswith(".json"):
            path.write_text(json_text(content))
        else:
            write_png(path, content)
        print(f"wrote {path.relative_to(ROOT)}")
    if stale:
        print("stale targets (run scripts/make_targets.py):\n  " + "\n  ".join(stale),
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
