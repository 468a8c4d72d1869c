"""The device's receive path under 50,000 random and mutated inputs (the benchmark runs 1,000,000)."""

from __future__ import annotations

from typing import Any

import pytest

from firmware_sim.fuzz import fuzz
from protocol.session import DeviceConfig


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


def test_the_c_endpoint_answers_as_the_model_and_a_difference_is_seen(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """--native: the C session endpoint, fed every input beside the model, answers, accepts, refuses
    and ends in the state the model does; one of another FIFO depth is caught at once."""
    import dataclasses

    from firmware_sim.firmware import native_protocol

    if not native_protocol.AVAILABLE:
        pytest.skip("the C protocol extension is not built")
    import firmware_sim.fuzz as module

    report = fuzz(3_000, seed=2, native=True)
    assert report.violations == [] and report.accepted > 10 and report.rejected > 100
    made = module._EndpointTwin.__init__

    def shallower(self: module._EndpointTwin, config: DeviceConfig, validate: Any) -> None:
        made(self, dataclasses.replace(config, fifo_depth=3), validate)

    monkeypatch.setattr(module._EndpointTwin, "__init__", shallower)
    assert any("the C endpoint" in v for v in fuzz(500, seed=1, native=True).violations)
