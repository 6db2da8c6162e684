"""Every corpus shader fits with the default options (random variables on):
a short fit of each, to its target in targets/ where there is one and to
its own render at perturbed parameters otherwise, completes with a finite
loss (issue 20 item 1: the ray-marched shaders crashed building the
random-variable gradient).

The numpy backend keeps the cost small: the defects this guards are in the
programs' construction, which every backend shares, while building the
OpenCL kernels of the largest shaders (celtic_knot, tf_logo_cast,
tf_logo_march) takes minutes on a CI machine.  Measured on a loaded 2-core
machine: about 20 s for the whole file."""

from pathlib import Path

import numpy as np
import pytest

from adelta.api import Shader
from adelta.fit.command import fit
from adelta.io.images import read_image

ROOT = Path(__file__).resolve().parent.parent
CORPUS = sorted(str(p.relative_to(ROOT)) for p in [*ROOT.glob("corpus/*.adsl"), *ROOT.glob("corpus/raymarch/*.adsl")])
TARGETS = {  # the shader's target in targets/ (targets/README.md)
    "disk": "disk.png", "ring": "ring.png", "ellipse_circle": "ellipse.png", "ellipse_ring": "ellipse_ring.png",
    "celtic_knot": "celtic_knot.png", "olympic_rings": "olympic_rings.png", "tf_logo_cast": "tf_logo.png",
    "tf_logo_march": "tf_logo.png", "siggraph_logo": "siggraph_logo.png",
}
HEIGHT = 16


def _target(path: str):
    """(target, size): the file in targets/ at HEIGHT rows (its own aspect
    ratio), or the shader's render with every bounded parameter moved by 2%
    of its range."""
    name = Path(path).stem
    if name in TARGETS:
        file = ROOT / "targets" / TARGETS[name]
        h, w = read_image(str(file)).shape[:2]
        return str(file), (round(HEIGHT * w / h), HEIGHT)
    shader = Shader.load(str(ROOT / path))
    lo, hi = shader.layout.lo_hi()
    v = shader.layout.init_vector()
    bounded = np.isfinite(lo) & np.isfinite(hi)
    v[bounded] = np.clip(v[bounded] + 0.02 * (hi[bounded] - lo[bounded]), lo[bounded], hi[bounded])
    return shader.render((HEIGHT, HEIGHT), v, backend="numpy"), None


def test_the_corpus_is_all_here():
    assert len(CORPUS) >= 15 and "corpus/raymarch/sphere_march.adsl" in CORPUS


@pytest.mark.parametrize("path", CORPUS)
def test_every_corpus_shader_fits_with_the_default_options(path):
    target, size = _target(path)
    result = fit(str(ROOT / path), target, None, size=size, iters=3, restarts=1, backend="numpy")
    assert result.summary["random_vars"] is True
    assert not result.errors, result.errors
    assert np.isfinite(result.loss) and result.restarts[0].iterations >= 1
    assert result.restarts[0].stopped != "non-finite"
