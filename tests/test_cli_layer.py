"""The command-line layer and the library (issue 22, item 5): ``fit()`` and
``bench()`` print nothing and report through a progress callback; library
errors name the Python parameter while the command line names the flag;
printing, signal handlers and ``--resume`` live in ``adelta.cli`` only."""

from __future__ import annotations

import ast
import warnings
from pathlib import Path

import numpy as np
import pytest

from adelta.api import Shader
from adelta.cli import main
from adelta.diagnostics import AdeltaError, AdeltaWarning, OptionError
from adelta.evaluate.bench import bench
from adelta.evaluate.metric import gradient_error
from adelta.fit import fit

ROOT = Path(__file__).resolve().parents[1]
DISK = str(ROOT / "corpus" / "disk.adsl")
DISK_PNG = str(ROOT / "targets" / "disk.png")


def _target():
    return Shader.load(DISK).render((16, 16))


def test_fit_prints_nothing_and_reports_every_event_to_its_callback(tmp_path, capfd):
    events = []
    # a start outside the range: a warning; a file target converted to 16x16: a note
    r = fit(DISK, DISK_PNG, tmp_path / "out", size=(16, 16), iters=4, backend="numpy", jobs=1,
            init={"radius": 5.0}, progress=events.append)
    out, err = capfd.readouterr()
    assert out == "" and err == ""
    kinds = [e.kind for e in events]
    assert kinds.index("start") < kinds.index("iteration") and kinds[-1] == "done"
    start = events[kinds.index("start")]
    assert start.plan == (4,) and "disk.adsl to 16x16" in start.message
    its = [e for e in events if e.kind == "iteration"]
    assert [e.iteration for e in its][:5] == list(range(5)) and its[-1].done and its[-1].iteration == 4
    warned = [e.message for e in events if e.kind == "warning"]
    assert "the starting value 5.0 of radius is outside its range [0.02, 0.6]; starting from 0.6" in warned
    assert "best L2" in events[-1].message and r.outdir in events[-1].message


def test_fit_without_a_callback_turns_its_warnings_into_python_warnings(capfd):
    with pytest.warns(AdeltaWarning, match="radius is outside its range"):
        fit(DISK, _target(), None, iters=1, backend="numpy", jobs=1, init={"radius": 5.0})
    assert capfd.readouterr() == ("", "")


def test_bench_prints_nothing_and_reports_to_its_callback(tmp_path, capfd):
    events = []
    r = bench(DISK, DISK_PNG, tmp_path / "b", size="16x16", restarts=2, iters=3, variants="ours",
              backend="numpy", jobs=1, resamples=10, progress=events.append)
    assert capfd.readouterr() == ("", "")
    assert not r.interrupted and (tmp_path / "b" / "table.md").exists()
    kinds = [e.kind for e in events]
    start = events[kinds.index("start")]
    assert kinds[-1] == "done" and start.plan == (3, 3) and "1 variant(s) x 2 restart(s)" in start.message
    finished = {e.restart for e in events if e.kind == "iteration" and e.done}
    assert finished == {0, 1}   # the task indices


