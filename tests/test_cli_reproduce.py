"""``armhost reproduce``: all three comparisons with numbers, and the figures."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from host.cli import main


def test_reproduce_reports_the_three_experiments(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(["reproduce", "--json", "--sweep-step", "30", "--figures", str(tmp_path)]) == 0
    doc = json.loads(capsys.readouterr().out)
    a, b, c = doc["a_inertia_coriolis_share"], doc["b_energy_saving"], doc["c_pose_sweep"]
    assert a["paper_pct"] == 4.0 and 0.5 < a["share_pct"] < 10  # a few percent, as the paper says
    assert a["by_acceleration_limit_pct"]["10.0"] < a["share_pct"] < a["by_acceleration_limit_pct"]["50.0"]
    assert a["with_rotor_inertia_pct"] > a["share_pct"]
    eq, free = b["equal_duration"], b["free_duration"]
    assert eq["duration_s"] == eq["linear_duration_s"]  # equal duration really is equal
    assert free["duration_s"] > free["linear_duration_s"]
    assert eq["copper_saving_pct"] > 0 and free["copper_saving_pct"] > 0  # the map's quantity falls
    assert c["correlation"] > 0.999 and c["offset_w"] > 0
    for name in ("map_paths.png", "cartesian_paths.png", "power_traces.png", "pose_sweep.png"):
        png = tmp_path / name
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000


def test_reproduce_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reproduce", "--sweep-step", "45"]) == 0
    out = capsys.readouterr().out
    for text in (
        "(a) inertia + Coriolis",
        "(b) saving against linear",
        "(c) pose sweep",
        "Where ours differ",
    ):
        assert text in out
