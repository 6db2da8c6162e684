"""The OpenCL kernel ABI is declared once (``adelta.emit.opencl.abi``).

Every emitted kernel's C signature, parsed back from its text, is the ABI's
argument list for it (``abi.kernel_arguments``), over corpus shaders and
every kind of kernel (whole, a split's first kernel, its edge kernels, the
jump classes' kernel); and every launch the runtime makes (its own
compaction and sums included) passes one value per argument of that
signature, of the C type declared, the image size, the uniforms and the
first group where the signature says.

pyopencl is imported unconditionally: without PoCL these tests fail.
"""

from __future__ import annotations

import re

import numpy as np
import pyopencl as cl
import pytest

from adelta.api import Shader
from adelta.runtime.backend import EvalInputs
from adelta.emit.opencl import OpenCLEmitter
from adelta.emit.opencl.abi import COMPACT_ARGUMENTS, PARTS, kernel_arguments, sum_arguments
from adelta.emit.opencl.prelude import compact_source, sum_source
from adelta.ir.ops import Op
from adelta.runtime.opencl import OpenCLRuntime
from adelta.transform.gradient import Wrt, gradient_program

SHADERS = ["corpus/disk.adsl", "corpus/star.adsl", "corpus/olympic_rings10.adsl",
           "corpus/raymarch/sphere_cast.adsl"]
SCALARS = {"int": np.int32, "uint": np.uint32, "float": np.float32, "double": np.float64}
_DECLARATION = re.compile(r"^(?P<type>.+?)\s*(?P<name>\w+)(?:\s*/\* (?P<note>.*) \*/)?$")


def _programs(path: str):
    shader = Shader.load(path)
    wrt = [Wrt(Op.PARAM, i) for i in range(len(shader.values()))]
    return shader, shader.program, gradient_program(shader.program, wrt)


def kernels_of(source):
    """A kernel source and the kernels of its split."""
    out = [source]
    if source.edges is not None:
        out += [source.edges] + list(source.axis_edges)
    if source.class_edges is not None:
        out.append(source.class_edges)
    return out


def c_signature(text: str, name: str) -> list[str]:
    """The argument declarations of kernel ``name`` as written in ``text``."""
    lines = text.splitlines()
    start = lines.index(f"void {name}(")
    out = []
    for line in lines[start + 1:]:
        out.append(line.strip()[:-1])
        if line.endswith(")"):
            return out
    raise AssertionError(f"unterminated signature of {name}")


def parsed(declaration: str) -> tuple[str, str, str | None]:
    """(C type, name, comment) of one argument declaration."""
    match = _DECLARATION.match(declaration)
    assert match, declaration
    return match["type"], match["name"], match["note"]


@pytest.mark.parametrize("path", SHADERS)
def test_every_kernel_signature_is_the_abi_argument_list(path):
    """Parsed from the kernel text: the C signature of every kernel is the
    argument list the runtime binds (``KernelSource.arguments``), which is
    ``abi.kernel_arguments`` of the kernel's part, uniforms, seeds and
    outputs; fp32 and fp64, maps and sums, with and without jump classes."""
    _, forward, gradient = _programs(path)
    parts = set()
    for fp64 in (False, True):
        for jump_classes in (True, False):
            emitter = OpenCLEmitter(fp64=fp64, vector_width=8, jump_classes=jump_classes)
            for program, kind in ((forward, "forward"), (gradient, "gradient")):
                for reduce in (False, True):
                    for one in kernels_of(emitter.emit(program, kind, reduce=reduce)):
                        real = "double" if fp64 else "float"
                        assert c_signature(one.text, one.name) == [a.declaration() for a in one.arguments]
                        assert one.arguments == kernel_arguments(one.part, real, one.reduce, one.uniforms,
                                                                 one.seeds, one.outputs)
                        parts.add(one.part)
    want = {"disk": {"whole", "eager", "edges"}, "star": {"whole", "eager", "edges"},
            "olympic_rings10": set(PARTS), "sphere_cast": {"whole", "eager", "edges"}}
    assert parts == want[path.rsplit("/", 1)[-1][:-5]]


