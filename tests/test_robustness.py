"""Robustness (issue "Robustness: a fuzzed front end, hostile images and
parameter files, numerical extremes, safe outputs").

1. Parameter files through the command line (``adelta render ... --params
   P.json``): not JSON, an unknown name, a wrong length, a wrong type, NaN
   and Infinity are errors (exit 2, the file and the key named, no
   traceback, no output written); a value outside its range is a warning
   naming the key (exit 0, the image written).
2. Safe outputs through ``render -o``: a missing directory, an unwritable
   one, the input's own path (directly, through ``..`` and through a
   symbolic link, and the parameter file), an existing directory and an
   unknown extension are refused with exit 2 naming the output, leave the
   inputs as they were and no temporary file behind.  (Hostile images read
   through ``adelta.io.images.read_image`` are tested in tests/test_io.py.)
3. Numerical extremes: every corpus shader (``corpus/**/*.adsl``) at its
   initial values, at the ends of its ranges, at 1e-6 and 1e6 times its
   bounded parameters, and with degenerate geometry (zero radii and widths,
   coincident centres on a pixel centre) renders finite images on the
   numpy backend (fp32 and fp64) and on OpenCL (fp32 and fp64), and its
   gradients (Aδ and plain AD, numpy, fp32 and fp64, every parameter
   component) are finite.  The largest fp32/fp64 difference per shader is
   printed (``pytest -s``) by the last test of this file.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np
import pytest

from adelta.api import Shader, get_backend
from adelta.cli import main
from adelta.runtime.backend import EvalInputs
from adelta.ir.ops import Op
from adelta.transform.gradient import Wrt

ROOT = Path(__file__).resolve().parent.parent
DISK = ROOT / "corpus" / "disk.adsl"
CORPUS = sorted((ROOT / "corpus").rglob("*.adsl"))


def run_cli(capsys, *argv) -> tuple[int, str]:
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    return code, err


def render_args(out, params=None, shader=DISK):
    args = ["render", shader, "--size", "8x8", "--backend", "numpy", "-o", out]
    if params is not None:
        args += ["--params", params]
    return args


def leftovers(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir() if ".tmp" in p.name)


# ---------------------------------------------------------------- 1. parameter files

BAD_PARAM_FILES = [
    # (id, file contents, the key the message must name (None: not JSON), message fragment)
    ("not_json", "{radius: 0.2}", None, r"not valid JSON at line 1:2"),
    ("not_json_truncated", '{"radius": 0.2', None, r"not valid JSON"),
    ("not_json_binary", b"\x89PNG\r\n\x1a\n\x00\x00", None, r"(not UTF-8|not valid JSON)"),
    ("empty", "", None, r"not valid JSON"),
    ("top_level_list", "[0.5, 0.5]", None, r"expected a JSON object"),
    ("unknown_name", '{"radiuss": 0.2}', "radiuss", r"unknown parameter 'radiuss'.*did you mean 'radius'"),
    ("unknown_name_far", '{"zzz": 0.2}', "zzz", r"unknown parameter 'zzz'"),
    ("wrong_length_short", '{"center": [0.5]}', "center", r"expected a list of 2 numbers, got a list of 1"),
    ("wrong_length_long", '{"fill": [0.1, 0.2, 0.3, 0.4]}', "fill", r"list of 3 numbers, got a list of 4"),
    ("wrong_type_string", '{"center": "0.5, 0.5"}', "center", r"got a string"),
    ("wrong_type_bool", '{"radius": true}', "radius", r"got a boolean"),
    ("wrong_type_null", '{"radius": null}', "radius", r"got null"),
    ("wrong_type_list_for_float", '{"radius": [0.2]}', "radius", r"expected a number, got a list"),
    ("wrong_type_component", '{"center": [0.5, "x"]}', "center", r"center.y is a string"),
    ("wrong_type_object", '{"back": {"r": 1}}', "back", r"got an object"),
    ("nan", '{"radius": NaN}', "radius", r"radius is NaN"),
    ("infinity", '{"radius": Infinity}', "radius", r"radius is infinite"),
    ("minus_infinity_component", '{"center": [0.5, -Infinity]}', "center", r"center.y is infinite"),
    ("overflowing_number", '{"radius": 1e999}', "radius", r"infinite"),
    ("huge_integer", '{"radius": ' + "9" * 400 + "}", "radius", r"infinite"),
    ("duplicate_key", '{"radius": 0.2, "radius": 0.3}', "radius", r"more than once"),
]


@pytest.mark.parametrize("contents,key,pattern", [c[1:] for c in BAD_PARAM_FILES],
                         ids=[c[0] for c in BAD_PARAM_FILES])
def test_bad_parameter_file_is_an_error_naming_the_file_and_key(tmp_path, capsys, contents, key, pattern):
    params = tmp_path / "P.json"
    if isinstance(contents, bytes):
        params.write_bytes(contents)
    else:
        params.write_text(contents)
    out = tmp_path / "out.png"
    code, err = run_cli(capsys, *render_args(out, params))
    assert code == 2, err
    first = err.splitlines()[0]
    assert first.startswith(f"{params}: error: "), err
    assert re.search(pattern, first), err
    if key is not None:
        assert f"'{key}'" in first, err
    assert not out.exists()
    assert leftovers(tmp_path) == []


def test_missing_parameter_file(tmp_path, capsys):
    params = tmp_path / "nope.json"
    code, err = run_cli(capsys, *render_args(tmp_path / "out.png", params))
    assert code == 2 and err.startswith(f"{params}: error: ") and "no such file" in err, err


def test_parameter_file_that_is_a_directory(tmp_path, capsys):
    code, err = run_cli(capsys, *render_args(tmp_path / "out.png", tmp_path))
    assert code == 2 and err.startswith(f"{tmp_path}: error: "), err


@pytest.mark.parametrize("contents,key", [
    ('{"radius": 5.0}', "radius"),
    ('{"center": [0.5, -3.0]}', "center"),
    ('{"radius": 0.6000001}', "radius"),
])
def test_out_of_range_value_warns_and_renders(tmp_path, capsys, contents, key):
    params = tmp_path / "P.json"
    params.write_text(contents)
    out = tmp_path / "out.npy"
    code, err = run_cli(capsys, *render_args(out, params))
    assert code == 0, err
    assert err.startswith(f"{params}: warning: "), err
    assert f"'{key}'" in err and "outside its range" in err, err
    img = np.load(out)
    assert img.shape == (8, 8, 3) and np.isfinite(img).all()
    # the value is used, not clamped to the range
    want = Shader.load(str(DISK)).render((8, 8), json.loads(contents))
    np.testing.assert_array_equal(img, want)


def test_in_range_parameter_file_has_no_warning(tmp_path, capsys):
    params = tmp_path / "P.json"
    params.write_text('{"radius": 0.6, "center": [0.0, 1.0], "back": [-5.0, 7.0, 1e30]}')
    code, err = run_cli(capsys, *render_args(tmp_path / "out.npy", params))
    assert code == 0 and err == "", err


# ---------------------------------------------------------------- 2. safe outputs

def test_render_to_a_missing_directory(tmp_path, capsys):
    out = tmp_path / "missing" / "out.png"
    code, err = run_cli(capsys, *render_args(out))
    assert code == 2, err
    assert err.startswith(f"{out}: error: ") and "does not exist" in err, err
    assert not out.parent.exists()


def test_render_below_a_file(tmp_path, capsys):
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    out = blocker / "out.png"
    code, err = run_cli(capsys, *render_args(out))
    assert code == 2 and err.startswith(f"{out}: error: "), err
    assert blocker.read_text() == "x"


def _unwritable_dir(tmp_path: Path) -> Path:
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o555)
    if os.access(d, os.W_OK):  # root ignores permission bits: use a directory no one may create files in
        d.chmod(0o755)
        d = Path("/proc/self")
        assert not os.access(d, os.W_OK)
    return d


def test_render_to_an_unwritable_directory(tmp_path, capsys):
    d = _unwritable_dir(tmp_path)
    out = d / "out.png"
    try:
        code, err = run_cli(capsys, *render_args(out))
        assert code == 2, err
        assert err.startswith(f"{out}: error: ") and "not writable" in err, err
        assert not out.exists()
    finally:
        if d != Path("/proc/self"):
            d.chmod(0o755)


def test_render_to_an_existing_directory(tmp_path, capsys):
    code, err = run_cli(capsys, *render_args(tmp_path))
    assert code == 2 and err.startswith(f"{tmp_path}: error: ") and "directory" in err, err


@pytest.fixture
def shader_copy(tmp_path) -> Path:
    p = tmp_path / "disk.adsl"
    p.write_bytes(DISK.read_bytes())
    return p


@pytest.mark.parametrize("how", ["same", "dotdot", "symlink", "hardlink"])
def test_render_over_the_input_is_refused(tmp_path, capsys, shader_copy, how):
    before = shader_copy.read_bytes()
    if how == "same":
        out = shader_copy
    elif how == "dotdot":
        (tmp_path / "sub").mkdir()
        out = tmp_path / "sub" / ".." / "disk.adsl"
    elif how == "symlink":
        out = tmp_path / "link.png"
        out.symlink_to(shader_copy)
    else:
        out = tmp_path / "hard.png"
        os.link(shader_copy, out)
    code, err = run_cli(capsys, *render_args(out, shader=shader_copy))
    assert code == 2, err
    assert err.startswith(f"{out}: error: ") and "refusing to overwrite the input" in err, err
    assert shader_copy.read_bytes() == before
    assert leftovers(tmp_path) == []


def test_render_over_the_parameter_file_is_refused(tmp_path, capsys):
    params = tmp_path / "P.png"
    params.write_text('{"radius": 0.3}')
    code, err = run_cli(capsys, *render_args(params, params))
    assert code == 2 and "refusing to overwrite the input" in err, err
    assert params.read_text() == '{"radius": 0.3}'


@pytest.mark.parametrize("name", ["out.xyz", "out", "out.png.bak", "out.PNGX"])
def test_render_to_an_unknown_extension(tmp_path, capsys, name):
    out = tmp_path / name
    code, err = run_cli(capsys, *render_args(out))
    assert code == 2, err
    assert err.startswith(f"{out}: error: "), err
    assert not out.exists()
    assert leftovers(tmp_path) == []


def test_render_replaces_an_existing_output_atomically(tmp_path, capsys):
    out = tmp_path / "out.npy"
    out.write_bytes(b"old")
    code, err = run_cli(capsys, *render_args(out))
    assert code == 0, err
    assert np.load(out).shape == (8, 8, 3)
    assert leftovers(tmp_path) == []


# ---------------------------------------------------------------- 2b. numeric options (issue 20, items 10, 13, 17)

ROOT_TARGET = ROOT / "targets" / "disk.png"

# The cases the issue names: each was accepted (exit 0, or a NaN output).
BAD_OPTION_VALUES = [
    ("render", "--time", "nan"), ("render", "--time", "inf"), ("render", "--time", "-inf"),
    ("render", "--repeat", "0"), ("render", "--repeat", "-3"),
    ("grad", "--step", "0"), ("grad", "--samples", "0"), ("grad", "--rv-scale", "-1"),
    ("grad", "--repeat", "0"), ("fit", "--rv-scale", "-1"), ("fit", "--time", "nan"),
    ("bench", "--restarts", "0"), ("bench", "--time-budget", "-1"), ("metric", "--samples-lhs", "0"),
    ("metric", "--half-length", "inf"), ("metric", "--step", "1e-2,0"), ("bench", "--fd-steps", "nan"),
]


def _command_line(command, option, value, tmp_path):
    grad = ["--param", "radius", "--method", "fd"] if command == "grad" else []
    target = [ROOT_TARGET] if command in ("fit", "bench") else []
    size = ["--size", "8x8"] if command in ("render", "grad", "metric") else []
    out = [] if command == "metric" else ["-o", tmp_path / "out"]
    return [command, DISK, *target, *size, *grad, "--backend", "numpy", *out, option, value]


@pytest.mark.parametrize("command,option,value", BAD_OPTION_VALUES,
                         ids=[f"{c}{o}={v}" for c, o, v in BAD_OPTION_VALUES])
def test_meaningless_option_value_is_an_error_naming_the_option(tmp_path, capsys, command, option, value):
    code, err = run_cli(capsys, *_command_line(command, option, value, tmp_path))
    assert code == 2, err
    assert f"argument {option}: " in err or err.startswith(f"adelta {command}: error: {option}"), err
    assert not (tmp_path / "out").exists()


def _numeric_options():
    """(command, option, rule) for every option of every command with a
    value rule: an option added later is covered without a new line here."""
    from adelta.cli.parser import build_parser
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    for command, parser in sub.choices.items():
        for action in parser._actions:
            if action.option_strings and getattr(action.type, "rule", None) is not None:
                yield command, action.option_strings[-1], action.type.rule.__name__


BAD_BY_RULE = {
    "finite_number": ["nan", "inf", "-inf", "x"],
    "positive_number": ["0", "-1e-3", "nan", "inf", "x"],
    "count": ["0", "-3", "1.5", "nan"],
    "seed_value": ["-1", "1.5"],
    "integer": ["1.5", "x"],
    "_number_list_text": ["0", "1e-2,-1", "nan", ","],
    "_rv_scale_text": ["0", "-1", "0.05,radius=-2", "nan"],
}


def test_every_numeric_option_has_a_rule():
    from adelta.cli.parser import build_parser
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    plain = [(c, a.option_strings[-1]) for c, p in sub.choices.items() for a in p._actions
             if a.type in (int, float)]
    assert plain == []
    rules = {r for _, _, r in _numeric_options()}
    assert rules <= set(BAD_BY_RULE), rules
    assert {"finite_number", "positive_number", "count", "seed_value", "_rv_scale_text"} <= rules


@pytest.mark.parametrize("command,option,rule", list(_numeric_options()),
                         ids=[f"{c}{o}" for c, o, _ in _numeric_options()])
def test_every_numeric_option_refuses_what_its_rule_refuses(tmp_path, capsys, command, option, rule):
    for value in BAD_BY_RULE[rule]:
        code, err = run_cli(capsys, *_command_line(command, option, value, tmp_path))
        assert code == 2, (value, err)
        assert option in err, (value, err)


def test_negative_and_scientific_values_follow_their_option(tmp_path, capsys):
    out = tmp_path / "t.npy"
    code, err = run_cli(capsys, *render_args(out), "--time", "-1e-3")
    assert code == 0, err
    code, err = run_cli(capsys, *render_args(out), "--time", "-.5")
    assert code == 0, err
    # refused for its value, not read as an option ("expected one argument")
    code, err = run_cli(capsys, "grad", DISK, "--size", "8x8", "--param", "radius", "--method", "fd",
                        "--step", "-1e-3", "-o", out)
    assert code == 2 and "must be a positive number" in err and "expected one argument" not in err, err


def test_python_api_refuses_what_the_options_refuse():
    from adelta.diagnostics import AdeltaError
    from adelta.fit import fit
    shader = Shader.load(str(DISK))
    for kw in ({"step": 0.0, "method": "fd"}, {"samples": 0, "method": "spsa"}, {"time": float("nan")},
               {"rv_scale": -1.0, "random_vars": True}):
        with pytest.raises(AdeltaError):
            shader.grad((4, 4), "radius", **kw)
    with pytest.raises(AdeltaError, match="time"):
        shader.render((4, 4), time=float("inf"))
    for size in ((0, 4), (4, -1), (4.5, 4), (4,)):
        with pytest.raises(AdeltaError, match="bad size"):
            shader.render(size)
    for kw in ({"iters": 0}, {"restarts": -3}, {"time": float("nan")}, {"step": 0.0}, {"rv_scale": "0.05,radius=0"}):
        with pytest.raises(AdeltaError):
            fit(str(DISK), str(ROOT_TARGET), None, **kw)


@pytest.fixture
def imported_plain(tmp_path):
    """shadertoy_plain.glsl with CELL (a divisor) a parameter in [0, 0.5]."""
    out = tmp_path / "plain.adsl"
    assert main(["import", str(ROOT / "corpus" / "shadertoy_plain.glsl"), "--param", "CELL=0:0.5",
                 "--quiet", "-o", str(out)]) == 0
    params = tmp_path / "low.json"
    params.write_text('{"CELL": 0.0}')
    return out, params


@pytest.mark.parametrize("command", ["render", "grad"])
def test_render_with_no_finite_pixel_is_an_error_naming_the_parameter(tmp_path, capsys, imported_plain, command):
    shader, params = imported_plain
    out = tmp_path / "out.npy"
    extra = ["--param", "CELL"] if command == "grad" else []
    code, err = run_cli(capsys, command, shader, "--size", "16x16", "--backend", "numpy", "--params", params,
                        *extra, "-o", out)
    assert code == 2, err
    assert "every pixel of the render is NaN or infinite" in err, err
    assert "CELL = 0" in err and "low end of its range" in err, err
    assert not out.exists()


def test_import_infers_no_range_end_where_the_shader_is_not_finite(tmp_path, capsys):
    out = tmp_path / "plain.adsl"
    code, err = run_cli(capsys, "import", ROOT / "corpus" / "shadertoy_plain.glsl", "--param", "CELL", "-o", out)
    assert code == 0, err
    shader = Shader.load(str(out))
    p = shader.layout.by_name["CELL"]
    assert 0.0 < p.lo < p.init[0] < p.hi, (p.lo, p.hi)
    assert "CELL = 0.0 does not render finite values" in err, err
    for end in (p.lo, p.hi):
        assert np.isfinite(shader.render((24, 16), {"CELL": end})).all()


def test_grad_rv_scale_takes_per_parameter_scales(tmp_path, capsys):
    out = tmp_path / "g.npy"
    base = ["grad", DISK, "--size", "16x16", "--backend", "numpy", "--param", "radius", "--random-vars", "-o", out]
    code, err = run_cli(capsys, *base, "--rv-scale", "0.05,radius=2")
    assert code == 0, err
    shader = Shader.load(str(DISK))
    want = shader.grad((16, 16), "radius", random_vars=True, rv_scale="0.05,radius=2")
    np.testing.assert_array_equal(np.load(out), want)
    assert not np.array_equal(want, shader.grad((16, 16), "radius", random_vars=True, rv_scale=0.05))
    code, err = run_cli(capsys, *base, "--rv-scale", "0.05,nope=2")
    assert code == 2 and "unknown parameter 'nope'" in err, err


@pytest.mark.parametrize("comp,width", [("radius", 0.6 - 0.02), ("back.x", 1.0)])
def test_grad_step_is_range_normalised(comp, width):
    """--step is a fraction of the component's range (fit's unit); parameter
    units for an unbounded one; the map stays d/d(parameter)."""
    shader = Shader.load(str(DISK))
    size, step = (16, 16), 0.05
    vec = shader.layout.init_vector()
    i = shader.layout.component(comp)
    h = step * width
    up, down = vec.copy(), vec.copy()
    up[i] += h
    down[i] -= h
    want = (shader.render(size, up).astype(np.float64).sum(axis=2)
            - shader.render(size, down).astype(np.float64).sum(axis=2)) / (2 * h)
    got = shader.grad(size, comp, method="fd", step=step)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-3)
    from adelta.cli.parser import build_parser
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    assert "range-normalised" in next(a for a in sub.choices["grad"]._actions if a.dest == "step").help


def test_fit_target_of_another_aspect_ratio_is_an_error_unless_resampled(tmp_path, capsys):
    wide = tmp_path / "wide.png"
    from adelta.io.images import write_image
    write_image(wide, np.ones((16, 32, 3), np.float32))
    for command in ("fit", "bench"):
        code, err = run_cli(capsys, command, DISK, wide, "--size", "16x16", "-o", tmp_path / "out")
        assert code == 2, err
        assert err.startswith(f"{wide}: error: ") and "aspect ratio" in err and "--resample" in err, err
    from adelta.cli.parser import build_parser
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    for command in ("fit", "bench"):
        assert any(a.dest == "resample" for a in sub.choices[command]._actions), command


def test_fit_reports_a_converted_target(tmp_path, capsys):
    import OpenImageIO as oiio
    grey = tmp_path / "grey.png"
    buf = oiio.ImageBuf(oiio.ImageSpec(8, 8, 1, oiio.UINT8))
    assert buf.write(str(grey))
    code, err = run_cli(capsys, "fit", DISK, grey, "--size", "16x16", "--iters", "1", "--backend", "numpy",
                        "--no-random-vars", "--quiet", "-o", tmp_path / "out")
    assert code == 0, err
    assert f"{grey}: note: the image was converted: grey expanded to RGB, upsampled from 8x8 to 16x16" in err, err


# ---------------------------------------------------------------- 3. numerical extremes

SIZE = (16, 16)                     # pixel centres (i + 0.5) / 16 are exact binary fractions
PIXEL_CENTRE = (8.5 / 16, 8.5 / 16)  # a 2D centre exactly on a pixel centre
ZERO_NAMES = ("radius", "half_width", "half_size", "width", "ratio")
# At its initial values a corpus shader's per-pixel Aδ gradient is a colour
# jump (at most 3 for R+G+B) over the parameter change that moves an edge by
# one pixel (1/16 of the image here): tens, never thousands.
INIT_PEAK_LIMIT = 1e4


def _variants(shader: Shader) -> dict[str, np.ndarray]:
    """Parameter vectors at the extremes for one shader."""
    layout = shader.layout
    init = layout.init_vector()
    lo, hi = layout.lo_hi()
    bounded = ~np.isnan(lo) & ~np.isnan(hi)
    out = {"init": init.copy()}
    out["lo"] = np.where(bounded, lo, init)
    out["hi"] = np.where(bounded, hi, init)
    out["x1e-6"] = np.where(bounded, init * 1e-6, init)
    out["x1e6"] = np.where(bounded, init * 1e6, init)
    out["lo_x1e-6"] = np.where(bounded, lo * 1e-6, init)
    out["hi_x1e6"] = np.where(bounded, hi * 1e6, init)
    degenerate = init.copy()
    for p in layout.params:
        off = layout.offsets[p.name]
        if any(z in p.name for z in ZERO_NAMES):
            degenerate[off:off + p.size] = 0.0
        if "center" in p.name:
            if p.ncomp == 2:
                degenerate[off:off + p.size] = np.tile(PIXEL_CENTRE, p.size // 2)
            else:  # a 3D centre at the origin (the camera of the corpus's 3D scenes)
                degenerate[off:off + p.size] = 0.0
    out["degenerate"] = degenerate
    coincident = init.copy()
    for p in layout.params:
        off = layout.offsets[p.name]
        if "center" in p.name and p.array_len:
            coincident[off:off + p.size] = np.tile(init[off:off + p.ncomp], p.array_len)
    out["coincident"] = coincident
    return out


def _all_gradients(shader: Shader, vec, method: str, fp64: bool) -> np.ndarray:
    """d(R+G+B)/d(every component) per pixel: [components, H, W], from one
    gradient program with every component (what Shader.grad evaluates per
    component)."""
    n = shader.layout.size
    wrt = [Wrt(Op.PARAM, i) for i in range(n)]
    prog = shader.gradient_program(wrt, method)
    w, h = SIZE
    dtype = np.float64 if fp64 else np.float32
    seeds = {c: np.ones((h, w), dtype) for c in "rgb"}
    inputs = EvalInputs(vec, shader.uniforms(w, h), seeds=seeds)
    out = get_backend("numpy").evaluate(prog, w, h, inputs, dtype=dtype)
    return np.stack([np.asarray(out[x.name])[::-1] for x in wrt])


def _first_component(shader: Shader) -> str:
    p = shader.layout.params[0]
    return p.component_names()[0]


@pytest.fixture(scope="module")
def opencl():
    return get_backend("opencl")  # PoCL is required: fail, never skip


@pytest.mark.parametrize("path", CORPUS, ids=[p.stem for p in CORPUS])
def test_corpus_shader_at_numerical_extremes_is_finite(path, opencl):
    shader = Shader.load(str(path))
    comp = _first_component(shader)
    k = shader.layout.component(comp)
    report = {"render32_64": 0.0, "grad32_64": 0.0, "opencl_numpy": 0.0, "worst": "-",
              "init_peak": 0.0}
    problems = []
    for name, vec in _variants(shader).items():
        img = {}
        for fp64 in (False, True):
            for backend in ("numpy", "opencl"):
                r = shader.render(SIZE, vec, backend=backend, fp64=fp64)
                if not np.isfinite(r).all():
                    problems.append(f"{name}: {backend} fp{64 if fp64 else 32} render has "
                                    f"{int((~np.isfinite(r)).sum())} non-finite values")
                img[backend, fp64] = r.astype(np.float64)
        d = float(np.nanmax(np.abs(img["numpy", False] - img["numpy", True])))
        if d > report["render32_64"]:
            report["render32_64"], report["worst"] = d, name
        report["opencl_numpy"] = max(report["opencl_numpy"],
                                     float(np.nanmax(np.abs(img["opencl", False] - img["numpy", False]))))
        for method in ("adelta", "ad"):
            grads = {}
            for fp64 in (False, True):
                g = _all_gradients(shader, vec, method, fp64)
                bad = ~np.isfinite(g)
                if bad.any():
                    names = [c for p in shader.layout.params for c in p.component_names()]
                    comps = [names[i] for i in sorted(set(np.nonzero(bad)[0].tolist()))]
                    problems.append(f"{name}: {method} fp{64 if fp64 else 32} gradient non-finite "
                                    f"({int(bad.sum())} values, components {comps[:6]})")
                grads[fp64] = g.astype(np.float64)
                if name == "init" and method == "adelta":
                    peak = float(np.nanmax(np.abs(g)))
                    report["init_peak"] = max(report["init_peak"], peak)
                    if peak > INIT_PEAK_LIMIT:  # spikes (see test_box_march_adelta_gradient_has_no_spikes)
                        problems.append(f"init: adelta fp{64 if fp64 else 32} gradient peak {peak:.3g}")
                # the API's per-component path gives the same map
                one = shader.grad(SIZE, comp, vec, method=method, backend="numpy", fp64=fp64)
                np.testing.assert_allclose(one, g[k].astype(np.float32), rtol=1e-5, atol=1e-5,
                                           err_msg=f"{name} {method} fp64={fp64}")
            with np.errstate(invalid="ignore"):
                report["grad32_64"] = max(report["grad32_64"], float(np.nanmax(np.abs(grads[False] - grads[True]))))
    print(f"\n{path.stem}: max |fp32 - fp64| render {report['render32_64']:.3g} (at {report['worst']}), "
          f"gradient {report['grad32_64']:.3g}; max |opencl - numpy| fp32 render {report['opencl_numpy']:.3g}; "
          f"max |Aδ gradient| at init {report['init_peak']:.3g}")
    assert not problems, "\n".join(problems)


# ---------------------------------------------------------------- regressions found here

# Found by the extremes test's fp32/fp64 report: before f34a583 ("raymarch:
# normals a hair inside the surface"), box_march at its initial values had
# per-pixel Aδ gradients of 1e7-1e8 (fp32) and 1e14-1e16 (fp64) on a few
# pixels (rsqrt(max(x, 1e-38)) = 1e19 and its derivative 5e56 in the
# normal's derivative through sdBox's length(max(q, 0.0)) on the surface),
# while plain AD stayed below 1.
@pytest.mark.parametrize("fp64", [False, True], ids=["fp32", "fp64"])
@pytest.mark.parametrize("comp", ["size.x", "center.z"])
def test_box_march_adelta_gradient_has_no_spikes(comp, fp64):
    shader = Shader.load(str(ROOT / "corpus" / "raymarch" / "box_march.adsl"))
    g = shader.grad((16, 16), comp, method="adelta", backend="numpy", fp64=fp64)
    ad = shader.grad((16, 16), comp, method="ad", backend="numpy", fp64=fp64)
    assert np.abs(ad).max() < 10
    # a silhouette pixel's Aδ gradient is a colour jump (<= 3 for R+G+B)
    # over the parameter change that moves the edge by a pixel: far below 1e4
    assert np.abs(g).max() < 1e4, float(np.abs(g).max())


def test_usage_error_names_the_command_once_as_argparse_does(capsys):
    code, err = run_cli(capsys, "render", DISK, "-o", "x.png")
    assert code == 2
    assert err.splitlines()[0] == "adelta render: error: the following arguments are required: --size", err
    assert "note: see 'adelta render -h'" in err
    assert "adelta: error: adelta" not in err
