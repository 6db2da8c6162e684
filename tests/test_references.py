"""A clone makes sense alone: its tracked text files refer only to files in
the clone (issue 20, item 16).

A reference is a path-like word: one that climbs out of its directory
(``../x``), or one whose first component is a top-level directory of the
repository (``docs/``, ``adelta/``, ...) or one of the places outside it
that notes and contracts used to live in (``notes/``, ``spec/``,
``shared/``, ``paper/``). Each must exist in the clone (resolved from the
repository root, or from the referring file's directory for ``../``) and
must not leave it. Placeholders (``OUTDIR/params.json``,
``targets/NAME.png``) and paths relative
to the corpus (``raymarch/sphere_march.adsl``) are not references by this
rule.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUTSIDE = ("notes", "spec", "shared", "paper")
TEXT_SUFFIXES = {".py", ".md", ".cfg", ".toml", ".adsl", ".glsl", ".lark", ".sh", ".txt", ".ini", ".yml",
                 ".yaml", ".json", ""}
# a run of path characters with at least one slash, not inside a longer word or URL
PLACEHOLDER = re.compile(r"[A-Z][A-Z0-9_]+")  # OUTDIR/..., targets/NAME.png, results/backends-DATE.md
PATH_WORD = re.compile(r"(?<![\w./:~$-])((?:\.\./)+[\w.-][\w./-]*|[A-Za-z_][\w.-]*/[\w./-]*[\w-])")


def tracked_text_files() -> list[Path]:
    out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    files = [ROOT / name for name in out.decode().split("\0") if name]
    this = Path(__file__).resolve()  # its examples of dangling references are on purpose
    return [f for f in files if f.suffix in TEXT_SUFFIXES and f.is_file() and f.resolve() != this]


def top_level_dirs() -> set[str]:
    return {f.relative_to(ROOT).parts[0] for f in tracked_text_files() if len(f.relative_to(ROOT).parts) > 1}


def dangling_references(path: Path, text: str, tops: set[str]) -> list[str]:
    """``LINE: reference`` for each reference in ``text`` (the file
    ``path``) to a path outside the clone or missing from it."""
    found = []
    for m in PATH_WORD.finditer(text):
        ref = m.group(1).rstrip(".")
        line = text.count("\n", 0, m.start()) + 1
        if ref.startswith("../"):
            target = (path.parent / ref).resolve()
            if ROOT not in target.parents and target != ROOT or not target.exists():
                found.append(f"{line}: {ref}")
            continue
        parts = ref.split("/")
        if any(PLACEHOLDER.fullmatch(piece) for p in parts for piece in re.split(r"[-.]", p)):
            continue
        first = parts[0]
        if first in OUTSIDE or first in tops:
            if not (ROOT / ref).exists():
                found.append(f"{line}: {ref}")
    return found


def test_dangling_references_are_found():
    """The scanner sees the kinds of reference the issue found."""
    tops = top_level_dirs()
    doc = ROOT / "docs" / "language.md"
    text = ("the contract is `../shared/spec/adsl.md`, section 1\n"
            "# DRJIT_LIBLLVM_PATH (notes/stack.md).\n"
            "see spec/adsl.md and docs/no_such_page.md\n"
            "fine: docs/language.md, ../README.md, corpus/disk.adsl, OUTDIR/params.json,\n"
            "targets/NAME.png, raymarch/box_march.adsl\n")
    assert dangling_references(doc, text, tops) == [
        "1: ../shared/spec/adsl.md", "2: notes/stack.md", "3: spec/adsl.md", "3: docs/no_such_page.md"]


def test_tracked_files_refer_only_to_files_in_the_clone():
    tops = top_level_dirs()
    problems = []
    for f in tracked_text_files():
        try:
            text = f.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        problems += [f"{f.relative_to(ROOT)}:{p}" for p in dangling_references(f, text, tops)]
    assert not problems, "references to paths outside the clone or missing from it:\n" + "\n".join(problems)
