"""The front door (host.api): planning a frozen value without I/O, running it as another step, the
library's defaults, and errors that say which setting they concern."""

from __future__ import annotations

import dataclasses
import pickle

import pytest

import host
from host.api import DEFAULT_METHODS, plan_move, run_plan
from host.baselines import LINEAR
from host.errors import GridError, HostError, MotionInfeasibleError, TrajectoryError
from protocol.robot import load_robot


def test_planning_is_a_frozen_value_with_the_deadline_resolved() -> None:
    plan = plan_move((0, 0), (90, 0), step_deg=5)
    assert plan.methods == DEFAULT_METHODS
    assert plan.acceleration_limit == load_robot().limits.acceleration_rad_s2 == 20.0
    linear = plan.motions[plan.methods.index(LINEAR)]
    assert plan.deadline_s == linear.trajectory.duration_s  # the baseline's, resolved
    assert plan.late == [] and len(plan.predicted) == len(plan.motions)
    assert (plan.start_deg, plan.goal_deg) == ((0.0, 0.0), (90.0, 0.0))
    with pytest.raises(dataclasses.FrozenInstanceError):
        plan.deadline_s = 2.0  # type: ignore[misc]


def test_running_a_plan_gives_measured_and_predicted_energies_under_one_set_of_names() -> None:
    plan = plan_move((0, 0), (10, 0), ["linear"], step_deg=5, deadline_s=0.6)
    comparison = run_plan(plan)
    assert comparison.methods == ["linear", "linear-slowed"]
    for energy, summary, predicted in zip(
        comparison.energies, comparison.summaries, comparison.predicted, strict=True
    ):
        assert energy.method == summary.method and not energy.late
        assert energy.measured.supply_j == summary.energy_j
        assert energy.measured.copper_j == summary.copper_loss_j
        assert energy.predicted.supply_j == predicted.supply_j
        assert energy.predicted.copper_j == predicted.copper_j
        assert abs(energy.prediction_error_pct) < 3.0


def test_the_package_re_exports_the_door() -> None:
    assert host.compare is host.api.compare and host.plan_move is plan_move
    with pytest.raises(AttributeError):
        _ = host.no_such_name  # type: ignore[attr-defined]


@pytest.mark.parametrize(
    ("options", "error", "setting"),
    [
        ({"deadline_s": -1.0}, HostError, "deadline"),
        ({"stream_rate": 0}, HostError, "stream rate"),
        ({"acceleration_limit": 0.0}, TrajectoryError, "acceleration limit"),
        ({"goal": (90.5, 0)}, GridError, "goal"),
        ({"goal": (270, 0)}, GridError, "goal"),
    ],
)
def test_an_error_says_which_setting_it_concerns(
    options: dict[str, object], error: type[HostError], setting: str
) -> None:
    goal = options.pop("goal", (90, 0))
    with pytest.raises(error) as caught:
        plan_move((0, 0), goal, **options)  # type: ignore[arg-type]
    assert caught.value.setting == setting and str(caught.value).startswith(f"{setting}: ")
    again = pickle.loads(pickle.dumps(caught.value))  # an atlas worker's error keeps them
    assert (again.setting, again.detail, str(again)) == (setting, caught.value.detail, str(caught.value))


def test_an_error_of_one_method_names_it() -> None:
    exc = MotionInfeasibleError("the arm cannot follow this motion", setting=None).about("paper")
    assert exc.method == "paper" and str(exc) == "paper: the arm cannot follow this motion"
    assert exc.unqualified == "the arm cannot follow this motion"
