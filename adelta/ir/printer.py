"""Textual dump of a Program (``adelta compile --emit ir``).

One instruction per line: ``%12 : f = mul %3, %11   ; disk.adsl:8:22 radius``,
with optional per-value annotations (the continuity analysis adds
``disc`` / ``x`` / ``dirac`` marks).  Stable and deterministic so that dumps
diff cleanly.
"""

from __future__ import annotations

from adelta.ir.ops import Op, NEIGHBOUR_NAMES
from adelta.ir.program import Program, const_attr_value


def format_attr(ins) -> str:
    if ins.op is Op.CONST:
        v = const_attr_value(ins)
        if ins.type == "b":
            return "true" if v else "false"
        return repr(v)
    if ins.op is Op.NB:
        return NEIGHBOUR_NAMES[ins.attr]
    if ins.attr is None:
        return ""
    if isinstance(ins.attr, tuple):
        return " ".join(str(a) for a in ins.attr)
    return str(ins.attr)


def format_program(program: Program, notes: dict[int, str] | None = None,
                   header: list[str] | None = None) -> str:
    lines = list(header or [])
    for k, ins in enumerate(program.instrs):
        args = ", ".join(f"%{a}" for a in ins.args)
        attr = format_attr(ins)
        body = f"{ins.op.value}"
        if attr:
            body += f" {attr}"
        if args:
            body += (" " if attr else " ") + args
        text = f"%{k} : {ins.type} = {body}"
        extra = []
        span = program.spans[k] if k < len(program.spans) else None
        if span is not None and span.line > 0:
            extra.append(f"{span.path.rsplit('/', 1)[-1]}:{span.line}:{span.col}")
        if k in program.names:
            extra.append(program.names[k])
        if notes and k in notes:
            extra.append(notes[k])
        if extra:
            text = f"{text:<44} ; " + " ".join(extra)
        lines.append(text)
    for name, v in program.outputs:
        lines.append(f"output {name} = %{v}")
    return "\n".join(lines) + "\n"
