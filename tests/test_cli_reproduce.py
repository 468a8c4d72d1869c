"""``armhost reproduce``: all three comparisons with numbers, and the figures; the table's figures
computed for whatever robot it is given, and its explanations worded by the signs of the figures."""

from __future__ import annotations

import copy
import json
import re
import subprocess
import sys
from importlib import resources
from pathlib import Path
from typing import Any

import pytest

from host.cli import main
from host.figures import FIGURES
from host.paper import render

MOVE = ["--start", "0,0", "--goal", "90,0"]


def planned_moves(capsys: pytest.CaptureFixture[str], method: str, *robot: str) -> int:
    assert main(["plan", *MOVE, "--method", method, "--json", *robot]) == 0
    return int(json.loads(capsys.readouterr().out)["moves"])


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], Path]:
    directory = tmp_path_factory.mktemp("figures") / "new"  # reproduce creates it
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "host",
            "reproduce",
            "--json",
            "--sweep-step",
            "30",
            "--figures",
            str(directory),
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout), directory


def test_the_energy_optimal_motion_beside_the_papers(reproduced: tuple[dict[str, Any], Path]) -> None:
    """(b) on the rig: the energy-optimal motion against linear over each comparison's one window,
    saving more than the paper's method does at the same deadline; and the paper's method's distance
    from the optimum split into its timing and its path, the parts adding up to the whole."""
    doc, _ = reproduced
    b = doc["b_energy_saving"]
    for label in ("equal_duration", "free_duration"):
        comparison = b[label]
        optimal = comparison["optimal"]
        assert optimal["duration_s"] <= comparison["deadline_s"] + 1e-9
        assert optimal["supply_saving_pct"] > comparison["supply_saving_pct"] > 0
        assert optimal["energy_j"] == pytest.approx(optimal["predicted_energy_j"], rel=0.01)
        assert optimal["supply_saving_pct"] == pytest.approx(
            100 * (1 - optimal["energy_j"] / comparison["linear_energy_j"])
        )
    assert b["equal_duration"]["optimal"]["supply_saving_pct"] >= 5.0
    gap = b["paper_gap"]
    assert gap["deadline_s"] == pytest.approx(b["free_duration"]["duration_s"])
    assert gap["optimal_j"] <= gap["paper_timed_optimally_j"] <= gap["paper_j"]
    assert gap["timing_pct"] + gap["geometry_pct"] == pytest.approx(gap["above_optimum_pct"])
    assert gap["timing_pct"] > gap["geometry_pct"] > 0  # most of the gap is timing


def test_reproduce_reports_the_three_experiments(reproduced: tuple[dict[str, Any], Path]) -> None:
    doc, directory = reproduced
    a, b, c = doc["a_inertia_coriolis_share"], doc["b_energy_saving"], doc["c_pose_sweep"]
    assert 0.5 < a["share_pct"] < 10  # a few percent, as the paper says
    assert a["by_acceleration_limit_pct"]["10.0"] < a["share_pct"] < a["by_acceleration_limit_pct"]["50.0"]
    assert a["with_rotor_inertia_pct"] > a["share_pct"]
    eq, free = b["equal_duration"], b["free_duration"]
    assert eq["duration_s"] == eq["linear_duration_s"]  # equal duration really is equal
    assert eq["moves"] == eq["linear_moves"] < free["moves"]
    assert free["duration_s"] > free["linear_duration_s"]
    assert eq["copper_saving_pct"] > 0 and free["copper_saving_pct"] > 0  # the map's quantity falls
    assert c["correlation"] > 0.999 and c["offset_w"] > 0
    assert doc["figures"] == [str(directory / name) for name in FIGURES]
    for name in doc["figures"]:
        png = Path(name)
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000


def test_move_counts_are_those_of_plan(
    capsys: pytest.CaptureFixture[str], reproduced: tuple[dict[str, Any], Path]
) -> None:
    doc, _ = reproduced
    free, eq = doc["b_energy_saving"]["free_duration"], doc["b_energy_saving"]["equal_duration"]
    assert free["moves"] == planned_moves(capsys, "exact")
    assert eq["moves"] == planned_moves(capsys, "equal-time")
    assert eq["linear_moves"] == planned_moves(capsys, "linear")


