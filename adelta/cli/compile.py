"""``adelta compile FILE --emit ir|opencl|glsl``: the IR, OpenCL C or
Shadertoy GLSL of a shader; ``--verify`` checks the IR after every pass."""

from __future__ import annotations

import sys

from adelta.cli.common import load_inputs, write_stdout_or_file

__all__ = ["run"]


def run(args) -> int:
    if args.verify:
        from adelta.ir import verify
        verify.set_checking(True)
    shader, vec = load_inputs(args)
    if args.emit == "ir":
        text = shader.emit_ir()
    elif args.emit == "opencl":
        from adelta.emit.opencl import emit_source
        text = emit_source(shader.program, "forward", fp64=args.fp64)
        if shader.layout.size:
            text += "\n" + emit_source(_gradient_of_every_parameter(shader), "gradient", fp64=args.fp64)
    else:
        from adelta.translate.glsl_export import export_glsl
        text = export_glsl(shader, vec, uniforms=args.uniforms)
    if args.verify:
        _verify_report(shader, args)
    write_stdout_or_file(text, args.output)
    return 0


def _verify_report(shader, args):
    """--verify: checking was on while the programs were made, so each pass's
    result was verified (``adelta.ir.verify.checked``); the IR dump's
    gradient program is made too, to be checked.  A broken invariant is an
    internal error (exit 1, from main)."""
    from adelta.ir import verify
    if args.emit == "ir" and shader.layout.size:
        _gradient_of_every_parameter(shader)
    print(f"{args.file}: IR verified after every pass ({verify.verified_count()} programs)", file=sys.stderr)


def _gradient_of_every_parameter(shader):
    from adelta.ir.ops import Op
    from adelta.transform.gradient import Wrt
    return shader.gradient_program([Wrt(Op.PARAM, i) for i in range(shader.layout.size)], "adelta")
