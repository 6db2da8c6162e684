"""The held-out protocol's fast part (benchmarks/heldout/make_targets.py).

The targets are drawn outside adelta (Pillow, and a numpy ray caster); these
tests check that the generator is deterministic and matches the committed
files, that each scene's shader at the true parameters draws its target,
and that the depth-order counters tell a right picture from a flipped one.
The fits themselves are benchmarks/bench_heldout.py's (minutes, not CI).
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from adelta import api
from adelta.fit.loss import l2
from adelta.io.images import read_image

ROOT = Path(__file__).resolve().parent.parent
HELDOUT = ROOT / "benchmarks" / "heldout"


@pytest.fixture(scope="module")
def mt():
    spec = importlib.util.spec_from_file_location("adelta_heldout_targets_test",
                                                  HELDOUT / "make_targets.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def made(mt):
    """name -> (pixels in [0, 1], truth) for the 2D scenes, drawn afresh."""
    out = {}
    for name in ("celtic6", "knot6", "knot5", "squares", "olympic3"):
        img, truth = mt.make(name)
        out[name] = (np.asarray(img, np.float64) / 255.0, truth)
    return out


def _shader(truth):
    """The scene's shader, without the blocks its truth prunes."""
    path = HELDOUT.parent.parent / truth["shader"] if "/" in truth["shader"] else HELDOUT / truth["shader"]
    return api.Shader.load(str(path), pruned=frozenset(truth.get("pruned", ())))


def test_heldout_targets_are_deterministic_and_committed(mt, made):
    for name, (pixels, truth) in made.items():
        committed = read_image(str(HELDOUT / "targets" / f"{name}.png"))
        assert np.array_equal(np.round(committed * 255), np.round(pixels * 255)), name
        on_disk = json.loads((HELDOUT / "targets" / f"{name}.json").read_text())
        assert on_disk == json.loads(json.dumps(truth)), name
    again, truth = mt.make("celtic6")
    assert np.array_equal(np.asarray(again, np.float64) / 255.0, made["celtic6"][0])
    assert truth == made["celtic6"][1]
    # the ray-cast target (7 s to draw: its pixels are checked by the last test)
    occ = json.loads((HELDOUT / "targets" / "occlusion.json").read_text())["params"]
    assert occ["sphere_center"] == list(mt.SPHERE["center"])
    assert occ["box_center"] == list(mt.BOX["center"]) and occ["box_half"] == list(mt.BOX["half"])


@pytest.mark.parametrize("name,size,true_max,file_min", [
    ("celtic6", 320, 0.01, 0.1),      # thin strokes: the hard render's edges cost most
    ("knot6", 320, 0.01, 0.1),
    ("knot5", 320, 0.01, 0.05),
    ("squares", 160, 5e-4, 0.02),
    ("olympic3", 160, 4e-3, 0.05),
])
def test_heldout_true_parameters_draw_the_target(made, name, size, true_max, file_min):
    _, truth = made[name]
    target = read_image(str(HELDOUT / "targets" / f"{name}.png"), size=(size, size))
    shader = _shader(truth)
    assert l2(shader.render((size, size), truth["params"]), target) < true_max
    # the file's values are a guess, far from the target
    assert l2(shader.render((size, size)), target) > file_min


def _counter_right_flipped_and_true(mt, made, name, orders):
    """The order counter gives every order on the target and on our shader
    at the true parameters, none on the flipped drawing; the shader."""
    pixels, truth = made[name]
    assert len(truth["orders"]) == orders
    assert mt.count_orders(pixels, truth) == (orders, orders)
    flipped, _ = mt.make(name, flip=True)
    assert mt.count_orders(np.asarray(flipped, np.float64) / 255.0, truth) == (0, orders)
    shader = _shader(truth)
    n = truth["check_size"]
    assert mt.count_orders(shader.render((n, n), truth["params"]), truth) == (orders, orders)
    return shader, truth


def test_celtic6_crossing_counter_right_and_flipped(mt, made):
    _counter_right_flipped_and_true(mt, made, "celtic6", 12)


def test_knot6_crossing_counter_right_and_flipped(mt, made):
    # the done-check scene: corpus/celtic_knot.adsl's plane depths weave it (its spare
    # rings pruned), every crossing with a margin over its region
    shader, truth = _counter_right_flipped_and_true(mt, made, "knot6", 12)
    assert truth["shader"] == "corpus/celtic_knot.adsl" and len(truth["pruned"]) == 4
    assert mt.shader_path(truth["shader"]) == ROOT / "corpus" / "celtic_knot.adsl"


def test_knot5_crossing_counter_right_and_flipped(mt, made):
    # the flip search's development knot: plane depths weave it, five spare rings pruned
    shader, truth = _counter_right_flipped_and_true(mt, made, "knot5", 10)
    assert truth["shader"] == "corpus/celtic_knot.adsl" and len(truth["pruned"]) == 5


def test_olympic3_crossing_counter_right_and_flipped(mt, made):
    _counter_right_flipped_and_true(mt, made, "olympic3", 4)


def test_squares_depth_order_counter(mt, made):
    shader, truth = _counter_right_flipped_and_true(mt, made, "squares", 1)
    n = truth["check_size"]
    # the shader's file values have B in front: the wrong order
    assert mt.count_orders(shader.render((n, n)), truth) == (0, 1)


def test_occlusion_ray_caster_matches_shader_and_order_counter(mt):
    n, ss = 64, mt.RAY_SS
    rgb, which = mt.cast(mt._pixel_uv(n, ss))
    cast = rgb.reshape(n, ss, n, ss, 3).mean(axis=(1, 3))
    assert {0, 1, 2} <= set(np.unique(which))
    truth = json.loads((HELDOUT / "targets" / "occlusion.json").read_text())
    shader = _shader(truth)
    assert l2(shader.render((n, n), truth["params"]), cast) < 2e-3
    assert mt.count_orders(cast, truth) == (1, 1)
    behind = dict(truth["params"], sphere_center=[-0.25, -0.1, 5.0])   # the box now in front
    assert mt.count_orders(shader.render((n, n), behind), truth) == (0, 1)


def test_celtic6_plane_depths_cannot_weave_it(mt):
    # why celtic6.adsl exists beside corpus/celtic_knot.adsl: weights y > 0
    # on the crossings' inequalities for plane depths that sum to zero
    y, residual = mt.plane_weave_certificate()
    assert y.shape == (12,) and y.min() > 0.1 and abs(y.sum() - 6.0) < 1e-9
    assert residual < 1e-12