def test_the_command_line_prints_the_events_as_before(tmp_path, capsys):
    assert main(["fit", DISK, DISK_PNG, "--size", "16x16", "--iters", "3", "--backend", "numpy",
                 "-o", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith(f"{DISK_PNG}: note: the image was converted")
    assert err[1].startswith("adelta fit: disk.adsl to 16x16, method adelta, 1 restart(s) of 3 iterations")
    assert any(line.startswith("adelta fit: 100% (1/1 restarts done)") for line in err)
    assert any(line.startswith("adelta fit: best L2 ") for line in err)


@pytest.mark.parametrize("call, name", [
    (lambda: fit(DISK, _target(), None, iters=0, backend="numpy"), "iters"),
    (lambda: fit(DISK, _target(), None, time_budget=-1, backend="numpy"), "time_budget"),
    (lambda: fit(DISK, _target(), None, freeze="nope", iters=1, backend="numpy"), "freeze"),
    (lambda: fit(DISK, _target(), None, rv_scale="0.05,nope=1", iters=1, backend="numpy"), "rv_scale"),
    (lambda: fit(DISK, _target(), None, method="newton", backend="numpy"), "method"),
    (lambda: bench(DISK, DISK_PNG, None, restarts=0, backend="numpy"), "restarts"),
    (lambda: bench(DISK, DISK_PNG, None, variants="bogus", backend="numpy"), "variants"),
    (lambda: gradient_error(DISK, (8, 8), half_length=0.0, backend="numpy"), "half_length"),
    (lambda: gradient_error(DISK, (8, 8), samples_rhs=0, backend="numpy"), "samples_rhs"),
])
def test_library_errors_name_the_python_parameter_not_the_flag(call, name):
    with pytest.raises(OptionError) as exc:
        call()
    assert exc.value.name == name and exc.value.message.startswith(name) and "--" not in str(exc.value)


@pytest.mark.parametrize("argv, flag", [
    (["fit", DISK, DISK_PNG, "--size", "16x16", "--iters", "0"], "--iters"),
    (["fit", DISK, DISK_PNG, "--size", "16x16", "--freeze", "nope"], "--freeze: unknown parameter 'nope'"),
    (["fit", DISK, DISK_PNG, "--size", "16x16", "--freeze", "center,radius,fill,back"],
     "--freeze holds every parameter"),
    (["bench", DISK, DISK_PNG, "--size", "16x16", "--variants", "bogus"], "--variants: unknown variant"),
    (["bench", DISK, DISK_PNG, "--size", "16x16", "--variants", "ours", "--dask", "tcp://256.0.0.1:1"],
     "--dask"),
])
def test_the_command_line_names_the_flag(tmp_path, capsys, argv, flag):
    assert main(argv + ["--backend", "numpy", "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert flag in err and "Traceback" not in err, err


def test_an_option_error_crosses_a_process_pool_intact():
    import pickle
    e = pickle.loads(pickle.dumps(OptionError("time_budget", " must be a positive number, got -1")))
    assert isinstance(e, AdeltaError) and e.name == "time_budget" and e.message == "time_budget must be a positive number, got -1"
    assert e.spelled("--time-budget") == "--time-budget must be a positive number, got -1"


def _library_modules():
    for path in sorted((ROOT / "adelta").rglob("*.py")):
        if "cli" not in path.relative_to(ROOT / "adelta").parts:
            yield path, ast.parse(path.read_text(encoding="utf-8"))


def test_only_the_command_line_prints_or_installs_signal_handlers():
    """Outside adelta/cli no module prints, writes to stdout/stderr, or sets a
    signal handler in the calling process (a process pool's worker
    initialiser may ignore SIGINT: the parent stops its workers)."""
    bad = []
    for path, tree in _library_modules():
        workers = {id(node) for fn in ast.walk(tree) if isinstance(fn, ast.FunctionDef)
                   and fn.name == "_init_worker" for node in ast.walk(fn)}
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "print":
                bad.append(f"{path}:{node.lineno}: print")
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
                if node.value.id == "sys" and node.attr in ("stdout", "stderr"):
                    bad.append(f"{path}:{node.lineno}: sys.{node.attr}")
                if node.value.id == "signal" and node.attr == "signal" and id(node) not in workers:
                    bad.append(f"{path}:{node.lineno}: signal.signal")
    assert not bad, sorted(set(bad))


def test_no_library_message_names_a_flag_where_it_names_an_option():
    """An OptionError's detail (the text after the parameter's name) names
    no flag: the command line adds it."""
    bad = []
    for path, tree in _library_modules():
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "OptionError" and node.args:
                name = node.args[0]
                if isinstance(name, ast.Constant) and not name.value.isidentifier():
                    bad.append(f"{path}:{node.lineno}")
                for part in ast.walk(node.args[1]) if len(node.args) > 1 else ():
                    if isinstance(part, ast.Constant) and isinstance(part.value, str) and " --" in part.value:
                        bad.append(f"{path}:{part.lineno}")
    assert not bad, bad


def test_warnings_stay_python_warnings_where_no_callback_is_given():
    from adelta.fit.progress import WARNING, Progress, reporter
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        reporter(None)(Progress(WARNING, message="x moved", where="p.json"))
    assert [str(w.message) for w in caught] == ["p.json: x moved"]
    assert np.isnan(Progress("start").loss)
