"""The device's receive path under 50,000 random and mutated inputs (the benchmark runs 1,000,000)."""

from __future__ import annotations

from firmware_sim.fuzz import fuzz


def test_receive_path_survives_fuzzing() -> None:
    report = fuzz(50_000, seed=1)
    assert report.violations == []
    assert report.inputs == 50_000  # every input consumed: no hang, nothing escaped
    assert report.accepted > 100 and report.bad_frames > 1000  # it exercised both sides of the checks


def test_a_count_below_one_is_refused() -> None:
    """`python -m firmware_sim.fuzz -5` ran 0 inputs and exited 0, as if it had passed."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "firmware_sim.fuzz", "-5"], capture_output=True, text=True)
    assert out.returncode == 2 and "inputs: must be at least 1, got -5" in out.stderr
    assert out.stdout == ""
