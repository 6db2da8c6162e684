#!/usr/bin/env bash
# Set up everything adelta needs on a fresh Debian 12 machine, or check that
# it is already there: system packages, the .venv with adelta installed in
# editable mode (with the test extras), and a smoke check that PoCL builds
# and runs a kernel and that moderngl opens a headless EGL context.
# Idempotent and quick on a machine that is already set up.  Works from any
# directory; it always operates on the repository it lives in.
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"

say() { printf 'bootstrap: %s\n' "$*" >&2; }

# --- system packages -------------------------------------------------------
# binutils, libc6-dev, libgcc-12-dev: PoCL links each kernel with ld -lc -lgcc
# at first launch (without them the process dies with SIGABRT).
# libegl1, libgl1: Mesa EGL and llvmpipe for moderngl.
apt_packages=(python3-venv binutils libc6-dev libgcc-12-dev libegl1 libgl1)
missing=()
for pkg in "${apt_packages[@]}"; do
    if ! dpkg -s "$pkg" 2>/dev/null | grep -q '^Status: install ok installed'; then
        missing+=("$pkg")
    fi
done
if ((${#missing[@]})); then
    say "installing system packages: ${missing[*]}"
    sudo=()
    if [[ $(id -u) -ne 0 ]]; then
        command -v sudo >/dev/null || { say "need root (or sudo) to install ${missing[*]}"; exit 1; }
        sudo=(sudo)
    fi
    export DEBIAN_FRONTEND=noninteractive
    "${sudo[@]}" apt-get update -qq
    "${sudo[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

# --- virtual environment ---------------------------------------------------
if [[ ! -x .venv/bin/python ]]; then
    say "creating .venv"
    python3 -m venv .venv
fi

# Reinstall only when the packaging files changed or adelta does not import
# from this checkout; pip's build step is the slow part of a rerun.
stamp=.venv/.adelta-bootstrap-stamp
want="$(cat setup.cfg pyproject.toml | sha256sum | cut -d' ' -f1)"
have="$(cat "$stamp" 2>/dev/null || true)"
# The import check runs from / so that the checkout is not on sys.path.
if [[ "$want" != "$have" ]] || ! (cd / && "$repo/.venv/bin/python" -c "
import sys, pathlib, adelta
sys.exit(pathlib.Path(adelta.__file__).resolve().parent != pathlib.Path(sys.argv[1]).resolve())
" "$repo/adelta") 2>/dev/null; then
    say "installing adelta (editable) with test extras"
    .venv/bin/python -m pip install -q --disable-pip-version-check -e '.[test]'
    printf '%s\n' "$want" >"$stamp"
fi

# --- smoke checks ----------------------------------------------------------
.venv/bin/python - <<'PY' || { say "OpenCL smoke check failed (is PoCL installed, and are ld, libc6-dev, libgcc-12-dev present?)"; exit 1; }
import numpy as np
import pyopencl as cl

platforms = cl.get_platforms()
if not platforms:
    raise SystemExit("no OpenCL platform found")
names = [p.name for p in platforms]
pocl = [p for p in platforms if "portable" in p.name.lower() or "pocl" in p.name.lower()]
if not pocl:
    raise SystemExit(f"no PoCL platform among {names}")
device = pocl[0].get_devices()[0]
ctx = cl.Context([device])
queue = cl.CommandQueue(ctx)
prg = cl.Program(ctx, "__kernel void twice(__global float *x) { x[get_global_id(0)] *= 2.0f; }").build()
x = np.arange(8, dtype=np.float32)
buf = cl.Buffer(ctx, cl.mem_flags.READ_WRITE | cl.mem_flags.COPY_HOST_PTR, hostbuf=x)
cl.Kernel(prg, "twice")(queue, x.shape, None, buf)
cl.enqueue_copy(queue, x, buf)
queue.finish()
assert np.array_equal(x, 2 * np.arange(8, dtype=np.float32)), x
PY
.venv/bin/python - <<'PY' || { say "moderngl could not open a headless EGL context (are libegl1 and libgl1 installed?)"; exit 1; }
import moderngl

ctx = moderngl.create_standalone_context(backend="egl")
ctx.release()
PY
say "ok"
