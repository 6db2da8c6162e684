"""``adelta import FILE.glsl --param NAME[=LO:HI] ... -o OUT.adsl``: a
Shadertoy shader's constants made parameters (``adelta.translate.glsl_import``);
the result on stdout with ``-o -``, inferred ranges reported on stderr."""

from __future__ import annotations

import sys

from adelta.translate.glsl_import import import_glsl

__all__ = ["run"]


def run(args) -> int:
    result = import_glsl(args.file, args.param or [], args.output if args.output != "-" else None)
    if args.output == "-":
        sys.stdout.write(result.text)
    if not getattr(args, "quiet", False):
        for note in result.notes:
            print(note, file=sys.stderr)
    return 0
