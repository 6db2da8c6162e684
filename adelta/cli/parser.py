"""The ``adelta`` command line's argument parser: every command's options.

Numeric options are checked alike in every command (``_RULES``: finite,
positive, integer counts; adelta.params holds the rules the Python API
shares), and a negative or scientific value may follow its option
(``--time -1e-3``).  A bad command line raises :class:`UsageError`
(``PROG: error: MESSAGE``), which ``adelta.cli.main`` prints.
"""

from __future__ import annotations

import argparse
import re

from adelta.diagnostics import AdeltaError
from adelta.params import (count, finite_number, integer, parse_rv_scale, positive_number,
                           positive_numbers, seed_value)


class UsageError(AdeltaError):
    """A bad command line, said as argparse says it: ``PROG: error: MESSAGE``
    (``adelta render: error: the following arguments are required:
    --size``), with a pointer to ``PROG -h``."""

    def __init__(self, prog: str, message: str):
        self.prog = prog
        super().__init__(message)

    def format(self) -> str:
        return f"{self.prog}: error: {self.message}\n  note: see '{self.prog} -h'"

    def __reduce__(self):
        return (UsageError, (self.prog, self.message))


# A value that starts with '-' and a digit, '.digit', 'inf' or 'nan' is a
# value (``--step -1e-3``, ``--time -.5``, ``--time -inf``, which its rule
# then refuses), never an option: argparse alone knows only ``-1`` and ``-1.5``.
_NEGATIVE_NUMBER = re.compile(r"^-(\.?\d|inf|nan)", re.IGNORECASE)


def _rv_scale_text(what, text):
    parse_rv_scale(text, "--rv-scale")  # per-parameter names are checked against the shader later
    return text


def _number_list_text(what, text):
    positive_numbers(what, text)
    return text


# What each numeric option's value may be, by option name, in every command:
# an option added to any command with one of these names (and no ``type=``
# of its own beyond float or int) gets its rule (``_Parser.add_argument``),
# a ``type=float`` option with another name is checked to be finite and a
# ``type=int`` one to be an integer.  Each rule is an adelta.params
# validator, which the Python API uses too.
_RULES = {
    "--time": finite_number, "--seed": seed_value,
    "--repeat": count, "--samples": count, "--spp": count, "--iters": count, "--restarts": count,
    "--spsa-iters": count, "--jobs": count, "--resamples": count,
    "--samples-rhs": count, "--samples-lhs": count,
    "--step": positive_number, "--lr": positive_number, "--time-budget": positive_number,
    "--half-length": positive_number,
    "--rv-scale": _rv_scale_text, "--fd-steps": _number_list_text, "--spsa-steps": _number_list_text,
}
_COMMAND_RULES = {("metric", "--step"): _number_list_text}  # a list: FD* / SPSA* over the steps


