"""The elaborator's limits and names shared by its parts (``adelta.sema.lower``,
``lower_stmt``, ``lower_expr``): what one program may cost to compile, the
run-time switch of ``@prunable`` blocks, the known annotations, and the
error helpers."""

from __future__ import annotations

from adelta.diagnostics import AdeltaError, NO_SPAN

MAX_ITERATIONS = 4096  # of one loop
MAX_TOTAL_ITERATIONS = 16_384  # unrolled loop iterations in one program
MAX_INSTRUCTIONS = 1_000_000
MAX_INLINED_CALLS = 20_000  # inlined function calls in one program
# The compile budget: IR instructions requested while lowering (new, shared,
# simplified or folded; ``Builder.work``), unrolled iterations and inlined
# calls included.  It counts work, not seconds, so the error is the same on
# any machine.  The largest corpus shader (raymarch/siggraph_logo) needs
# about 33 000; 250 000 is a few seconds of lowering.
MAX_WORK = 250_000
MAX_VALUE_COMPONENTS = 1 << 16  # scalar components of one variable

# With ``elaborate(..., switchable=True)`` a ``@prunable(L)`` block runs only
# where the uniform ``PRUNED_UNIFORM + L`` is below 0.5 (backends read a
# missing uniform as 0: every block runs): a fit drops blocks without
# compiling new programs (``adelta.fit.problem.Problem.use_pruned``).
PRUNED_UNIFORM = "__pruned."

KNOWN_ANNOTATIONS = {"prunable", "animate"}
RECURSION_LIMIT = 200_000  # Python recursion allowed while elaborating (nesting depth)


def err(span, message) -> AdeltaError:
    return AdeltaError(message, span if span is not None else NO_SPAN)


def _did_you_mean(name: str, known) -> str:
    """`` (did you mean 'x'?)`` for the closest known name, or ''."""
    import difflib  # only an error pays for it
    close = difflib.get_close_matches(name, known, n=1)
    return f" (did you mean '{close[0]}'?)" if close else ""
