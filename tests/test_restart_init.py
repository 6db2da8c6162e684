"""Where restarts start: the ``init in [LO, HI]`` clause and the default
draws around the file's values (issue 21, deliverable 2)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from adelta.api import Shader
from adelta.cli import main
from adelta.diagnostics import AdeltaError
from adelta.fit import fit
from adelta.fit.restarts import RESTART_SPREAD, initial_vectors
from adelta.parser import ast as A
from adelta.parser import parse
from adelta.parser.printer import ast_equal, to_source

SOURCE = """\
// steered.adsl
param vec2  center = vec2(0.5, 0.5) in [0.0, 1.0] init in [0.3, 0.7];
param float radius = 0.25 in [0.02, 0.6] init in [0.2, 0.3];
param float edge   = 0.01 in [0.001, 0.1];
param vec3  fill   = vec3(0.9, 0.2, 0.1) in [0.0, 1.0];
param vec3  back   = vec3(1.0);

void mainImage(out vec4 fragColor, in vec2 fragCoord) {
    vec2 uv = fragCoord / iResolution.y;
    float init = 1.0;  // `init` is still an identifier
    float d = length(uv - center) - radius;
    vec3 col = d < 0.0 ? fill : back * init;
    fragColor = vec4(col + edge * 0.0, 1.0);
}
"""


def _write(tmp_path, text, name="steered.adsl"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def _decl(tmp_path, clause):
    return _write(tmp_path, f"param float radius = 0.25 in [0.02, 0.6]{clause};\n"
                            "void mainImage(out vec4 f, in vec2 p) { f = vec4(radius); }\n", "bad.adsl")


@pytest.fixture(scope="module")
def steered():
    return Shader.from_source(SOURCE, "steered.adsl")


# ------------------------------------------------------------------ the clause

def test_init_in_clause_parses_prints_and_reaches_the_layout(steered):
    unit = parse(SOURCE, "steered.adsl")
    decls = {d.name: d for d in unit.decls if isinstance(d, A.ParamDecl)}
    assert decls["radius"].init_lo.value == 0.2 and decls["radius"].init_hi.value == 0.3
    assert decls["edge"].init_lo is None and decls["back"].init_hi is None
    printed = to_source(unit)
    assert "in [0.02, 0.6] init in [0.2, 0.3];" in printed
    assert ast_equal(parse(printed, "again.adsl"), unit)
    by = steered.layout.by_name
    assert by["radius"].init_range == (0.2, 0.3) and by["center"].init_range == (0.3, 0.7)
    assert by["edge"].init_range is None
    ilo, ihi = steered.layout.init_lo_hi()
    idx = steered.layout.index_of
    assert (ilo[idx["center.y"]], ihi[idx["center.y"]]) == (0.3, 0.7)
    assert np.isnan(ilo[idx["edge"]]) and np.isnan(ihi[idx["fill.x"]])


@pytest.mark.parametrize("clause, where, message", [
    (" init in [0.01, 0.3]", "1:51", "restart interval 'init in [0.01, 0.3]' of parameter 'radius' "
                                     "is not inside its range [0.02, 0.6]"),
    (" init in [0.3, 0.7]", "1:51", "is not inside its range [0.02, 0.6]"),
    (" init in [0.3, 0.2]", "1:51", "inverted restart interval"),
    (" init in [0.2]", "1:50", "restart interval 'init in [LO, HI]' takes two bounds, got 1"),
    (" init in [0.2, 0.3, 0.4]", "1:50", "takes two bounds, got 3"),
    (" init in [vec2(0.2), 0.3]", "1:51", "lower bound of the restart interval of 'radius' must be a number"),
    (" init [0.2, 0.3]", "1:42", "expected 'in' after 'init' (a restart interval reads 'init in [LO, HI]')"),
    (" foo", "1:42", "expected ';' before identifier 'foo'"),
])
def test_init_in_errors_are_located(tmp_path, capsys, clause, where, message):
    path = _decl(tmp_path, clause)
    assert main(["info", path]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"{path}:{where}: error: ") and message in err, err
    assert "Traceback" not in err


def test_range_with_wrong_arity_is_located(tmp_path, capsys):
    path = _write(tmp_path, "param float r = 0.25 in [0.0];\n"
                            "void mainImage(out vec4 f, in vec2 p) { f = vec4(r); }\n", "bad.adsl")
    assert main(["info", path]) == 2
    assert f"{path}:1:25: error: a parameter's range 'in [LO, HI]' takes two bounds, got 1" \
        in capsys.readouterr().err


def test_info_shows_the_restart_interval(tmp_path, capsys):
    path = _write(tmp_path, SOURCE)
    assert main(["info", path, "--json"]) == 0
    rows = {r["name"]: r for r in json.loads(capsys.readouterr().out)["params"]}
    assert rows["radius"]["init_range"] == [0.2, 0.3]
    assert rows["center"]["init_range"] == [0.3, 0.7]
    assert rows["edge"]["init_range"] is None and rows["back"]["init_range"] is None
    assert main(["info", path]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "init in" in lines[0]
    radius = next(line for line in lines if line.startswith("radius "))
    assert "[0.02, 0.6]" in radius and "[0.2, 0.3]" in radius
    edge = next(line for line in lines if line.startswith("edge "))
    assert " - " in edge


# ------------------------------------------------------------------ restarts

def test_restarts_respect_init_in(steered):
    layout = steered.layout
    base = layout.init_vector()
    idx = layout.index_of
    for spread in (RESTART_SPREAD, None):  # fit's default and bench's protocol alike
        vs = np.array(initial_vectors(layout, base, 400, seed=3, spread=spread)[1:])
        r = vs[:, idx["radius"]]
        assert r.min() >= 0.2 and r.max() <= 0.3
        assert r.min() < 0.21 and r.max() > 0.29  # the whole interval, not only near 0.25
        c = vs[:, [idx["center.x"], idx["center.y"]]]
        assert c.min() >= 0.3 and c.max() <= 0.7 and c.min() < 0.32 and c.max() > 0.68


def test_default_restarts_stay_in_range_and_near_the_start(steered):
    layout = steered.layout
    base = layout.init_vector()
    base[layout.index_of["edge"]] = 0.095  # near the top of [0.001, 0.1]: the draw window is cut there
    lo, hi = layout.lo_hi()
    vs = np.array(initial_vectors(layout, base, 400, seed=5)[1:])
    free = [layout.index_of[n] for n in ("edge", "fill.x", "fill.y", "fill.z")]
    width = (hi - lo)[free]
    assert np.all(vs[:, free] >= lo[free]) and np.all(vs[:, free] <= hi[free])
    fill = free[1:]   # ranges from 0: within the spread of the range
    assert np.all(np.abs(vs[:, fill] - base[fill]) <= RESTART_SPREAD * (hi - lo)[fill] + 1e-12)
    assert np.all(vs[:, free].std(axis=0) > 0.2 * RESTART_SPREAD * width)  # they do move
    # a size (range inside (0, inf)) within a factor: the spread of log(hi / lo) in its logarithm
    e, factor = layout.index_of["edge"], np.exp(RESTART_SPREAD * np.log(hi[free[0]] / lo[free[0]]))
    assert vs[:, e].min() >= base[e] / factor - 1e-12 and vs[:, e].max() <= hi[e]
    back = [layout.index_of[f"back.{c}"] for c in "xyz"]
    assert np.all(vs[:, back] == base[back])  # unbounded: the start value
    assert np.array_equal(initial_vectors(layout, base, 3, seed=5)[0], base)


def test_uniform_restarts_cover_the_range(steered):
    """``spread=None`` (bench): the paper's protocol, draws from the whole range."""
    layout = steered.layout
    base = layout.init_vector()
    k = layout.index_of["fill.x"]
    vs = np.array(initial_vectors(layout, base, 400, seed=5, spread=None)[1:])
    assert vs[:, k].min() < 0.05 and vs[:, k].max() > 0.95
    near = np.array(initial_vectors(layout, base, 400, seed=5)[1:])
    assert near[:, k].min() > 0.9 - RESTART_SPREAD - 1e-12


