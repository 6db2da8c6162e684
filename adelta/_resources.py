"""Where adelta finds the files it ships beside its code.

The ADSL grammar lives at the repository root, ``grammar/adsl.lark``, not
inside the package.  An editable install (what ``scripts/bootstrap.sh``
does) runs the package from the checkout, so the grammar sits next to the
``adelta`` folder.  A regular install copies it through ``setup.cfg``'s
``[options.data_files]`` to ``<prefix>/share/adelta/grammar/adsl.lark``.
``grammar_path()`` looks in those places, in that order.
"""

from __future__ import annotations

import site
import sys
from pathlib import Path

GRAMMAR_NAME = "adsl.lark"


def _grammar_candidates() -> list[Path]:
    repo_root = Path(__file__).resolve().parent.parent
    candidates = [repo_root / "grammar" / GRAMMAR_NAME]
    prefixes = [sys.prefix, getattr(site, "USER_BASE", None), sys.base_prefix]
    for prefix in prefixes:
        if prefix:
            path = Path(prefix) / "share" / "adelta" / "grammar" / GRAMMAR_NAME
            if path not in candidates:
                candidates.append(path)
    return candidates


def grammar_path() -> Path:
    """The path of ``adsl.lark``: the checkout's copy first, then an
    installed one.  Raises FileNotFoundError listing where it looked."""
    candidates = _grammar_candidates()
    for path in candidates:
        if path.is_file():
            return path
    looked = ", ".join(str(p) for p in candidates)
    raise FileNotFoundError(f"the ADSL grammar {GRAMMAR_NAME} was not found (looked in: {looked}); "
                            "reinstall adelta")
