"""Suite-wide set-up: the IR verifier checks every program every pass
returns (``adelta.ir.verify.checked``), in this process and, through the
environment, in every ``adelta`` subprocess a test starts."""

from __future__ import annotations

import os

os.environ["ADELTA_VERIFY"] = "1"

from adelta.ir import verify  # noqa: E402  (after the environment is set)

verify.set_checking(True)