def test_bench_draws_restarts_from_the_ranges(monkeypatch, tmp_path):
    import adelta.fit.restarts as restarts
    from adelta.evaluate.bench import bench
    seen = {}

    class Stop(Exception):
        pass

    def record(*args, **kwargs):
        seen.update(kwargs)
        raise Stop

    monkeypatch.setattr(restarts, "initial_vectors", record)
    with pytest.raises(Stop):
        bench("corpus/disk.adsl", "targets/disk.png", size=(16, 16), restarts=1, iters=1, backend="numpy")
    assert "spread" in seen and seen["spread"] is None


# ------------------------------------------------------------------ outputs

def test_fitted_adsl_keeps_init_in(tmp_path):
    path = _write(tmp_path, SOURCE)
    target = np.ones((16, 16, 3))
    result = fit(path, target, tmp_path / "out", iters=2, backend="numpy", prune=False)
    text = (tmp_path / "out" / "fitted.adsl").read_text()
    assert "in [0.02, 0.6] init in [0.2, 0.3];" in text
    assert "in [0.0, 1.0] init in [0.3, 0.7];" in text
    again = Shader.load(str(tmp_path / "out" / "fitted.adsl"))
    assert again.layout.by_name["radius"].init_range == (0.2, 0.3)
    assert np.array_equal(again.layout.init_vector(), result.vector)


def test_a_size_spanning_decades_is_drawn_within_a_factor_not_near_its_bottom():
    # issue 21: celtic_knot's stroke width 0.008 in [0.001, 0.05], drawn within 15% of the range,
    # fell below 0.004 (sub-pixel at 320x320: a near-blank picture) in 4 of 8 restarts
    layout = Shader.load("corpus/celtic_knot.adsl").layout
    base = layout.init_vector()
    vs = np.array(initial_vectors(layout, base, 400, seed=0)[1:])
    stroke = vs[:, layout.component("stroke_width")]
    assert stroke.min() > 0.004 and stroke.max() < 0.016
    assert stroke.min() < 0.005 and stroke.max() > 0.013   # still spread over the factor
    centre = vs[:, layout.component("ring_center[0].x")]   # a range from 0: as before
    assert np.abs(centre - base[layout.component("ring_center[0].x")]).max() <= RESTART_SPREAD + 1e-12
