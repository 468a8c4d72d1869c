"""``armhost plan`` as a user runs it: JSON and summary output, and every kind of bad input."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from importlib import resources
from pathlib import Path

import pytest

from host.cli import main

KEYS = {"method", "step_deg", "start_deg", "goal_deg", "path_deg", "moves", "cost",
        "intermediate_cost", "duration_s", "nodes_expanded", "plan_ms"}  # fmt: skip


def run_cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize(
    ("method", "moves", "cost"),
    [
        ("exact", 114, 0.037809),
        ("paper", 114, 0.037809),
        ("equal-time", 90, 0.039019),
        ("linear", 90, 0.049056),
    ],
)
def test_plan_json(capsys: pytest.CaptureFixture[str], method: str, moves: int, cost: float) -> None:
    code, out, err = run_cli(capsys, "plan", "--start", "0,0", "--goal", "90,0", "--method", method, "--json")
    assert code == 0 and err == ""
    doc = json.loads(out)
    assert doc.keys() >= KEYS
    assert doc["method"] == method and doc["moves"] == moves
    assert doc["cost"] == pytest.approx(cost, abs=5e-7)
    assert doc["start_deg"] == [0.0, 0.0] and doc["goal_deg"] == [90.0, 0.0]
    assert doc["path_deg"][0] == [0.0, 0.0] and doc["path_deg"][-1] == [90.0, 0.0]
    assert len(doc["path_deg"]) == moves + 1
    assert doc["step_deg"] == 1.0


def test_plan_summary_and_output_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    target = tmp_path / "plan.json"
    code, out, _ = run_cli(
        capsys, "plan", "--start", "0,0", "--goal", "90,0", "--method", "exact", "--output", str(target)
    )
    assert code == 0
    assert "moves            114" in out and "0.037809" in out and "(57°, 57°)" in out
    assert "22.9% less" in out  # against the linear path's 0.049056
    doc = json.loads(target.read_text())
    assert doc["moves"] == 114 and len(doc["path_deg"]) == 115


def test_output_is_written_after_the_result_is_printed(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A write that fails although the path looked writable (a full disk) loses nothing printed."""

    def disk_full(path: object, obj: object) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("host.cli.plan.write_json_file", disk_full)
    target = tmp_path / "plan.json"
    code, out, err = run_cli(
        capsys,
        "plan",
        "--start",
        "0,0",
        "--goal",
        "90,0",
        "--method",
        "exact",
        "--json",
        "--output",
        str(target),
    )
    assert code == 1 and json.loads(out)["moves"] == 114
    assert err == f"error: --output: cannot write {target}: No space left on device\n"
    assert not target.exists()


