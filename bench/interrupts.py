"""Ctrl-C at random moments of ``armhost run --record``: every interrupt must end the program with
exit status 130, exactly one ``error:`` line and no traceback, and leave no recording at the
requested path unless it replays.

    python bench/interrupts.py [--count 200] [--seed 1]

Each trial starts ``armhost run`` (the demo's move, recorded), sends SIGINT after a delay drawn
uniformly over the length of an uninterrupted run (measured first), and classifies what happened:
``interrupted`` (the contract above holds), ``finished`` (the run ended before the signal came), or a
failure. A failure is reported with the delay and the end of its stderr; those in the interpreter's own
first milliseconds, before any code of the program runs, are told apart (``python start-up``): Python
itself either dies of the signal (status -2, silent) or prints a traceback from ``site``.
"""

from __future__ import annotations

import argparse
import collections
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

MOVE = ["--start", "0,0", "--goal", "90,0", "--compare", "linear"]  # the default motion against linear


def armhost() -> str:
    found = shutil.which("armhost", path=str(Path(sys.executable).parent))
    if found is None:
        raise SystemExit("error: armhost is not installed next to this Python (make test installs it)")
    return found


def trial(program: str, delay: float, target: Path) -> tuple[str, float, str]:
    process = subprocess.Popen(
        [program, "run", *MOVE, "--record", str(target)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    began = time.perf_counter()
    time.sleep(delay)
    process.send_signal(signal.SIGINT)
    sent = time.perf_counter() - began
    _, err = process.communicate(timeout=120)
    errors = [line for line in err.splitlines() if line.startswith("error:")]
    recording_ok = True
    if target.exists():
        replay = subprocess.run([program, "replay", str(target)], capture_output=True, text=True)
        recording_ok = replay.returncode == 0
        target.unlink()
    if process.returncode == 0 and recording_ok:
        return "finished", sent, ""
    if (
        process.returncode == 130
        and errors == ["error: interrupted"]
        and "Traceback" not in err
        and recording_ok
    ):
        return "interrupted", sent, ""
    # Before the program's first line runs, Python dies of the signal (-2, silent) or site.py prints a
    # traceback that names no file of the program.
    ours = any(f"/{package}/" in err for package in ("host", "protocol", "firmware_sim"))
    early = (process.returncode == -signal.SIGINT and not err) or ("<frozen site>" in err and not ours)
    kind = "FAILED (python start-up)" if early else "FAILED"
    return kind, sent, f"status {process.returncode}, recording ok {recording_ok}: {err[-300:]!r}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    parser.add_argument("--count", type=int, default=200)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    program = armhost()
    rng = random.Random(args.seed)
    with tempfile.TemporaryDirectory() as directory:
        target = Path(directory) / "run.rrd"
        began = time.perf_counter()
        subprocess.run([program, "run", *MOVE, "--record", str(target)], capture_output=True, check=True)
        full = time.perf_counter() - began
        target.unlink()
        print(f"an uninterrupted run takes {full:.2f} s; {args.count} interrupts uniformly over it")
        counts: collections.Counter[str] = collections.Counter()
        failures = []
        for _ in range(args.count):
            kind, sent, detail = trial(program, rng.uniform(0.0, full), target)
            counts[kind] += 1
            if kind.startswith("FAILED"):
                failures.append(f"  at {sent * 1e3:.0f} ms: {kind}: {detail}")
            leftovers = [p for p in Path(directory).iterdir() if p.name != "run.rrd"]
            if leftovers:
                failures.append(f"  left behind: {[p.name for p in leftovers]}")
                for p in leftovers:
                    p.unlink()
    print(", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
    print("\n".join(failures) if failures else "no failure")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
