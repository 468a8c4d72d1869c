"""docs/ARCHITECTURE.md names only what exists: every module or folder it names, and every name it
says a module defines."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOC = (ROOT / "docs" / "ARCHITECTURE.md").read_text(encoding="utf-8")
PACKAGES = ("host", "protocol", "firmware_sim", "bench", "tests")


def test_every_path_it_names_exists() -> None:
    roots = "|".join(PACKAGES)
    named = set(re.findall(rf"`((?:{roots})/[\w/]*(?:\.py)?)`", DOC))
    assert len(named) > 30, named
    missing = sorted(p for p in named if not (ROOT / p).exists())
    assert not missing, missing


def test_the_names_it_gives_are_defined_where_it_says() -> None:
    defined = {
        "host.api": ["plan_move", "run_plan", "compare"],
        "host.experiment": ["plan_comparison", "Experiment", "Comparison"],
        "host.devices": ["VirtualController", "LinkedController"],
        "host.streaming": ["PathSamples", "PathSummary", "summarize"],
        "protocol.session.host": ["HostClient"],
        "protocol.session.device": ["DeviceEndpoint"],
        "protocol.session.common": ["DeviceConfig"],
        "protocol.messages": ["Setpoint", "Telemetry", "AnalyzerReading"],
    }
    for module, names in defined.items():
        loaded = importlib.import_module(module)
        for name in names:
            assert f"`{name}`" in DOC, name
            assert hasattr(loaded, name), f"{module}.{name}"
