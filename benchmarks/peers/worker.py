"""A peer (JAX or Dr.Jit) in its own process, driven by bench_backends.py.

    python benchmarks/peers/worker.py jax|drjit

Line protocol, one JSON object per line on stdin, one reply per line on the
original stdout (the worker moves its fd 1 to stderr first, so that what
the libraries print cannot break the protocol):

    {"cmd": "hello"}                              -> {"version": "..."}
    {"cmd": "setup", "shader": "disk", "theta": [...], "width": 512,
     "height": 512, "image": "/tmp/x.npy"}        -> {"first_render_s", "first_grad_s",
                                                     "grad": [...], "loss": L}  (image saved for checking)
    {"cmd": "time", "shader": "disk", "what": "render"|"grad"}  -> {"ms": 1.23}
    {"cmd": "quit"}

A failure is answered ``{"error": "..."}``.  Times are measured here, around
the call alone (the pipe round trip is not counted).
"""

from __future__ import annotations

import json
import os
import sys
import time
import traceback

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)


def main() -> int:
    kind = sys.argv[1]
    proto = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)
    sys.stdout = sys.stderr

    def reply(obj):
        proto.write(json.dumps(obj) + "\n")
        proto.flush()

    try:
        if kind == "jax":
            import jax_peer as peer
        elif kind == "drjit":
            import drjit_peer as peer
        else:
            raise ValueError(f"unknown peer {kind!r}")
    except Exception as exc:  # an install that failed: say why, keep going
        err = f"{type(exc).__name__}: {exc}"
        for line in sys.stdin:
            reply({"error": err})
            if json.loads(line).get("cmd") == "quit":
                break
        return 0

    import numpy as np

    cases: dict[str, tuple] = {}
    for line in sys.stdin:
        msg = json.loads(line)
        cmd = msg.get("cmd")
        try:
            if cmd == "quit":
                break
            if cmd == "hello":
                reply({"version": peer.VERSION})
            elif cmd == "setup":
                from shaders import SHADERS
                if msg["shader"] not in SHADERS:
                    reply({"error": f"no transcription of {msg['shader']} in benchmarks/peers/shaders.py"})
                    continue
                render, grad = peer.make(msg["shader"], msg["theta"], msg["width"], msg["height"])
                t0 = time.perf_counter()
                img = render()
                t1 = time.perf_counter()
                value, g = grad()
                t2 = time.perf_counter()
                np.save(msg["image"], img)
                cases[msg["shader"]] = (render, grad)
                reply({"first_render_s": t1 - t0, "first_grad_s": t2 - t1,
                       "grad": [float(x) for x in g], "loss": value})
            elif cmd == "time":
                fn = cases[msg["shader"]][0 if msg["what"] == "render" else 1]
                t0 = time.perf_counter()
                fn()
                reply({"ms": (time.perf_counter() - t0) * 1e3})
            else:
                reply({"error": f"unknown command {cmd!r}"})
        except Exception as exc:
            reply({"error": f"{type(exc).__name__}: {exc}", "trace": traceback.format_exc()[-2000:]})
    return 0


if __name__ == "__main__":
    sys.exit(main())
