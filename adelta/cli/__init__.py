"""The ``adelta`` command line (spec section 3), a thin layer over the
library (:mod:`adelta.api`, :mod:`adelta.fit`, :mod:`adelta.evaluate`,
:mod:`adelta.translate`).

- :mod:`adelta.cli.main`: ``main(argv)``, error reporting and exit status;
- :mod:`adelta.cli.parser`: every command's options and their checks;
- one module per command (``compile``, ``info``, ``render``, ``grad``,
  ``import_glsl``, ``fit``, ``metric``, ``bench``), each with ``run(args)``:
  what the command reads, prints and writes, its progress output and its
  signal handling;
- :mod:`adelta.cli.common`: loading a shader and its parameter file,
  writing to stdout or a file, timings, finite-result checks;
- :mod:`adelta.cli.progress`: how ``fit`` and ``bench`` show the events
  their library functions report (a bar on a terminal, plain lines
  otherwise);
- :mod:`adelta.cli.signals`: SIGTERM as Ctrl-C, signals held while the
  outputs are written.

``python -m adelta.cli`` runs ``main``.
"""

from adelta.cli.main import main

__all__ = ["main"]
