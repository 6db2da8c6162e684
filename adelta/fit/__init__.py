"""Fitting shader parameters to a target image (spec section 3, ``adelta fit``).

    >>> from adelta.fit import fit
    >>> result = fit("corpus/disk.adsl", "targets/disk.png", "out/", backend="numpy")
    >>> result.loss, result.params

Modules: ``loss`` (single- and multi-scale L2 with exact adjoints),
``optimize`` (Adam, the stage schedule, one restart), ``restarts``
(starting points, the process pool), ``prune`` (``@prunable`` blocks),
``progress`` (the events ``fit`` reports), ``outputs`` (OUTDIR's files),
``command`` (``fit``, the library function the ``adelta fit`` command calls).
"""

from adelta.fit.command import FitResult, fit

__all__ = ["FitResult", "fit"]