def test_reproduce_table_for_a_heavier_arm(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """With a heavier end-effector mass the optimum changes; the table's move counts follow it."""
    text = resources.files("protocol.data").joinpath("paper_arm.toml").read_text("utf-8")
    assert "m2 = 0.012" in text
    heavy = tmp_path / "heavy.toml"
    heavy.write_text(text.replace("m2 = 0.012", "m2 = 0.03"))
    robot = ["--robot", str(heavy)]
    exact, equal_time = planned_moves(capsys, "exact", *robot), planned_moves(capsys, "equal-time", *robot)
    assert exact != planned_moves(capsys, "exact")  # the robot does change the optimum
    assert main(["reproduce", "--sweep-step", "45", *robot]) == 0
    out = capsys.readouterr().out
    for text in ("(a) inertia + Coriolis", "(c) pose sweep", "Where ours differ"):
        assert text in out
    assert re.search(
        rf"^\(b\) saving against linear, equal duration \(V-path, {equal_time} moves\) ", out, re.M
    )
    assert re.search(rf"^    saving against linear, free duration \(exact, {exact} moves\) ", out, re.M)


def test_bad_figures_directory_is_refused_before_the_experiments(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    def never(*args: object, **kwargs: object) -> None:
        raise AssertionError("the experiments ran")

    monkeypatch.setattr("host.paper.inertia_share", never)
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main(["reproduce", "--figures", str(blocker / "figures")]) == 1
    assert capsys.readouterr().err == f"error: --figures: {blocker} is not a directory\n"


def paper_column(table: str, label: str) -> str:
    """The paper's figure in the row labelled ``label``: the first word after the label."""
    (line,) = [line for line in table.splitlines() if line.startswith(label)]
    return line[len(label) :].split()[0]


def notes(table: str) -> str:
    """The explanations, unwrapped."""
    return " ".join(table.split("Where ours differ, and why:")[1].split())


def test_table_shows_the_doc_figures(reproduced: tuple[dict[str, Any], Path]) -> None:
    """The paper's figures and the move counts come from the document, not from the text."""
    doc = copy.deepcopy(reproduced[0])
    doc["a_inertia_coriolis_share"]["paper_pct"] = 7.5
    doc["b_energy_saving"]["paper_pct"] = 12.0
    doc["b_energy_saving"]["equal_duration"]["moves"] = 91
    doc["b_energy_saving"]["free_duration"]["moves"] = 113
    table = render(doc)
    assert paper_column(table, "(a) inertia + Coriolis share of ∫|τ|², (0,0)→(45,45)→(90,0)") == "7.5%"
    assert paper_column(table, "(b) saving against linear, equal duration (V-path, 91 moves)") == "12%"
    assert "    saving against linear, free duration (exact, 113 moves)" in table
    assert "The paper's 12% does not say" in notes(table)


def test_explanation_follows_the_signs(reproduced: tuple[dict[str, Any], Path]) -> None:
    doc = reproduced[0]
    b = doc["b_energy_saving"]
    free_copper = b["free_duration"]["copper_saving_pct"]
    free_supply = b["free_duration"]["supply_saving_pct"]
    # the packaged arm, both over one window: copper and supply energy fall
    assert free_copper > 0 and free_supply > 0
    assert (
        f"its copper loss falls by {free_copper:.1f}%, and its supply energy falls by {free_supply:.1f}%."
        in notes(render(doc))
    )

    supply_rises = copy.deepcopy(doc)
    supply_rises["b_energy_saving"]["free_duration"]["supply_saving_pct"] = -3.0
    text = notes(render(supply_rises))
    assert f"its copper loss falls by {free_copper:.1f}%, but its supply energy rises by 3.0%." in text

    same_time = copy.deepcopy(doc)
    free = same_time["b_energy_saving"]["free_duration"]
    free["duration_s"] = free["linear_duration_s"]
    text = notes(render(same_time))
    assert "The exact optimum takes no longer than the linear path; measured with it over one" in text
    assert "cannot arrive" not in text

    reversed_ = copy.deepcopy(doc)
    eq = reversed_["b_energy_saving"]["equal_duration"]
    eq["copper_saving_pct"], eq["supply_saving_pct"], eq["torque_squared_saving_pct"] = -2.0, -4.0, -1.5
    text = notes(render(reversed_))
    assert "The copper loss, the quantity the power map models, rises by 2.0% at equal duration;" in text
    assert "the supply energy rises by 4.0%: it also pays" in text and "only by" not in text
    assert "trajectories rises by 1.5% (equal duration)" in text

    rotor = copy.deepcopy(doc)
    a = rotor["a_inertia_coriolis_share"]
    a["with_rotor_inertia_pct"] = a["share_pct"] - 1.0
    assert f"lowers it to {a['share_pct'] - 1.0:.1f}%." in notes(render(rotor))
