"""``adelta COMMAND ...``: parse the command line, run the command's
handler, turn every error into one message and an exit status.

Every user error (bad source, bad file, bad option) is printed as one
located message on stderr and exits with status 2, without a traceback;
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
from adelta.diagnostics import AdeltaError

__all__ = ["main", "COMMANDS"]

# command -> the module of adelta.cli whose ``run(args)`` handles it
COMMANDS = {"compile": "compile", "info": "info", "render": "render", "grad": "grad",
            "import": "import_glsl", "fit": "fit", "metric": "metric", "bench": "bench"}


def _handler(command: str):
    return importlib.import_module(f"adelta.cli.{COMMANDS[command]}").run


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser()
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
