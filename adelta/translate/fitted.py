"""``fitted.adsl``: the user's source with fitted values as the initial values.

Only the parameters' initialisers change (by the rule of
:mod:`adelta.translate.values`: literal by literal where the initialiser is
a constructor of literals, so comments, layout and unchanged spellings
survive; else the whole initialiser as a constructor); ranges, ``init in``
clauses, annotations, line endings and a byte-order mark are kept.  The
result is re-parsed and must give back the values exactly.
"""

from __future__ import annotations

import numpy as np

from adelta.diagnostics import AdeltaError
from adelta.params import ParamLayout
from adelta.parser import ast as A, parse
from adelta.sema.lower import elaborate
from adelta.source import SourceText, format_value
from adelta.translate.values import value_edits

__all__ = ["fitted_source"]


def fitted_source(shader, vec) -> str:
    """The source of ``shader`` (an :class:`adelta.api.Shader`: its ``source``,
    ``unit``, ``params`` and ``layout``) with each
    parameter's initial value replaced by its value in ``vec``."""
    text = shader.source.text
    bom = "\ufeff" if getattr(shader, "byte_order_mark", False) else ""
    if text.startswith("\ufeff"):  # the parser's columns do not count a byte-order mark
        bom, text = "\ufeff", text[1:]
    tx = SourceText(text)
    vec = np.asarray(vec, dtype=np.float64)
    decls = {d.name: d for d in shader.unit.decls if isinstance(d, A.ParamDecl)}

    def values(p):
        off = shader.layout.offsets[p.name]
        return vec[off:off + p.size]

    def build(whole: set[str]) -> str:
        edits = []
        for p in shader.params:
            d = decls[p.name]
            if p.name in whole:
                s, e = tx.span(d.init.span)
                edits.append((s, e, format_value(p.base, p.array_len, values(p))))
            else:
                edits.extend(value_edits(tx, d.init, p.base, p.array_len, values(p)))
        return tx.splice(edits)

    def mismatched(candidate: str) -> set[str]:
        layout = ParamLayout(elaborate(parse(candidate, shader.source.path)).params)
        got = layout.init_vector()
        return {p.name for p in shader.params
                if p.name not in layout.by_name
                or not np.array_equal(got[layout.offsets[p.name]:layout.offsets[p.name] + p.size], values(p))}

    whole: set[str] = set()
    out = build(whole)
    bad = mismatched(out)
    if bad:
        whole |= bad
        out = build(whole)
        bad = mismatched(out)
        if bad:
            raise AdeltaError(f"internal error: could not write the fitted values of {', '.join(sorted(bad))} "
                              "into the source")
    return bom + out
