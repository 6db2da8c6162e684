"""The paper's evaluation: the gradient error metric (``metric``, section
7.3) and the restart benchmark (``bench``, section 8.2, Table 4)."""
