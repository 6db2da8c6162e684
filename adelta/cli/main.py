"""``adelta COMMAND ...``: parse the command line, run the command's
handler, turn every error into one message and an exit status.

Every user error (bad source, bad file, bad option) is printed as one
located message on stderr and exits with status 2, without a traceback
(an ``OptionError`` of the library, which names a Python parameter such
as ``time_budget``, is shown with its flag, ``--time-budget``);
``ADELTA_DEBUG=1`` shows tracebacks for debugging adelta itself.  A
slow cold kernel build is announced on stderr first (``adelta.cli.notices``).  Each
command's handler is ``run(args)`` in its own module of this package,
imported only when that command runs (``COMMANDS``), so that ``adelta
info`` does not pay for what ``fit`` imports.
"""

from __future__ import annotations

import importlib
import os
import sys
import traceback

from adelta.cli.notices import build_notices
from adelta.cli.parser import UsageError, build_parser
from adelta.diagnostics import AdeltaError, Diagnostic, OptionError

__all__ = ["main", "COMMANDS", "flag"]

# command -> the module of adelta.cli whose ``run(args)`` handles it
COMMANDS = {"compile": "compile", "info": "info", "render": "render", "grad": "grad",
            "import": "import_glsl", "fit": "fit", "metric": "metric", "bench": "bench"}


# (command, Python parameter) -> its flag, where that is not the parameter's name with dashes
_FLAGS = {("import", "params"): "--param"}


def flag(name: str, command: str | None = None) -> str:
    """The flag of a library function's parameter: ``time_budget`` -> ``--time-budget``."""
    return _FLAGS.get((command, name)) or "--" + name.replace("_", "-")


def _handler(command: str):
    return importlib.import_module(f"adelta.cli.{COMMANDS[command]}").run


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser()
    args = None
    try:
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help(sys.stderr)
            return 2
        if args.command in ("grad", "metric") and args.rv_scale is not None and not args.random_vars:
            # an option that would change nothing is refused, not ignored
            raise UsageError(f"adelta {args.command}", "--rv-scale sets the scale of the random variables: "
                             "add --random-vars (without it the gradient has none)")
        with build_notices(args):
            return _handler(args.command)(args) or 0
    except SystemExit as e:  # -h / --help
        return int(e.code or 0) if isinstance(e.code, int) else 0
    except AdeltaError as e:
        if isinstance(e, OptionError):  # the library names its Python parameter; the command line, the flag
            e = AdeltaError(Diagnostic(None, e.spelled(flag(e.name, getattr(args, "command", None)))))
        print(e.format(), file=sys.stderr)
        if os.environ.get("ADELTA_DEBUG"):
            traceback.print_exc()
        return 2
    except KeyboardInterrupt:
        print("adelta: interrupted", file=sys.stderr)
        return 130
    except RecursionError:
        print("adelta: error: the program is nested too deeply to compile", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0
    except MemoryError:
        print("adelta: error: out of memory (try a smaller --size)", file=sys.stderr)
        return 2
    except Exception:
        if os.environ.get("ADELTA_DEBUG"):
            raise
        print("adelta: internal error (this is a bug in adelta; rerun with ADELTA_DEBUG=1 "
              "for a traceback)", file=sys.stderr)
        print("".join(traceback.format_exc().splitlines(True)[-1:]).strip(), file=sys.stderr)
        return 1
