"""The robot description loader: the packaged file, and every way a file can be wrong."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import pytest

from protocol.errors import ProtocolError, RobotDescriptionError
from protocol.robot import DEFAULT_ROBOT_FILE, Robot, load_robot, parse_robot


def packaged() -> dict[str, Any]:
    text = resources.files("protocol.data").joinpath(DEFAULT_ROBOT_FILE).read_text("utf-8")
    return tomllib.loads(text)


def leaf_keys(doc: dict[str, Any], prefix: str = "") -> list[str]:
    keys = []
    for name, value in doc.items():
        key = f"{prefix}.{name}" if prefix else name
        keys.extend(leaf_keys(value, key) if isinstance(value, dict) else [key])
    return keys


def with_value(key: str, value: Any) -> dict[str, Any]:
    doc = packaged()
    *tables, last = key.split(".")
    node = doc
    for t in tables:
        node = node[t]
    if value is _DELETE:
        del node[last]
    else:
        node[last] = value
    return doc


_DELETE = object()


def test_packaged_robot_is_table_i(robot: Robot) -> None:
    assert (robot.m1, robot.m2, robot.l1, robot.l2, robot.g) == (0.012, 0.012, 0.1, 0.07, 9.81)
    assert robot.limits.velocity_rad_s == 2.1
    assert robot.grid.theta1_deg == (0.0, 180.0)
    assert robot.grid.theta2_deg == (-180.0, 180.0)


def test_robot_is_frozen(robot: Robot) -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        robot.m1 = 1.0  # type: ignore[misc]


@pytest.mark.parametrize("key", leaf_keys(packaged()))
def test_missing_key_is_named(key: str) -> None:
    with pytest.raises(RobotDescriptionError) as err:
        parse_robot(with_value(key, _DELETE))
    assert err.value.key == key
    assert key in str(err.value)


@pytest.mark.parametrize(
    "key", [k for k in leaf_keys(packaged()) if not k.startswith("robot.") and not k.endswith(".source")]
)
def test_mistyped_value_is_named(key: str) -> None:
    with pytest.raises(RobotDescriptionError, match=key.replace(".", r"\.")):
        parse_robot(with_value(key, "twelve grams"))


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("mass.m1", -0.012),
        ("mass.m2", 0.0),
        ("mass.m1", math.nan),
        ("length.l2", math.inf),
        ("environment.g", -9.81),
        ("limits.velocity_rad_s", 0),
        ("limits.theta1_deg", [90.0, 0.0]),
        ("limits.theta2_deg", [0.0, math.nan]),
        ("limits.theta0_deg", [1.0]),
        ("grid.step_deg", -1.0),
        ("grid.theta1_deg", [-10.0, 180.0]),  # outside the joint limits
        ("mass.m1", True),  # a bool is not a number
        ("robot.name", ""),
        ("actuators.micro-gearmotor.efficiency", 1.5),
        ("actuators.micro-gearmotor.max_duty", 0.0),
        ("actuators.micro-gearmotor.encoder_side", "both"),
        ("actuators.micro-gearmotor.encoder_counts_per_rev", 4096.5),
        ("actuators.sts3215.current_adc_bits", 40),
        ("actuators.sts3215.coulomb_nm", -0.1),
        ("actuator.preset", "warp-drive"),
    ],
)
def test_impossible_value_is_named(key: str, value: Any) -> None:
    with pytest.raises(RobotDescriptionError) as err:
        parse_robot(with_value(key, value))
    assert err.value.key == key


def test_unknown_key_is_rejected() -> None:
    doc = packaged()
    doc["mass"]["m3"] = 0.01
    with pytest.raises(RobotDescriptionError, match=r"mass\.m3: unknown key"):
        parse_robot(doc)


def test_unreadable_and_invalid_files(tmp_path: Path) -> None:
    with pytest.raises(RobotDescriptionError, match="cannot read"):
        load_robot(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[mass\nm1 = 1\n")
    with pytest.raises(RobotDescriptionError, match="not valid TOML"):
        load_robot(bad)
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(RobotDescriptionError, match="UTF-8"):
        load_robot(binary)


def test_error_tree() -> None:
    assert issubclass(RobotDescriptionError, ProtocolError)
    assert issubclass(RobotDescriptionError, ValueError)


def test_file_round_trip(tmp_path: Path) -> None:
    text = resources.files("protocol.data").joinpath(DEFAULT_ROBOT_FILE).read_text("utf-8")
    copy = tmp_path / "arm.toml"
    copy.write_text(text.replace("m2 = 0.012", "m2 = 0.020"))
    robot = load_robot(copy)
    assert robot.m2 == 0.020
    assert robot == dataclasses.replace(load_robot(), m2=0.020)


def test_actuator_presets(robot: Robot) -> None:
    assert robot.actuator.name == "micro-gearmotor"
    micro = robot.actuator
    stall = (
        micro.torque_constant_nm_per_a
        * micro.gear_ratio
        * micro.efficiency
        * micro.supply_v
        / micro.resistance_ohm
    )
    no_load = micro.supply_v / (micro.back_emf_v_s_per_rad * micro.gear_ratio)
    assert stall == pytest.approx(0.177, rel=0.01) and no_load == pytest.approx(10.5, rel=0.02)  # SG90 class
    sts = robot.preset("sts3215")
    assert (sts.torque_constant_nm_per_a, sts.resistance_ohm, sts.rotor_inertia_kg_m2) == (
        1.2116,
        2.676,
        0.0284,
    )
    assert sts.counts_per_joint_rev == 4096 and micro.counts_per_joint_rev == 409600
    with pytest.raises(RobotDescriptionError, match="unknown preset"):
        robot.preset("nope")
