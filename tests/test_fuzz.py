"""The device's receive path under 50,000 random and mutated inputs (the benchmark runs 1,000,000)."""

from __future__ import annotations

from firmware_sim.fuzz import fuzz


def test_receive_path_survives_fuzzing() -> None:
    report = fuzz(50_000, seed=1)
    assert report.violations == []
    assert report.inputs == 50_000  # every input consumed: no hang, nothing escaped
    assert report.accepted > 100 and report.bad_frames > 1000  # it exercised both sides of the checks
