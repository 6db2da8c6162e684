"""Fuzz the front end through the command line's in-process entry point.

    .venv/bin/python benchmarks/fuzz_frontend.py [--inputs 10000] [--seed 0]
                                                 [--save-failures DIR]

Feeds at least ``--inputs`` files to ``adelta.cli.main``: mutations of every
corpus file (``corpus/**/*.adsl``, ``corpus/**/*.glsl``: tokens deleted, type
names swapped, truncations, random bytes inserted, lines duplicated,
identifiers replaced; ``tests/strategies.py``), well-typed generated
programs and mutations of those.  Inputs alternate between
``adelta info PATH`` and ``adelta compile PATH --emit ir``.  Each outcome is
one of:

  compiled          exit 0
  located error     exit 2, first stderr line ``PATH:LINE:COL: error: ``
                    with LINE:COL inside the file, or ``PATH: error: `` for
                    a whole-file problem
  unlocated error   exit 2 otherwise (no path, no location, or a location
                    outside the file)
  internal error    exit 1 (or any other status), or a traceback on stderr
  uncaught          main() raised
  timeout           one input took more than --timeout seconds

Also counted (not failures of the contract's error format): located errors
whose caret line is not the source line at LINE ("wrong caret line").

Prints a table with the date, the machine, counts per outcome and source,
and throughput; exits 1 if any input was unlocated, internal, uncaught or
timed out.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import datetime
import io
import os
import platform
import re
import signal
import sys
import tempfile
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))

from hypothesis import HealthCheck, Phase, given, settings  # noqa: E402

import strategies as S  # noqa: E402
from adelta.cli import main  # noqa: E402

LOCATED = re.compile(r"^(?P<path>.+?):(?P<line>\d+):(?P<col>\d+): error: ")
OUTCOMES = ("compiled", "located error", "unlocated error", "internal error", "uncaught", "timeout")
FAILURES = ("unlocated error", "internal error", "uncaught", "timeout")


class _Timeout(BaseException):
    """Raised by the alarm; a BaseException so that main() does not catch it."""


def _on_alarm(signum, frame):
    raise _Timeout()


def classify(path: str, data: bytes, argv: list[str], timeout: float) -> tuple[str, str, bool]:
    """(outcome, stderr or traceback, caret line wrong)."""
    err, out = io.StringIO(), io.StringIO()
    signal.setitimer(signal.ITIMER_REAL, timeout)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            code = main(argv)
    except _Timeout:
        return "timeout", err.getvalue(), False
    except BaseException:  # noqa: BLE001 - counting them is the point
        return "uncaught", traceback.format_exc(), False
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
    text = err.getvalue()
    if "Traceback" in text or code not in (0, 2):
        return "internal error", f"exit {code}\n{text}", False
    if code == 0:
        return "compiled", text, False
    lines = text.split("\n")
    first = lines[0]
    m = LOCATED.match(first)
    if m and m.group("path") == path:
        src_lines = S.source_lines(data)
        line, col = int(m.group("line")), int(m.group("col"))
        if not 1 <= line <= len(src_lines):
            return "unlocated error", f"line {line} outside the file ({len(src_lines)} lines)\n{text}", False
        the_line = src_lines[line - 1]
        if not 1 <= col <= len(the_line) + 1:
            return "unlocated error", f"column {col} outside line {line} ({len(the_line)} chars)\n{text}", False
        wrong_caret = bool(the_line.strip()) and len(lines) > 1 and lines[1] != "  " + the_line.expandtabs(1)
        return "located error", text, wrong_caret
    if first.startswith(f"{path}: error: "):
        return "located error", text, False
    return "unlocated error", text, False


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{platform.node()} ({cpu}, {os.cpu_count()} CPUs, {platform.system()} {platform.release()}, " \
           f"Python {platform.python_version()})"


class Run:
    def __init__(self, workdir: Path, timeout: float, save: Path | None):
        self.workdir = workdir
        self.timeout = timeout
        self.save = save
        self.counts = collections.Counter()
        self.by_source = collections.defaultdict(collections.Counter)
        self.wrong_caret = 0
        self.examples: dict[str, list[str]] = collections.defaultdict(list)
        self.slowest: list[tuple[float, str, list[str]]] = []
        self.n = 0

    def feed(self, source: str, name: str, data: bytes, steps: list[str]) -> None:
        path = self.workdir / name
        path.write_bytes(data)
        argv = ["info", str(path)] if self.n % 2 == 0 else ["compile", str(path), "--emit", "ir"]
        self.n += 1
        t0 = time.perf_counter()
        outcome, detail, wrong_caret = classify(str(path), data, argv, self.timeout)
        dt = time.perf_counter() - t0
        self.counts[outcome] += 1
        self.by_source[source][outcome] += 1
        self.slowest = sorted(self.slowest + [(dt, source, steps)], key=lambda r: -r[0])[:5]
        if wrong_caret:
            self.wrong_caret += 1
            kind = "wrong caret line"
        else:
            kind = outcome
        if kind in FAILURES or kind == "wrong caret line":
            if len(self.examples[kind]) < 5:
                self.examples[kind].append(f"[{source} {' '.join(argv[:1])}; {steps}]\n{detail.strip()[:1500]}")
            if self.save is not None:
                k = sum(self.counts[f] for f in FAILURES) + self.wrong_caret
                (self.save / f"{kind.replace(' ', '_')}_{k:05d}_{name}").write_bytes(data)


def run_strategy(run: Run, source: str, strategy, count: int, seed: int, name: str) -> None:
    @settings(max_examples=count, deadline=None, database=None, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck))
    @given(strategy)
    def go(item):
        if isinstance(item, S.Mutation):
            run.feed(source, name, item.data, item.steps)
        else:
            run.feed(source, name, item.source.encode(), ["generated"])

    from hypothesis import seed as hseed
    hseed(seed)(go)()


def main_(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--inputs", type=int, default=10_000, help="at least this many inputs (default 10000)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--timeout", type=float, default=20.0, help="seconds per input before it counts as a timeout")
    ap.add_argument("--save-failures", metavar="DIR", help="write every failing input into DIR")
    args = ap.parse_args(argv)

    save = Path(args.save_failures) if args.save_failures else None
    if save:
        save.mkdir(parents=True, exist_ok=True)
    signal.signal(signal.SIGALRM, _on_alarm)
    files = S.CORPUS_FILES
    # 80% mutations of the corpus (split evenly over its files), 10% generated
    # programs, 10% mutated generated programs
    per_file = -(-int(args.inputs * 0.8) // len(files))
    n_gen = -(-int(args.inputs * 0.1) // 1)
    n_mut_gen = max(0, args.inputs - per_file * len(files) - n_gen)
    started = datetime.datetime.now().astimezone()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="adelta-fuzz-") as tmp:
        run = Run(Path(tmp), args.timeout, save)
        for k, f in enumerate(files):
            run_strategy(run, f.name, S.corpus_mutations(files=[f]), per_file, args.seed + k, f.name)
            print(f"  {f.name}: {per_file} inputs, {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
        run_strategy(run, "generated", S.programs(), n_gen, args.seed + 100, "generated.adsl")
        run_strategy(run, "mutated generated", S.program_mutations(), n_mut_gen, args.seed + 101,
                     "generated.adsl")
    seconds = time.perf_counter() - t0

    total = sum(run.counts.values())
    print(f"adelta front-end fuzz: {started:%Y-%m-%d %H:%M %Z} on {machine()}")
    print(f"seed {args.seed}; entry point adelta.cli.main: 'info PATH' and 'compile PATH --emit ir' alternating")
    print()
    print(f"{'outcome':<18} {'inputs':>8} {'share':>7}")
    for o in OUTCOMES:
        print(f"{o:<18} {run.counts[o]:>8} {100 * run.counts[o] / max(1, total):>6.1f}%")
    print(f"{'total':<18} {total:>8}")
    print(f"{'(wrong caret line)':<18} {run.wrong_caret:>8}   located errors whose caret line is another line")
    print()
    print(f"{'source':<22}" + "".join(f"{o.split()[0]:>11}" for o in OUTCOMES))
    for source, c in run.by_source.items():
        print(f"{source:<22}" + "".join(f"{c[o]:>11}" for o in OUTCOMES))
    print()
    print(f"time {seconds:.1f} s, throughput {total / seconds:.1f} inputs/s")
    print("slowest inputs: " + "; ".join(f"{dt:.2f} s ({src} {steps})" for dt, src, steps in run.slowest))
    for kind, items in run.examples.items():
        print(f"\n--- {kind}: first {len(items)} of them")
        for item in items:
            print(item)
            print()
    bad = sum(run.counts[f] for f in FAILURES)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main_())
