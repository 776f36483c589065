"""Benchmark of refusals: how long ``comanip validate FILE`` and ``comanip run FILE`` take to
refuse every file of the malformed-input corpus (tests/data/bad_*.toml and tests/data/malformed/),
plus a 20 GB sparse file and a 1.5 MB one made here.

Two figures per command: the refusal itself, in-process (``comanip.cli.main`` after the imports
are warm: what the input costs), and the whole fresh process (start-up included: what a user
waits for). Printed: the number of files, the median and the max, the slowest files, and any
file that was not refused with exit 2 (the absurd values that wait for the typed schema's
ranges). The target is every refusal under 1 s. Not a test: run
``python bench/bench_refusal.py [--in-process-only]``.
"""

from __future__ import annotations

import io
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from comanip.cli import main as cli_main

DATA = Path(__file__).resolve().parent.parent / "tests" / "data"


def corpus(tmp: Path) -> list[Path]:
    """The corpus files and the two made here."""
    files = sorted([*DATA.glob("bad_*.toml"), *(DATA / "malformed").glob("bad_*")])
    sparse = tmp / "sparse_20GB.toml"
    with sparse.open("wb") as fh:
        fh.truncate(20 * 1024**3)
    big = tmp / "big_1.5MB.toml"
    big.write_text("# padding\n" * 150_000)
    return [*files, sparse, big]


def in_process(cmd: str, path: Path, out_dir: Path) -> tuple[float, int]:
    args = [cmd, str(path)] + (["--out", str(out_dir), "--no-plots"] if cmd == "run" else [])
    t0 = time.perf_counter()
    code = cli_main(args, stdout=io.StringIO(), stderr=io.StringIO())
    return time.perf_counter() - t0, code


# As an ordinary installation: bytecode cached (this environment may set PYTHONDONTWRITEBYTECODE,
# which recompiles comanip at every start).
ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def fresh_process(cmd: str, path: Path, out_dir: Path) -> tuple[float, int]:
    script = Path(sys.executable).parent / "comanip"
    argv = [str(script)] if script.exists() else [sys.executable, "-m", "comanip"]
    args = [cmd, str(path)] + (["--out", str(out_dir), "--no-plots"] if cmd == "run" else [])
    t0 = time.perf_counter()
    proc = subprocess.run([*argv, *args], capture_output=True, check=False, env=ENV)
    return time.perf_counter() - t0, proc.returncode


def report(
    title: str, files: list[Path], measure: Callable[[str, Path, Path], tuple[float, int]]
) -> None:
    print(f"== {title}")
    with tempfile.TemporaryDirectory() as tmp:
        for cmd in ("validate", "run"):
            rows = []
            for path in files:
                dt, code = measure(cmd, path, Path(tmp) / "out")
                rows.append((dt, code, path.name))
            refused = [r for r in rows if r[1] == 2]
            times = [r[0] for r in refused]
            print(
                f"{cmd:<9} {len(rows)} files, {len(refused)} refused with exit 2: median "
                f"{statistics.median(times):.3f} s, max {max(times):.3f} s "
                f"({max(refused)[2]})"
            )
            slow = sorted(refused, reverse=True)[:3]
            print("          slowest refusals: " + ", ".join(f"{n} {t:.3f} s" for t, _, n in slow))
            others = [f"{n} (exit {c})" for _, c, n in rows if c != 2]
            if others:
                print(f"          not refused: {', '.join(others)}")


def main() -> None:
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"load average {load:.2f} ({os.cpu_count()} CPUs)")
    with tempfile.TemporaryDirectory() as tmp:
        files = corpus(Path(tmp))
        # Warm the imports (and the plant for the files that get as far as a run).
        cli_main(["validate", "brahmi2013"], stdout=io.StringIO(), stderr=io.StringIO())
        report("in-process (imports warm)", files, in_process)
        if "--in-process-only" not in sys.argv:
            report("fresh process (start-up included)", files, fresh_process)


if __name__ == "__main__":
    main()
