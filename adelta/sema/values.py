"""Values and variables of the elaborator: typed flat lists of IR values.

A ``Val`` is an rvalue: a GLSL type and one IR value per scalar component.
A ``Var`` is a named storage location whose components are rebound as
assignments are lowered (SSA renaming happens here: a variable is just the
latest IR value of each of its components).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from adelta.diagnostics import Span, NO_SPAN
from adelta.sema.types import Type


@dataclass
class Val:
    type: Type
    comps: list[int]
    node: object = field(default=None, repr=False, compare=False)  # the AST expression it came from

    def __post_init__(self):
        assert len(self.comps) == self.type.size, (self.type, self.comps)


@dataclass
class Var:
    name: str
    type: Type
    comps: list[int]
    span: Span = NO_SPAN
    readonly: str | None = None  # why it cannot be written ('parameter', 'constant', ...)
    is_global: bool = False

    def value(self) -> Val:
        return Val(self.type, list(self.comps))


@dataclass
class LoopState:
    broken: int  # IR bool: some earlier iteration (or this one) executed `break`
    continued: int  # IR bool: this iteration executed `continue`


@dataclass
class Frame:
    """One inlined function body."""

    name: str
    return_type: Type
    base_mask: int  # the caller's predicate at the call
    ret: list[int]
    done: int  # IR bool: this call has executed `return`
    scopes: list[dict[str, Var]] = field(default_factory=list)
    loops: list[LoopState] = field(default_factory=list)
    mask: int = -1  # predicate from enclosing ifs inside this frame (set on creation)
    key: str = ""  # the function's full signature, for the call graph