def test_the_runtime_kernels_signatures_are_the_abi_argument_lists():
    """The compaction's and the sums' C signatures are the ABI's."""
    for vw in (4, 8, 16):
        assert c_signature(compact_source(vw), "adelta_compact") == [a.declaration() for a in COMPACT_ARGUMENTS]
    for real in ("float", "double"):
        assert c_signature(sum_source(real), "adelta_sum_columns") == \
            [a.declaration() for a in sum_arguments(real)]


def _check_value(declaration: str, value, width: int, height: int, inputs: EvalInputs, first_groups: list):
    ctype, name, note = parsed(declaration)
    if "*" in ctype:
        assert isinstance(value, cl.MemoryObjectHolder), (declaration, value)
        return
    scalar = SCALARS[ctype.split()[-1]]
    assert type(value) is scalar, (declaration, type(value))
    if name in ("W", "H"):
        assert value == {"W": width, "H": height}[name]
    elif re.fullmatch(r"u\d+", name):
        assert value == scalar(inputs.uniforms[note]), declaration
    elif name == "first_group":
        first_groups.append(int(value))


@pytest.mark.parametrize("path, jump_classes, reduce, dtype, edges", [
    ("corpus/olympic_rings10.adsl", True, True, np.float32, ["edges", "edges_classes"]),
    ("corpus/olympic_rings10.adsl", True, False, np.float32, ["edges", "edges_classes"]),
    ("corpus/olympic_rings10.adsl", False, True, np.float32, ["edges", "edges_x", "edges_y"]),
    ("corpus/disk.adsl", True, True, np.float64, ["edges"]),
    ("corpus/disk.adsl", True, False, np.float64, ["edges"]),
], ids=["rings10-classes-sums", "rings10-classes-maps", "rings10-axes-sums", "disk-fp64-sums", "disk-fp64-maps"])
def test_runtime_launches_pass_the_signature_arguments(path, jump_classes, reduce, dtype, edges):
    """Each launch of an evaluation (forward and split gradient: the first
    kernel, the compaction, the edge kernels, the sums) passes one value
    per argument of the kernel's C signature, each of the C type declared
    (a buffer for a pointer); W and H are the image's, each uniform
    ``u<j> /* name */`` is that uniform's value, and each edge kernel's
    sums go to groups of their own."""
    shader, forward, gradient = _programs(path)
    runtime = OpenCLRuntime(vector_width=8, jump_classes=jump_classes)
    launches = []
    run = runtime._run

    def spy(kernel, args, launch):
        launches.append((kernel.function_name, list(args)))
        run(kernel, args, launch)

    runtime._run = spy
    w, h = 61, 37
    uniforms = {name: 0.5 + 0.25 * j for j, name in enumerate(shader.uniforms(w, h))}
    seeds = {c: np.full((h, w), 0.5, np.float32) for c in "rgb"}
    inputs = EvalInputs(shader.values(), uniforms, seeds=seeds)
    fp64 = dtype == np.float64
    texts = {"adelta_compact": compact_source(8),
             "adelta_sum_columns": sum_source("double" if fp64 else "float")}
    for program in (forward, gradient):
        runtime.evaluate(program, w, h, inputs, dtype=dtype, reduce=reduce)
        for one in kernels_of(runtime.kernel_source(program, fp64=fp64, reduce=reduce)):
            texts[one.name] = one.text
    sums = "_sum" if reduce else ""
    want = [f"adelta_forward{sums}", f"adelta_gradient_eager{sums}", "adelta_compact"] + \
        [f"adelta_gradient_{e}{sums}" for e in edges]
    names = [name for name, _ in launches]
    assert [n for n in names if n != "adelta_sum_columns"] == want
    assert names.count("adelta_sum_columns") == (2 if reduce else 0)
    first_groups = []
    for name, args in launches:
        signature = c_signature(texts[name], name)
        assert len(args) == len(signature), name
        for declaration, value in zip(signature, args):
            _check_value(declaration, value, w, h, inputs, first_groups)
    assert first_groups == ([j * runtime.edge_items for j in range(len(edges))] if reduce else [])