def test_the_default_is_the_optimal_motion(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """Without --method, plan gives the motion of least predicted supply energy: not above the
    straight line, timed either way, and at the goal by the straight line's duration."""
    target = tmp_path / "optimal.json"
    code, out, err = run_cli(
        capsys, "plan", "--start", "0,0", "--goal", "90,0", "--json", "--output", str(target)
    )
    assert code == 0 and err == ""
    doc = json.loads(out)
    assert doc["method"] == "optimal" and doc["start_deg"] == [0.0, 0.0] and doc["goal_deg"] == [90.0, 0.0]
    assert doc["energy_j"] <= doc["linear_optimal_j"] <= doc["baseline_j"]
    assert doc["saving_pct"] == pytest.approx(100 * (1 - doc["energy_j"] / doc["baseline_j"]))
    assert doc["duration_s"] <= doc["deadline_s"] < doc["window_s"]
    written = json.loads(target.read_text())["trajectory"]
    q = written["q_rad"]
    assert q[0] == pytest.approx([0.0, 0.0], abs=1e-12) and q[-1] == pytest.approx([math.pi / 2, 0.0])
    code, text, _ = run_cli(capsys, "plan", "--start", "0,0", "--goal", "90,0")
    assert code == 0 and text.startswith("optimal motion (0°, 0°) → (90°, 0°)")
    assert f"{doc['energy_j']:.4f} J predicted" in text and "less" in text


def test_plan_other_step(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run_cli(
        capsys, "plan", "--start", "10.5,-20", "--goal", "120,30.5", "--step", "0.5", "--json"
    )
    assert code == 0
    doc = json.loads(out)
    assert doc["start_deg"] == [10.5, -20.0] and doc["goal_deg"] == [120.0, 30.5] and doc["step_deg"] == 0.5


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--start", "0.5,0", "--goal", "90,0"], r"error: --start: θ1 = 0\.5° is not on the 1° grid"),
        (["--start", "0,0", "--goal", "190,0"], r"error: --goal: θ1 = 190° is outside the joint limits"),
        (["--start", "0,-181", "--goal", "90,0"], r"error: --start: θ2 = -181° is outside the joint limits"),
        (["--start", "0,0", "--goal", "90,0", "--step", "0.7"], r"error: --step: 0\.7° does not divide"),
        (
            ["--start", "0,0", "--goal", "90,0", "--robot", "/nonexistent/arm.toml"],
            r"error: cannot read robot",
        ),
        (  # refused before the 483 GiB map is allocated
            ["--start", "0,0", "--goal", "90,0", "--step", "0.001"],
            r"error: --step: 0\.001° makes a 180001 × 360001 grid of 64,800,540,001 nodes, more than",
        ),
        (
            ["--start", "0,0", "--goal", "90,0", "--output", "/nonexistent/dir/plan.json"],
            r"error: --output: the directory /nonexistent/dir does not exist",
        ),
    ],
)
def test_plan_bad_values(capsys: pytest.CaptureFixture[str], argv: list[str], message: str) -> None:
    code, out, err = run_cli(capsys, "plan", *argv)
    assert code == 1 and out == ""
    assert err.count("\n") == 1, "one line, no traceback"
    assert re.search(message, err), err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--start", "0", "--goal", "90,0"], "argument --start: expected two angles"),
        (["--start", "zero,0", "--goal", "90,0"], "argument --start: 'zero' is not a number"),
        (["--start", "0,0", "--goal", "nan,0"], "argument --goal: 'nan' is not a finite angle"),
        (["--start", "0,0", "--goal", "90,0", "--step", "-1"], "argument --step: must be a positive"),
        (["--start", "0,0", "--goal", "90,0", "--method", "fast"], "argument --method: invalid choice"),
        (["--goal", "90,0"], "the following arguments are required: --start"),
    ],
)
def test_plan_malformed_arguments(capsys: pytest.CaptureFixture[str], argv: list[str], message: str) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["plan", *argv])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "error: " in err and message in err and "Traceback" not in err


