"""What every command pays before it does its work (issue 20, item 14).

No timings: the tests count work.  ``info`` must not import the plotting,
colour-science, image or device modules, nor the parts of adelta and the
standard library only evaluation, gradients or errors use, and a second
process must load the parser's LALR tables from the user cache instead of
analysing the grammar again (Lark's ``LALR_Analyzer.compute_lalr`` calls are counted in a
subprocess).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("matplotlib", "colour", "pyopencl", "moderngl", "OpenImageIO", "scipy", "PIL")

# Runs `adelta ARGS...` in this process, counting LALR analyses, and prints
# the count and the heavy top-level modules that got imported.
PROBE = r"""
import json, sys
import lark.parsers.lalr_analysis as analysis
calls = []
original = analysis.LALR_Analyzer.compute_lalr
def counted(self):
    calls.append(1)
    return original(self)
analysis.LALR_Analyzer.compute_lalr = counted
from adelta.cli import main
status = main(sys.argv[1:])
heavy = sorted({m.split(".")[0] for m in sys.modules} & set(%r))
print("PROBE " + json.dumps({"status": status, "analyses": len(calls), "heavy": heavy,
                             "modules": sorted(sys.modules)}))
""" % (HEAVY,)


def probe(cache_home, *args) -> dict:
    env = dict(os.environ, XDG_CACHE_HOME=str(cache_home), PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-c", PROBE, *map(str, args)], capture_output=True, text=True,
                          cwd=ROOT, env=env, timeout=300)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("PROBE ")]
    assert proc.returncode == 0 and lines, proc.stderr
    result = json.loads(lines[-1][len("PROBE "):])
    result["stderr"] = proc.stderr
    return result


def test_second_process_loads_parser_tables_from_cache_without_rebuilding(tmp_path):
    first = probe(tmp_path, "info", "corpus/disk.adsl")
    assert first["status"] == 0
    assert first["analyses"] >= 1                      # the first process analyses the grammar...
    tables = list((tmp_path / "adelta" / "parser").glob("adsl-*.lark"))
    assert len(tables) == 1                            # ...and leaves its tables in the user cache
    assert not [p for p in tables[0].parent.iterdir() if p.name.endswith(".tmp")]
    second = probe(tmp_path, "info", "corpus/star.adsl")
    assert second["status"] == 0
    assert second["analyses"] == 0                     # loaded, not rebuilt


@pytest.mark.parametrize("args, allowed", [
    (("info", "corpus/disk.adsl"), ()),
    (("compile", "corpus/disk.adsl", "--emit", "glsl"), ()),
    (("render", "corpus/disk.adsl", "--size", "16x16", "--backend", "numpy", "-o", "{out}/a.png"),
     ("OpenImageIO",)),
    (("render", "corpus/disk.adsl", "--size", "16x16", "-o", "{out}/b.png"), ("OpenImageIO", "pyopencl")),
    (("grad", "corpus/disk.adsl", "--size", "16x16", "--param", "radius", "--backend", "numpy",
      "-o", "{out}/g.npy"), ()),
], ids=["info", "compile", "render-numpy", "render-opencl", "grad-npy"])
def test_commands_import_no_plotting_colour_or_unused_device_modules(tmp_path, args, allowed):
    result = probe(tmp_path, *[a.format(out=tmp_path) for a in args])
    assert result["status"] == 0
    assert sorted(set(result["heavy"]) - set(allowed)) == []


# Imported by ``info`` before, used only to evaluate, differentiate, time or
# suggest a name in an error: each is imported where it is used.
NOT_FOR_INFO = ("adelta.runtime.numpy", "adelta.transform.gradient", "adelta.transform.jump_classes",
                "adelta.transform.sparsity", "adelta.parser.syntax_errors", "statistics", "difflib")


def test_info_imports_neither_the_evaluator_nor_the_gradient_transform(tmp_path):
    result = probe(tmp_path, "info", "corpus/disk.adsl")
    assert result["status"] == 0
    assert sorted(set(result["modules"]) & set(NOT_FOR_INFO)) == []


def test_parser_works_when_the_cache_cannot_be_written(tmp_path):
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("a file where the cache directory would go\n")
    result = probe(blocker, "info", "corpus/disk.adsl")
    assert result["status"] == 0 and result["stderr"] == ""
    assert result["analyses"] >= 1


def test_damaged_parser_cache_is_rebuilt(tmp_path):
    probe(tmp_path, "info", "corpus/disk.adsl")
    (table,) = (tmp_path / "adelta" / "parser").glob("adsl-*.lark")
    table.write_bytes(table.read_bytes()[:1000])       # a truncated file
    damaged = probe(tmp_path, "info", "corpus/disk.adsl")
    assert damaged["status"] == 0 and damaged["stderr"] == ""
    assert damaged["analyses"] >= 1
    assert probe(tmp_path, "info", "corpus/disk.adsl")["analyses"] == 0   # and rewritten whole


def test_render_works_when_the_cache_cannot_be_written(tmp_path):
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("a file where the cache directory would go\n")
    result = probe(blocker, "render", "corpus/disk.adsl", "--size", "8x8", "--backend", "numpy",
                   "-o", tmp_path / "x.png")
    assert result["status"] == 0 and result["stderr"] == ""
    assert (tmp_path / "x.png").is_file()


def test_pocl_cache_falls_back_to_a_temporary_directory_when_unwritable(monkeypatch, tmp_path):
    from adelta.runtime.opencl import configure_pocl_cache
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("a file where the cache directory would go\n")
    monkeypatch.delenv("POCL_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))
    path = Path(configure_pocl_cache())
    assert path.is_dir() and os.access(path, os.W_OK) and blocker not in path.parents
