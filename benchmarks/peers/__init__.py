"""Speed peers for benchmarks/bench_backends.py: JAX and Dr.Jit
transcriptions of the 2D corpus shaders (``shaders.py``), each run in its
own worker process (``worker.py``) so that their thread pools and LLVM
copies stay out of adelta's process.  Optional: ``pip install
'adelta[bench]'`` (jax, drjit); Dr.Jit's LLVM backend also needs Debian's
``libllvm19`` and ``DRJIT_LIBLLVM_PATH`` (see docs/platform.md)."""