def test_broken_robot_file_names_the_key(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    text = resources.files("protocol.data").joinpath("paper_arm.toml").read_text("utf-8")
    bad = tmp_path / "arm.toml"
    bad.write_text(text.replace("m1 = 0.012", "m1 = -0.012"))
    code, _, err = run_cli(capsys, "plan", "--start", "0,0", "--goal", "90,0", "--robot", str(bad))
    assert code == 1 and err.startswith("error: mass.m1: must be positive")


def test_debug_shows_traceback() -> None:
    with pytest.raises(ValueError, match="not on the 1° grid"):
        main(["--debug", "plan", "--start", "0.5,0", "--goal", "90,0"])


def test_module_and_console_script_entry_points() -> None:
    args = ["plan", "--start", "0,0", "--goal", "90,0", "--method", "exact", "--json"]
    via_module = subprocess.run(
        [sys.executable, "-m", "host", *args], capture_output=True, text=True, check=True
    )
    script = Path(sys.executable).with_name("armhost")
    via_script = subprocess.run([str(script), *args], capture_output=True, text=True, check=True)
    for proc in (via_module, via_script):
        assert json.loads(proc.stdout)["moves"] == 114
    help_text = subprocess.run(
        [str(script), "plan", "--help"], capture_output=True, text=True, check=True
    ).stdout
    assert "--method" in help_text and "equal-time" in help_text


def test_a_move_to_where_the_arm_is_says_so(capsys: pytest.CaptureFixture[str]) -> None:
    """Start = goal once printed "arriving by the 0.00 s deadline" and "1 candidates": there is no
    motion, the arm holds the pose over the window."""
    code, out, err = run_cli(capsys, "plan", "--start", "0,0", "--goal", "0,0")
    assert code == 0 and err == ""
    assert "0.00 s deadline" not in out and "candidates" not in out
    assert "start and goal are the same pose" in out
    assert re.search(r"^  duration +none: the arm holds \(0°, 0°\)", out, re.M), out
    assert re.search(r"^  planning +1 candidate,", out, re.M), out
    code, out, _ = run_cli(capsys, "plan", "--start", "0,0", "--goal", "0,0", "--deadline", "2")
    assert code == 0 and "holds (0°, 0°) until the 2.00 s deadline" in out, out


def test_a_deadline_no_motion_can_meet_is_one_clear_line(capsys: pytest.CaptureFixture[str]) -> None:
    """It once said "deadline:" twice, with 0.100 s and the solver's own 0.096 s (the deadline less
    the end filter) side by side; the time it needs is stated in the deadline's own terms."""
    code, out, err = run_cli(capsys, "plan", "--start", "0,0", "--goal", "90,0", "--deadline", "0.1")
    assert code == 1 and out == "" and err.count("\n") == 1
    assert err.count("deadline") == 1 and err.startswith("error: --deadline: no motion arrives by 0.100 s"), (
        err
    )
    needed = re.search(r"the straight line needs more than (\d\.\d{3}) s", err)
    assert needed is not None, err
    # and that is the earliest deadline that plans: a little more does, a little less does not
    assert run_cli(capsys, "plan", "--start", "0,0", "--goal", "90,0", "--deadline", needed.group(1))[0] == 1
    later = f"{float(needed.group(1)) + 0.002:.3f}"
    assert run_cli(capsys, "plan", "--start", "0,0", "--goal", "90,0", "--deadline", later)[0] == 0


def test_a_wider_rounding_is_explained(capsys: pytest.CaptureFixture[str]) -> None:
    """(0°, 0°) → (180°, 0°) is best with its corners rounded as for 11 rad/s²: the summary once
    said only "rounded for 11 rad/s²", as if the acceleration limit had been lowered."""
    code, out, _ = run_cli(capsys, "plan", "--start", "0,0", "--goal", "180,0")
    assert code == 0
    (path,) = [line for line in out.splitlines() if line.startswith("  path")]
    assert re.search(r"corners rounded wider, as the smoothing for 11 rad/s² rounds them", path), path
    assert "within the 20 rad/s² limit" in path, path


def test_the_acceleration_limit_defaults_to_the_robot_files(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """The default of ``--acceleration-limit`` is the robot file's ``limits.acceleration_rad_s2``."""
    text = resources.files("protocol.data").joinpath("paper_arm.toml").read_text("utf-8")
    assert "acceleration_rad_s2 = 20.0" in text
    arm = tmp_path / "arm.toml"
    arm.write_text(text.replace("acceleration_rad_s2 = 20.0", "acceleration_rad_s2 = 12.5"))
    move = ("--start", "0,0", "--goal", "90,0", "--step", "5", "--json")
    code, out, _ = run_cli(capsys, "plan", *move, "--robot", str(arm))
    assert code == 0 and json.loads(out)["acceleration_limit_rad_s2"] == 12.5
    code, out, _ = run_cli(capsys, "plan", *move)
    assert code == 0 and json.loads(out)["acceleration_limit_rad_s2"] == 20.0
