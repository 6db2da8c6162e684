"""A regular (non-editable) install works outside the checkout.

The package is built from a copy of its sources (so the checkout gets no
build/ folder) with the machine's setuptools and wheel (no network: no
build isolation, no dependencies), installed into a folder of its own, and
run from another directory with that folder first on the path: everything
the package reads at run time (the grammar) must have travelled with it.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_regular_install_renders_from_another_directory(tmp_path):
    src = tmp_path / "src"
    shutil.copytree(ROOT / "adelta", src / "adelta", ignore=shutil.ignore_patterns("__pycache__"))
    for name in ("setup.cfg", "pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    site = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--disable-pip-version-check", "--no-deps",
                    "--no-build-isolation", "--target", str(site), str(src)], check=True)
    assert (site / "adelta" / "parser" / "adsl.lark").is_file()
    shutil.rmtree(src)  # nothing may be read from the build's sources
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = dict(os.environ, PYTHONPATH=str(site), XDG_CACHE_HOME=str(tmp_path / "cache"))
    where = subprocess.run([sys.executable, "-c", "import adelta; print(adelta.__file__)"], cwd=work, env=env,
                           capture_output=True, text=True, check=True).stdout.strip()
    assert Path(where).resolve().is_relative_to(site.resolve()), where
    out = work / "disk.png"
    run = subprocess.run([sys.executable, "-m", "adelta.cli", "render", str(ROOT / "corpus" / "disk.adsl"),
                          "--size", "16x16", "--backend", "numpy", "-o", str(out)],
                         cwd=work, env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert out.stat().st_size > 0
