"""Small pure passes over a Program.

``eliminate_dead_code`` keeps what the outputs need and renumbers;
``rebuild`` re-creates a program through a Builder, which re-applies
hash-consing (common subexpression elimination) and constant folding after a
transformation has substituted values.  Each pass returns a new Program and
leaves its input untouched; every returned program goes through
``adelta.ir.verify.checked`` (verified when checking is on).  ``instantiate`` is the one in-place helper: it
adds to a Builder a copy of a sub-computation with other inputs (the
gradient transform evaluates an SDF again for a neighbouring ray).
"""

from __future__ import annotations

from adelta.ir.program import FORWARD_VALUES, Builder, Instr, Program
from adelta.ir.verify import checked

__all__ = ["FORWARD_VALUES", "live_values", "eliminate_dead_code", "rebuild", "specialise", "instantiate"]


def live_values(program: Program, roots=None) -> list[bool]:
    """Values the roots (default: the outputs) depend on.  Tagged
    components ``tag (label, name, j)`` live together: one of them live
    keeps the whole vector (the ray-marched normal's, which the gradient
    transform reads whole)."""
    live = [False] * len(program.instrs)
    groups: dict = {}
    for k, ins in enumerate(program.instrs):
        key = _tag_group(ins)
        if key is not None:
            groups.setdefault(key, []).append(k)
    stack = list(roots if roots is not None else (v for _, v in program.outputs))
    while stack:
        v = stack.pop()
        if live[v]:
            continue
        live[v] = True
        stack.extend(program.instrs[v].args)
        key = _tag_group(program.instrs[v]) if groups else None
        if key is not None:
            stack.extend(groups[key])
    return live


def _tag_group(ins: Instr):
    attr = ins.attr
    if isinstance(attr, tuple) and len(attr) == 2 and attr[0] == "tag":
        key = attr[1]
        if isinstance(key, tuple) and len(key) == 3 and isinstance(key[1], str):
            return key[:2]
    return None


def eliminate_dead_code(program: Program, keep=()) -> Program:
    roots = [v for _, v in program.outputs] + list(keep)
    live = live_values(program, roots)
    remap: dict[int, int] = {}
    out = Program(meta=dict(program.meta))
    for k, ins in enumerate(program.instrs):
        if not live[k]:
            continue
        remap[k] = len(out.instrs)
        out.instrs.append(Instr(ins.op, tuple(remap[a] for a in ins.args), ins.type, ins.attr))
        out.spans.append(program.spans[k])
        if k in program.names:
            out.names[remap[k]] = program.names[k]
    out.outputs = [(n, remap[v]) for n, v in program.outputs]
    out.meta["remap"] = remap
    if FORWARD_VALUES in program.meta:
        out.meta[FORWARD_VALUES] = sum(1 for k in remap if k < program.meta[FORWARD_VALUES])
    return checked(out)


def _reemit(program: Program, replace) -> Program:
    """Every instruction re-emitted through a Builder (CSE + folding), then
    DCE; ``replace(builder, k, instr)`` may return the value to use for
    instruction k instead (None: re-emit it)."""
    b = Builder()
    remap: dict[int, int] = {}
    n_forward = program.meta.get(FORWARD_VALUES)
    forward_end = None   # the forward values, re-emitted first and in order, stay a prefix
    for k, ins in enumerate(program.instrs):
        if k == n_forward:
            forward_end = len(b.program.instrs)
        b.span = program.spans[k]
        new = replace(b, k, ins)
        if new is not None:
            remap[k] = new
        elif not ins.args:
            remap[k] = b._add(Instr(ins.op, (), ins.type, ins.attr))
        else:
            remap[k] = b.op(ins.op, *(remap[a] for a in ins.args), attr=ins.attr)
        if k in program.names and remap[k] not in b.program.names:
            b.program.names[remap[k]] = program.names[k]
    b.program.outputs = [(n, remap[v]) for n, v in program.outputs]
    b.program.meta = dict(program.meta)
    if n_forward is not None:
        b.program.meta[FORWARD_VALUES] = len(b.program.instrs) if forward_end is None else forward_end
    return eliminate_dead_code(b.program)


def rebuild(program: Program, substitute=None) -> Program:
    """Re-emit every instruction through a Builder (CSE + folding), then DCE.

    ``substitute(builder, instr)``, when given, may replace a leaf: it
    returns the value to use instead (built with ``builder``) or None to
    keep the leaf.  Random variables and the metric's pixel jitter are such
    substitutions."""
    return _reemit(program, lambda b, k, ins: None if ins.args or substitute is None else substitute(b, ins))


def specialise(program: Program, values: dict[int, bool | int | float]) -> Program:
    """``program`` with the given values (instruction -> constant) fixed,
    re-emitted through a Builder so that what they decide folds away
    (a select on a fixed condition is its branch), then DCE."""
    out = _reemit(program, lambda b, k, ins: b.const(values[k], ins.type) if k in values else None)
    out.meta.pop("remap", None)
    return out


def instantiate(b, root: int, points: list[int], new_points: list[int]) -> int:
    """A copy of the computation of ``root`` from ``points`` (an SDF
    evaluation) with ``new_points`` in their place; what does not depend on
    the points is shared."""
    program = b.program
    mapping = dict(zip(points, new_points))
    lo = min(points)
    for k in range(lo, root + 1):
        if k in mapping:
            continue
        ins = program.instrs[k]
        if not any(a in mapping for a in ins.args):
            continue
        args = [mapping.get(a, a) for a in ins.args]
        mapping[k] = b.op(ins.op, *args, attr=ins.attr)
    return mapping.get(root, root)
