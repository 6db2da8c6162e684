"""Every corpus shader rendered by adelta (numpy reference backend, fp32 and
fp64) against the independent numpy transcriptions in tests/scenes.py,
pixel for pixel, at the initial values and at other sizes; and the corpus
files' parameters as `adelta info` reports them."""

import json

import numpy as np
import pytest

import scenes
from adelta.api import Shader
from adelta.cli import main

RENDERERS = {
    "disk": scenes.render_disk, "ring": scenes.render_ring, "rect": scenes.render_rect,
    "star": scenes.render_star, "ellipse_circle": scenes.render_disk, "ellipse_ring": scenes.render_ring,
    "olympic_rings": scenes.render_olympic_rings, "celtic_knot": scenes.render_celtic_knot,
}


@pytest.mark.parametrize("name", sorted(RENDERERS))
@pytest.mark.parametrize("size", [(64, 48), (97, 31)])
@pytest.mark.parametrize("fp64", [False, True])
def test_corpus_matches_independent_reference(name, size, fp64):
    shader = Shader.load(f"corpus/{name}.adsl")
    ours = shader.render(size, backend="numpy", fp64=fp64)
    want = RENDERERS[name](size[0], size[1], **scenes.CORPUS_INIT[name]).astype(np.float32)
    assert ours.shape == want.shape == (size[1], size[0], 3)
    differ = np.any(np.abs(ours - want) > 1e-5, axis=-1)
    # fp32 may flip a pixel whose centre lies within rounding of an edge
    assert differ.mean() <= (0.002 if not fp64 else 0.0), (name, differ.sum())


def test_disk_pixels_by_hand():
    shader = Shader.load("corpus/disk.adsl")
    img = shader.render((40, 20), {"center": [1.0, 0.5], "radius": 0.3}, backend="numpy")
    y, x = np.mgrid[0:20, 0:40]
    u = (x + 0.5) / 20
    v = (20 - y - 0.5) / 20  # top row first
    inside = (u - 1.0) ** 2 + (v - 0.5) ** 2 < 0.3 ** 2
    np.testing.assert_allclose(img[inside], np.tile([0.9, 0.2, 0.1], (inside.sum(), 1)), atol=1e-6)
    np.testing.assert_allclose(img[~inside], 1.0)


def test_info_json_reports_dirac_parameters(capsys):
    assert main(["info", "corpus/disk.adsl", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    rows = {p["name"]: p for p in info["params"]}
    assert rows["radius"] == {"name": "radius", "type": "float", "init": 0.25, "range": [0.02, 0.6],
                              "init_range": None, "dirac": True}
    assert rows["center"]["dirac"] and not rows["fill"]["dirac"]
    assert rows["back"]["range"] is None and rows["back"]["init"] == [1.0, 1.0, 1.0]


def test_info_and_compile_ir_of_every_corpus_file(capsys):
    for name in list(RENDERERS) + ["shadertoy_plain"]:
        path = f"corpus/{name}.glsl" if name == "shadertoy_plain" else f"corpus/{name}.adsl"
        assert main(["info", path]) == 0
        assert main(["compile", path, "--emit", "ir"]) == 0
        out = capsys.readouterr().out
        assert "output r = %" in out


def test_render_command_writes_png_and_npy(tmp_path):
    from adelta.io.images import read_image
    png, npy = tmp_path / "d.png", tmp_path / "d.npy"
    assert main(["render", "corpus/disk.adsl", "--size", "32x16", "--backend", "numpy", "-o", str(png)]) == 0
    assert main(["render", "corpus/disk.adsl", "--size", "32x16", "--backend", "numpy", "-o", str(npy),
                 "--repeat", "3", "--timings", str(tmp_path / "t.json")]) == 0
    a = np.load(npy)
    assert a.shape == (16, 32, 3) and a.dtype == np.float32
    np.testing.assert_allclose(read_image(str(png)), a, atol=1 / 255)
    t = json.loads((tmp_path / "t.json").read_text())
    assert t["frames"] == 3 and 0 < t["min_s"] <= t["median_s"]
