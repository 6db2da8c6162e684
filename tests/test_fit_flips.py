"""The flip search (adelta.fit.flips): once a fit's random-variable noise
has decayed, a depth order that is wrong over the whole overlap has no
edge on the image grid; the search flips it.  Shader written for issue 21
(tests/data/two_squares_depth.adsl), target drawn by tests/test_rvscale.py's
rasteriser; numpy backend, small sizes, counts not timings."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from adelta.api import Shader
from adelta.fit.flips import candidates, flip_search
from adelta.fit.optimize import FitConfig, Problem, optimise_restart
from test_rvscale import SQUARES, squares_target

SIZE = (24, 24)
# depth noise of 1% of the range: the file's z1 = 0.3 < z2 = 0.7 (square 2 in front) is 0.4 from a
# flip, so the noise never reaches one and decays with the order still wrong
WEAK_DEPTH_NOISE = (("z1", 0.01), ("z2", 0.01))


def squares_problem(**kw):
    cfg = FitConfig(shader_path=SQUARES, size=SIZE, iters=120, backend="numpy",
                    rv_overrides=WEAK_DEPTH_NOISE, **kw)
    return Problem(cfg, squares_target(*SIZE))   # square 1 in front


def test_a_depth_order_left_wrong_by_decayed_noise_is_flipped_within_the_iterations():
    sq = Shader.load(SQUARES)
    z1, z2 = sq.layout.component("z1"), sq.layout.component("z2")
    start = sq.layout.init_vector()
    r = optimise_restart(squares_problem(), 0, start)
    assert r.iterations <= 120
    assert r.theta[z1] > r.theta[z2]          # square 1 in front, as in the target
    assert set(r.flips) & {"z1", "z2"}
    # the same fit without the search: the order stays wrong, the L2 far above
    off = optimise_restart(squares_problem(flip_search=False), 0, start)
    assert off.theta[z1] < off.theta[z2] and off.flips == ()
    # (how far below depends on where the flip finds the squares: 0.12x and
    # 0.43x of the L2 without it, on two trajectories that differ only in
    # the multi-scale loss's crop of an odd level; the iterations after the
    # flip hardly move them, a note on issue 21)
    assert r.loss < 0.6 * off.loss


def test_flip_search_moves_only_unsampled_components_and_never_raises_the_l2():
    sq = Shader.load(SQUARES)
    problem = squares_problem()
    theta = sq.layout.init_vector()
    names = sq.layout.component_names
    assert sorted(names[i] for i in candidates(problem, theta)) == ["z1", "z2"]
    loss = problem.l2.value(problem.render(theta))
    moved, moved_loss, _, which = flip_search(problem, theta, loss)
    assert which and set(which) <= {"z1", "z2"} and moved_loss < loss
    again = flip_search(problem, moved, moved_loss)   # nothing left to flip: the point comes back
    assert again[3] == [] and again[1] == moved_loss and np.array_equal(again[0], moved)
