"""GLSL ES 3.00 types as adelta checks and lowers them.

Every type knows how it flattens to scalar IR components ('f', 'i', 'b'):
a ``vec3`` is three floats, a ``mat2`` four (column-major), an array its
elements in order, a struct its fields in order.  Lowering represents every
value as such a flat list of IR values, which is what makes swizzle writes,
struct fields, ``out`` parameters and dynamic indexing uniform.

``uint`` and ``uvecN`` are accepted and treated as ``int`` (documented in
docs/language.md).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Type:
    def comps(self) -> list[str]:
        raise NotImplementedError

    @property
    def size(self) -> int:
        return len(self.comps())

    def __str__(self) -> str:
        return self.glsl()

    def glsl(self) -> str:
        raise NotImplementedError


@dataclass(frozen=True)
class VoidType(Type):
    def comps(self):
        return []

    def glsl(self):
        return "void"


@dataclass(frozen=True)
class ScalarType(Type):
    kind: str  # 'float' 'int' 'bool'

    def comps(self):
        return [self.kind[0]]

    def glsl(self):
        return self.kind

    @property
    def ir(self) -> str:
        return self.kind[0]


@dataclass(frozen=True)
class VectorType(Type):
    kind: str  # element kind
    n: int

    def comps(self):
        return [self.kind[0]] * self.n

    def glsl(self):
        prefix = {"float": "", "int": "i", "bool": "b"}[self.kind]
        return f"{prefix}vec{self.n}"

    @property
    def elem(self) -> ScalarType:
        return ScalarType(self.kind)


@dataclass(frozen=True)
class MatrixType(Type):
    cols: int
    rows: int

    def comps(self):
        return ["f"] * (self.cols * self.rows)

    def glsl(self):
        return f"mat{self.cols}" if self.cols == self.rows else f"mat{self.cols}x{self.rows}"

    @property
    def column(self) -> VectorType:
        return VectorType("float", self.rows)


@dataclass(frozen=True)
class ArrayType(Type):
    elem: Type
    n: int

    def comps(self):
        return self.elem.comps() * self.n

    def glsl(self):
        return f"{self.elem.glsl()}[{self.n}]"


@dataclass(frozen=True)
class StructType(Type):
    name: str
    fields: tuple[tuple[str, Type], ...]

    def comps(self):
        out = []
        for _, t in self.fields:
            out.extend(t.comps())
        return out

    def glsl(self):
        return self.name

    def field_offset(self, name: str) -> tuple[int, Type] | None:
        off = 0
        for fname, t in self.fields:
            if fname == name:
                return off, t
            off += t.size
        return None


VOID = VoidType()
FLOAT = ScalarType("float")
INT = ScalarType("int")
BOOL = ScalarType("bool")


def vec(n: int, kind: str = "float") -> Type:
    return ScalarType(kind) if n == 1 else VectorType(kind, n)


BUILTIN_TYPES: dict[str, Type] = {"void": VOID, "float": FLOAT, "int": INT, "uint": INT, "bool": BOOL}
for _n in (2, 3, 4):
    BUILTIN_TYPES[f"vec{_n}"] = VectorType("float", _n)
    BUILTIN_TYPES[f"ivec{_n}"] = VectorType("int", _n)
    BUILTIN_TYPES[f"uvec{_n}"] = VectorType("int", _n)
    BUILTIN_TYPES[f"bvec{_n}"] = VectorType("bool", _n)
    BUILTIN_TYPES[f"mat{_n}"] = MatrixType(_n, _n)
    for _m in (2, 3, 4):
        BUILTIN_TYPES[f"mat{_n}x{_m}"] = MatrixType(_n, _m)

UNSUPPORTED_TYPES = {
    "sampler2D": "texture sampling", "sampler3D": "texture sampling",
    "samplerCube": "texture sampling", "sampler2DShadow": "texture sampling",
    "isampler2D": "texture sampling", "usampler2D": "texture sampling",
    "sampler2DArray": "texture sampling", "double": "the double type",
    "dvec2": "the double type", "dvec3": "the double type", "dvec4": "the double type",
}


def is_scalar(t: Type) -> bool:
    return isinstance(t, ScalarType)


def is_numeric_scalar_or_vector(t: Type) -> bool:
    return isinstance(t, (ScalarType, VectorType)) and element_kind(t) in ("float", "int")


def element_kind(t: Type) -> str | None:
    if isinstance(t, ScalarType):
        return t.kind
    if isinstance(t, VectorType):
        return t.kind
    if isinstance(t, MatrixType):
        return "float"
    return None


def width(t: Type) -> int:
    """Number of components of a scalar or vector (1 for scalars)."""
    if isinstance(t, VectorType):
        return t.n
    return 1


def with_kind(t: Type, kind: str) -> Type:
    """The same shape with another element kind (vec3 -> bvec3)."""
    if isinstance(t, ScalarType):
        return ScalarType(kind)
    if isinstance(t, VectorType):
        return VectorType(kind, t.n)
    raise TypeError(t)