def _argparse_type(rule):
    def parse(text):
        try:
            return rule("", text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    parse.__name__ = rule.__name__
    parse.rule = rule
    return parse


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE_NUMBER

    def add_argument(self, *names, **kwargs):
        kind = kwargs.get("type")
        if kind in (None, float, int) and kwargs.get("action") in (None, "store", "append"):
            command = self.prog.split()[-1]
            rule = next((r for r in (_COMMAND_RULES.get((command, n)) or _RULES.get(n) for n in names) if r),
                        None)
            if rule is None and kind is not None:
                rule = finite_number if kind is float else integer
            if rule is not None:
                kwargs["type"] = _argparse_type(rule)
        return super().add_argument(*names, **kwargs)

    def error(self, message):
        # "argument --rv-scale: --rv-scale must be ..." says the option once
        m = re.match(r"argument (\S+): (.*)", message, re.DOTALL)
        if m and any(m.group(2).startswith(opt + " ") for opt in m.group(1).split("/")):
            message = m.group(2)
        raise UsageError(self.prog, message)


_RESAMPLE_HELP = ("let --size change the target's aspect ratio (stretch it); without it that "
                  "is an error, and any other conversion of the target is reported on stderr")


def _add_common_eval(p, backends=("opencl", "numpy")):
    p.add_argument("--size", required=True, help="image size WIDTHxHEIGHT")
    p.add_argument("--params", metavar="P.json", help="parameter file")
    p.add_argument("--backend", choices=backends, default=None,
                   help="evaluation backend (default: opencl; numpy is the reference)")
    p.add_argument("--time", type=float, default=0.0, help="value of iTime (default 0)")
    p.add_argument("--repeat", type=int, default=1, help="run N times (for --timings)")
    p.add_argument("--timings", metavar="FILE.json", help="write median/min seconds per frame")
    p.add_argument("--fp64", action="store_true", help="evaluate in double precision")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.add_argument("-o", "--output", required=True, metavar="OUT")


def build_parser() -> argparse.ArgumentParser:
    top = _Parser(prog="adelta", description="Differentiate discontinuous shader programs and fit them to images.")
    sub = top.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    p = sub.add_parser("compile", help="dump the IR, OpenCL C or Shadertoy GLSL")
    p.add_argument("file")
    p.add_argument("--emit", choices=("ir", "opencl", "glsl"), required=True)
    p.add_argument("--params", metavar="P.json")
    p.add_argument("--uniforms", action="store_true", help="GLSL: parameters as uniforms")
    p.add_argument("--fp64", action="store_true")
    p.add_argument("--verify", action="store_true",
                   help="run the IR verifier on every program the compile makes (after every pass)")
    p.add_argument("-o", "--output", metavar="OUT")

    p = sub.add_parser("info", help="list the parameters and whether each is a Dirac parameter")
    p.add_argument("file")
    p.add_argument("--json", action="store_true")
    p.add_argument("--size", default=None, metavar="WxH",
                   help="also say, per Dirac parameter, whether the image grid of this size samples "
                        "its discontinuities at the file's values (a 'sampled' column; an unsampled "
                        "one, such as a depth order, gets large random variables in fit); "
                        "evaluated on the numpy backend")

    p = sub.add_parser("render", help="render an image")
    p.add_argument("file")
    _add_common_eval(p, ("opencl", "numpy", "gl"))

    p = sub.add_parser("grad", help="per-pixel gradient map of R+G+B wrt one parameter component")
    p.add_argument("file")
    _add_common_eval(p)
    p.add_argument("--param", required=True, help="component: radius, center.y, r[3]")
    p.add_argument("--method", choices=("adelta", "ad", "fd", "spsa"), default="adelta")
    p.add_argument("--step", type=float, default=None,
                   help="fd/spsa step in range-normalised units: a fraction of each bounded "
                        "component's range, parameter units for an unbounded one (default fd 1e-3, "
                        "spsa 1e-2), as in fit, bench and metric")
    p.add_argument("--samples", type=int, default=1, help="spsa: perturbations averaged")
    p.add_argument("--random-vars", action="store_true", help="perturb Dirac parameters per pixel")
    p.add_argument("--rv-scale", default=None, metavar="S[,NAME=S...]",
                   help="with --random-vars: the random-variable scale as a fraction of each Dirac "
                        "parameter's range (default: chosen per parameter, as in fit); NAME=S sets it "
                        "for one parameter or component, as in fit")
    p.add_argument("--seed", type=int, default=0)

    p = sub.add_parser("import", help="turn a Shadertoy shader's constants into parameters")
    p.add_argument("file", help="Shadertoy GLSL (FILE.glsl)")
    p.add_argument("--param", action="append", metavar="NAME[=LO:HI]",
                   help="a global const or #define number to make a parameter (repeatable); "
                        "without a range one is inferred and reported")
    p.add_argument("--quiet", action="store_true", help="do not report inferred ranges")
    p.add_argument("-o", "--output", required=True, metavar="OUT.adsl")

    p = sub.add_parser("fit", help="fit the parameters to a target image")
    p.add_argument("file", help="the .adsl shader")
    p.add_argument("target", help="the target image (PNG, JPEG, TIFF, EXR, .npy)")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="output directory (created)")
    p.add_argument("--size", default=None, help="fitting size WIDTHxHEIGHT (default: the target's)")
    p.add_argument("--resample", action="store_true", help=_RESAMPLE_HELP)
    p.add_argument("--iters", type=int, default=None,
                   help="iterations per restart, all stages together (default 400, or with "
                        "--time-budget as many as each restart's share of it allows); a restart "
                        "stops sooner only when its best L2 fell by less than 0.1%% (or was below 1e-10, "
                        "an exact fit) in the last max(50, 20%% of its iterations) iterations")
    p.add_argument("--no-early-stop", action="store_true",
                   help="run exactly --iters gradient steps (or the whole share of --time-budget) "
                        "per restart (no convergence stop)")
    p.add_argument("--no-flip-search", action="store_true",
                   help="no flip search: by default, once the random-variable noise has decayed, "
                        "each parameter component whose discontinuities the image grid does not "
                        "sample (a depth order, a crossing) is tried moved alone (and in pairs) "
                        "along its range, and a move that lowers the L2 is kept (method adelta)")
    p.add_argument("--restarts", type=int, default=1,
                   help="restarts, run in parallel (default 1): restart 0 starts from the file's values "
                        "(or --init), the others near them (within 15%% of each range; a size, a range "
                        "inside (0, inf), within 15%% of its logarithm), or from a "
                        "parameter's 'init in [LO, HI]' interval")
    p.add_argument("--seed", type=int, default=0, help="seed of restarts, noise and spsa (default 0)")
    p.add_argument("--method", choices=("adelta", "ad", "fd", "spsa"), default="adelta",
                   help="gradient method (default adelta)")
    p.add_argument("--no-random-vars", action="store_true",
                   help="do not add optimised random variables to the Dirac parameters")
    p.add_argument("--time-budget", type=float, default=None, metavar="SECONDS",
                   help="seconds of wall time, counted once the kernels are built; without --iters "
                        "the restarts share it (each runs until its share of the time left, or "
                        "until it converges); with --iters it only stops them; a fit that ran no "
                        "iteration is an error")
    p.add_argument("--init", default=None, metavar="P.json",
                   help="starting parameters of restart 0 (later restarts draw around them)")
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted fit: start from OUTDIR/params.json with the "
                        "iterations it had left (OUTDIR/summary.json), appending to its loss.csv "
                        "and convergence.png")
    p.add_argument("--backend", choices=("opencl", "numpy"), default=None,
                   help="evaluation backend (default: opencl, or $ADELTA_BACKEND)")
    p.add_argument("--freeze", default=None, metavar="NAME,...",
                   help="parameters or components (center.x) held at their values")
    p.add_argument("--time", type=float, default=0.0, help="value of iTime (default 0)")
    p.add_argument("--step", type=float, default=None,
                   help="fd/spsa step in range-normalised units (default fd 1e-3, spsa 1e-2)")
    p.add_argument("--lr", type=float, default=0.01, help="Adam learning rate (default 0.01)")
    p.add_argument("--rv-scale", default=None, metavar="S[,NAME=S...]",
                   help="initial random-variable scale as a fraction of each Dirac parameter's "
                        "range (default: chosen per parameter at each restart's start: 0.05 where "
                        "the image grid samples its edges, enough to reach a flip where it does "
                        "not, e.g. a depth order); S replaces that for all, NAME=S for one "
                        "parameter or component (0.05,ring_tilt=2)")
    p.add_argument("--loss", choices=("multiscale", "l2"), default="multiscale",
                   help="optimised loss (default multiscale); the reported loss is always L2")
    p.add_argument("--fp64", action="store_true", help="evaluate in double precision")
    p.add_argument("--jobs", type=int, default=None,
                   help="worker processes for the restarts (default: one per core)")
    p.add_argument("--quiet", action="store_true", help="no progress output")

    p = sub.add_parser("metric", help="the paper's gradient error metric (section 7.3) and its standard error")
    p.add_argument("file", help="the .adsl shader")
    p.add_argument("--size", required=True, help="image size WIDTHxHEIGHT")
    p.add_argument("--params", metavar="P.json", help="parameters the line goes through (default: the file's)")
    p.add_argument("--method", choices=("adelta", "ad", "fd", "spsa"), default="adelta")
    p.add_argument("--step", default=None,
                   help="fd/spsa step in range-normalised units; a comma list (1e-1,1e-2,1e-3,1e-4,1e-5) "
                        "reports the best (FD*, SPSA*) (default fd 1e-3, spsa 1e-2)")
    p.add_argument("--samples-rhs", type=int, default=None,
                   help="box-filter samples of the line's ends (default 8000; the paper's 100000 "
                        "take about 12x as long)")
    p.add_argument("--samples-lhs", type=int, default=None,
                   help="midpoint-rule points along the line (default 800; paper 10000)")
    p.add_argument("--half-length", type=float, default=2e-3,
                   help="half length of the line, range-normalised (default 2e-3; paper: 3e-3 for olympic rings)")
    p.add_argument("--lhs-filter", choices=("axis", "box"), default="axis",
                   help="ours: jitter only the axis orthogonal to the gradient's own (axis, default) or both (box)")
    p.add_argument("--random-vars", action="store_true",
                   help="measure the gradient of the image with random variables (averaged over their "
                        "noise: every sample draws it anew, the same at both ends of the line)")
    p.add_argument("--rv-scale", default=None, metavar="S[,NAME=S...]",
                   help="with --random-vars: their scale, as grad and fit take it (default: chosen per "
                        "parameter, as in fit)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--backend", choices=("opencl", "numpy"), default=None,
                   help="evaluation backend (default: opencl, or $ADELTA_BACKEND)")
    p.add_argument("--fp64", action="store_true", help="evaluate in double precision")
    p.add_argument("--time", type=float, default=0.0, help="value of iTime (default 0)")
    p.add_argument("--json", action="store_true",
                   help="print a JSON object (strict JSON: error, standard_error, ...)")
    p.add_argument("--quiet", action="store_true", help="no progress output")

    p = sub.add_parser("bench", help="restarts per method: success times (Table 4) and convergence (Figure 8)")
    p.add_argument("file", help="the .adsl shader")
    p.add_argument("target", help="the target image")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR")
    p.add_argument("--size", default=None, help="fitting size WIDTHxHEIGHT (default: the target's)")
    p.add_argument("--resample", action="store_true", help=_RESAMPLE_HELP)
    p.add_argument("--restarts", type=int, default=4,
                   help="restarts per variant (default 4; paper 100), drawn from the ranges "
                        "(or a parameter's 'init in [LO, HI]')")
    p.add_argument("--iters", type=int, default=300, help="iterations per restart (default 300; paper 2000)")
    p.add_argument("--spsa-iters", type=int, default=None, help="SPSA iterations per restart (default --iters)")
    p.add_argument("--variants", default="ours,ours_norv,fd,fd_norv,spsa,spsa_norv",
                   help="comma list of ours, ours_norv, fd, fd_norv, spsa, spsa_norv, ad; fd/spsa take @STEP "
                        "for one step (default: all but ad)")
    p.add_argument("--fd-steps", default="1e-1,1e-2,1e-3,1e-4,1e-5", help="FD* steps (range-normalised)")
    p.add_argument("--spsa-steps", default="1e-1,1e-2,1e-3,1e-4,1e-5", help="SPSA* steps (range-normalised)")
    p.add_argument("--time-budget", type=float, default=None, metavar="S", help="wall seconds per restart")
    p.add_argument("--include-init", action="store_true",
                   help="the first restart starts from the file's values (default: all drawn from the ranges)")
    p.add_argument("--backend", choices=("opencl", "numpy"), default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--jobs", type=int, default=None, help="local worker processes (default: one per core)")
    p.add_argument("--dask", default=None, metavar="ADDRESS", help="run the restarts on this Dask scheduler")
    p.add_argument("--resamples", type=int, default=10000, help="expected-time resampling trials")
    p.add_argument("--loss", choices=("multiscale", "l2"), default="multiscale")
    p.add_argument("--rv-scale", default=None, metavar="S[,NAME=S...]",
                   help="initial random-variable scale, as `adelta fit` takes it (default: chosen "
                        "per parameter, as in fit)")
    p.add_argument("--quiet", action="store_true")
    return top
