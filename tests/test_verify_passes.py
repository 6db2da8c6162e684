"""The IR verifier runs after every pass (issue 22, item 6).

The suite turns checking on (tests/conftest.py), so every program a pass
returns in any test is verified; these tests guard that the hook is there
and that the command line offers it.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from adelta.api import Shader
from adelta.ir import verify
from adelta.ir.ops import Op
from adelta.ir.passes import eliminate_dead_code, rebuild, specialise
from adelta.ir.program import Instr, Program
from adelta.transform.gradient import Wrt

ROOT = Path(__file__).resolve().parents[1]


def test_the_suite_verifies_every_pass():
    assert verify.checking()


def _broken() -> Program:
    """%2 = add of a float and a bool: a type error a pass could make."""
    p = Program()
    p.instrs = [Instr(Op.PARAM, (), "f", 0), Instr(Op.UNIFORM, (), "b", "flag"), Instr(Op.ADD, (0, 1), "f", None)]
    p.spans = [None] * 3
    p.outputs = [("fragColor.r", 2)]
    return p


@pytest.mark.parametrize("run_pass", [eliminate_dead_code, rebuild, lambda p: specialise(p, {})],
                         ids=["dce", "rebuild", "specialise"])
def test_a_pass_returning_a_broken_program_is_stopped(run_pass):
    with pytest.raises(verify.VerifyError, match="does not take operands"):
        run_pass(_broken())


def test_gradient_programs_are_verified_as_gradient_programs():
    shader = Shader.load(ROOT / "corpus" / "disk.adsl")
    before = verify.verified_count()
    g = shader.gradient_program([Wrt(Op.PARAM, i) for i in range(shader.layout.size)], "adelta")
    assert verify.verified_count() > before
    assert verify.stage_of(g) == "gradient" and any(ins.op is Op.NB for ins in g.instrs)
    # the same program checked as a forward one breaks the seed and nb rules: the stage matters
    with pytest.raises(verify.VerifyError, match="(seed in a forward|nb outside a gradient) program"):
        verify.verify(g, "forward")


def test_compile_verify_flag(tmp_path):
    out = tmp_path / "k.cl"
    run = subprocess.run([sys.executable, "-m", "adelta.cli", "compile", str(ROOT / "corpus" / "ring.adsl"),
                          "--emit", "opencl", "--verify", "-o", str(out)], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert "IR verified" in run.stderr and out.stat().st_size > 0
