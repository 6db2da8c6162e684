"""The SIGGRAPH logo (paper section 8.2.3, Table 4's third row):
corpus/raymarch/siggraph_logo.adsl against the paper's target
targets/siggraph_logo.png, with the reference parameters
targets/siggraph_logo.params.json (targets/README.md says how they were
found).

The GL test needs Mesa's EGL and GL (apt-get install libegl1 libgl1):
without them it fails, it is not skipped."""

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from adelta.api import Shader
from adelta.io.images import read_image
from adelta.runtime.gl import render_gl

ROOT = Path(__file__).resolve().parent.parent
SHADER = ROOT / "corpus" / "raymarch" / "siggraph_logo.adsl"
TARGET = ROOT / "targets" / "siggraph_logo.png"
PARAMS = ROOT / "targets" / "siggraph_logo.params.json"
SIZE = (64, 64)
# L2 at 64x64 (numpy backend), measured: reference parameters 0.0062, the
# file's values (the hand start) 0.0132.
REFERENCE_L2 = 0.0068
START_L2 = 0.0145


@pytest.fixture(scope="module")
def shader():
    return Shader.load(str(SHADER))


@pytest.fixture(scope="module")
def reference(shader):
    return shader.values(json.loads(PARAMS.read_text()))


@pytest.fixture(scope="module")
def target():
    return read_image(str(TARGET), size=SIZE)


def _l2(a, b):
    return float(np.mean((a.astype(np.float64) - b) ** 2))


def test_target_is_the_papers_960x960_logo():
    """The copy of the paper's target is the one targets/README.md names."""
    img = read_image(str(TARGET))
    assert img.shape == (960, 960, 3)
    row = next(line for line in (ROOT / "targets" / "README.md").read_text().splitlines()
               if line.startswith("| `siggraph_logo.png`"))
    assert hashlib.sha256(TARGET.read_bytes()).hexdigest() in row


def test_reference_parameters_render_close_to_the_target(shader, reference, target):
    img = shader.render(SIZE, reference, backend="numpy")
    assert _l2(img, target) < REFERENCE_L2


def test_file_values_start_from_the_logo_layout(shader, target):
    """The file's values are a hand start: the logo's layout, farther from
    the target than the reference but recognisably it."""
    start = _l2(shader.render(SIZE, backend="numpy"), target)
    assert REFERENCE_L2 < start < START_L2


def test_reference_render_has_the_logos_parts(shader, reference):
    """Blue upper-left half, red lower-right half, white hole in the
    middle, white background in the corners (uv: origin at the centre)."""
    img = shader.render(SIZE, reference, backend="numpy").astype(np.float64)

    def at(u, v):  # the pixel at uv (u, v), y up
        x = int(SIZE[0] / 2 + u * SIZE[1])
        y = int(SIZE[1] / 2 - v * SIZE[1])
        return img[y, x]

    assert np.all(at(0.0, 0.02) > 0.95) and np.all(at(-0.45, 0.45) > 0.95)
    blue, red = at(-0.2, 0.2), at(0.2, -0.2)
    assert blue[2] > blue[0] + 0.2, blue
    assert red[0] > red[2] + 0.2, red


def test_exported_glsl_renders_the_reference_in_moderngl(shader, reference):
    """The GLSL export with the reference parameters substituted, rendered
    by OpenGL, is the numpy render but for a few silhouette pixels (the
    march's last step differs in the last bits between GL and numpy)."""
    ref = shader.render(SIZE, reference, backend="numpy")
    img = render_gl(shader, SIZE, reference)
    assert img.shape == ref.shape
    differ = np.max(np.abs(img - ref), axis=-1) > 2 / 255
    assert differ.mean() <= 0.01, differ.mean()
