"""Packaging: the pure-Python kernels against the compiled ones and the independent references, the
kernel switch, the default paths with the POSIX-only modules blocked, ``--version``, the typed
markers, and what an installed (non-editable) copy contains."""

from __future__ import annotations

import importlib.metadata
import importlib.util
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from test_planning import assert_valid_path, maps_with_endpoints, mcp_cost, reference_dijkstra

from firmware_sim.cli import main as device_main
from firmware_sim.errors import SimConfigError
from firmware_sim.hardware import Hardware, tick_python
from firmware_sim.rig import Rig
from host.cli import main as host_main
from host.grid import Grid
from host.planning import _gridsearch_py
from host.planning.search import search
from host.powermap import power_map
from protocol.robot import Robot

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("host", "protocol", "firmware_sim")
KERNELS = {  # module with a KERNEL: its compiled extension
    "host.planning.search": "host.planning._gridsearch",
    "firmware_sim.hardware": "firmware_sim._hardware",
}


def has_compiled(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


needs_compiled_search = pytest.mark.skipif(
    not has_compiled("host.planning._gridsearch"), reason="installed without the compiled search"
)
needs_compiled_hardware = pytest.mark.skipif(
    not has_compiled("firmware_sim._hardware"), reason="installed without the compiled hardware"
)


def run_python(code: str, *, env: dict[str, str] | None = None, cwd: Path | None = None) -> str:
    """Run ``code`` in a fresh interpreter; returns its stdout (stderr must be empty unless the code
    writes there itself)."""
    full_env = {k: v for k, v in os.environ.items() if k != "ARMSIM_NO_EXTENSIONS"}
    full_env.update(env or {})
    out = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        timeout=120,
        env=full_env,
        cwd=cwd,
    )
    assert out.returncode == 0, out.stderr
    return out.stdout


# --- the grid search in Python ------------------------------------------------------------------------


@needs_compiled_search
@settings(max_examples=300, deadline=None)
@given(maps_with_endpoints())
def test_python_search_is_the_compiled_search(case) -> None:
    # Same cost, same number of nodes expanded, same path among equal-cost ones, in every mode: the
    # heaps sift alike, so ties (plateaus, zeros) are broken alike.
    costs, start, goal = case
    for kwargs in ({}, {"heuristic": False}, {"stop_on_discovery": True}):
        ours = search(costs, start, goal, kernel="python", **kwargs)  # type: ignore[arg-type]
        theirs = search(costs, start, goal, kernel="compiled", **kwargs)  # type: ignore[arg-type]
        np.testing.assert_array_equal(ours[0], theirs[0])
        assert ours[1:] == theirs[1:]


@settings(max_examples=200, deadline=None)
@given(maps_with_endpoints())
def test_python_search_finds_the_minimum(case) -> None:
    # The planner tests' key properties, on the Python kernel alone (it may be the only one installed).
    costs, start, goal = case
    reference = reference_dijkstra(costs, start, goal)
    _, exact, expanded = search(costs, start, goal, kernel="python")
    assert exact == pytest.approx(reference, rel=1e-9, abs=1e-12)
    assert exact == pytest.approx(mcp_cost(costs, start, goal), rel=1e-9, abs=1e-12)
    assert 1 <= expanded <= costs.size
    for kwargs in ({"heuristic": False}, {"stop_on_discovery": True}):
        path, cost, _ = search(costs, start, goal, kernel="python", **kwargs)  # type: ignore[arg-type]
        assert cost == pytest.approx(exact, rel=1e-9, abs=1e-12)
        assert_valid_path(path, costs, start, goal, cost)
    _, _, plain = search(costs, start, goal, kernel="python", heuristic=False)
    assert expanded <= plain


def test_python_search_on_the_paper_move(robot: Robot, grid_1deg: Grid) -> None:
    # The figures the README prints for `armhost plan … --method exact` (and docs/REFERENCES.md's cost).
    costs = power_map(robot, grid_1deg)
    start, goal = grid_1deg.index_of(("0", "0"), "s"), grid_1deg.index_of(("90", "0"), "g")
    path, cost, expanded = search(costs, start, goal, kernel="python")
    assert len(path) - 1 == 114 and expanded == 3012
    assert cost == pytest.approx(0.037809, abs=5e-7)
    _, paper, _ = search(costs, start, goal, kernel="python", stop_on_discovery=True)
    assert paper == pytest.approx(cost, rel=1e-12)


@pytest.mark.parametrize("bad", [-1.0, np.nan, np.inf])
def test_python_search_rejects_what_the_compiled_one_rejects(bad: float) -> None:
    costs = np.ones((4, 4))
    costs[2, 1] = bad
    with pytest.raises(ValueError, match=r"finite and non-negative; node \(2, 1\) is not"):
        _gridsearch_py.search(costs, 0, 0, 3, 3, 0, True)
    with pytest.raises(IndexError, match="outside the cost array"):
        _gridsearch_py.search(np.ones((4, 4)), 0, 0, 0, 9, 0, True)
    with pytest.raises(ValueError, match="2-D float64"):
        _gridsearch_py.search(np.ones(4), 0, 0, 0, 3, 0, True)
    with pytest.raises(ValueError, match="2-D float64"):
        _gridsearch_py.search(np.ones((4, 4), dtype=np.float32), 0, 0, 3, 3, 0, True)
    with pytest.raises(ValueError, match="empty"):
        _gridsearch_py.search(np.ones((0, 4)), 0, 0, 0, 0, 0, True)
    with pytest.raises(ValueError, match="mode"):
        _gridsearch_py.search(np.ones((4, 4)), 0, 0, 3, 3, 2, True)
    with pytest.raises(ValueError, match="unknown kernel"):
        search(np.ones((4, 4)), (0, 0), (3, 3), kernel="fortran")  # type: ignore[arg-type]


# --- the hardware in Python -------------------------------------------------------------------------


def test_python_hardware_is_the_reference_model(robot: Robot) -> None:
    rig = Rig(robot, None)
    state, duty = (0.1, 0.4, -0.3, 0.5, -1.0, 2.0), (0.2, -0.4, 0.6)
    ours = Hardware(rig.plant, rig.motors, kernel="python").tick(state, duty, 4, rig.dt)
    assert ours == tick_python(rig.plant, rig.motors, state, duty, 4, rig.dt)
    with pytest.raises(SimConfigError, match="unknown hardware kernel"):
        Hardware(rig.plant, rig.motors, kernel="verilog")  # type: ignore[arg-type]


SCRIPTED_MOVE = """
    import json, math
    from firmware_sim.hardware import KERNEL
    from firmware_sim.rig import Rig, RigConfig
    from protocol.robot import load_robot

    rig = Rig(load_robot(), None, RigConfig(initial_deg=(0.0, 10.0, 20.0)))
    rig.enable()
    for k in range(1, 201):
        s = 0.5 - 0.5 * math.cos(math.pi * k / 200)
        w = 0.5 * math.pi / 0.2 * math.sin(math.pi * k / 200)
        rig.command(100 + k, (0.0, math.radians(10 + 40 * s), math.radians(20 - 60 * s)),
                    (0.0, math.radians(40) * w, -math.radians(60) * w))
    rig.run(400)
    print(json.dumps({"kernel": KERNEL, "state": rig.state, "supply": rig.energy.supply,
                      "copper": rig.energy.copper, "analyzer": rig.analyzer.energy}))
"""


@needs_compiled_hardware
def test_the_switch_runs_the_rig_on_the_python_model() -> None:
    # ARMSIM_NO_EXTENSIONS=1 at run time: the whole rig on tick_python, the same move as compiled to
    # rounding (the encoders quantise the same states, so the firmware commands the same duties).
    compiled = json.loads(run_python(SCRIPTED_MOVE))
    python = json.loads(run_python(SCRIPTED_MOVE, env={"ARMSIM_NO_EXTENSIONS": "1"}))
    assert (compiled["kernel"], python["kernel"]) == ("compiled", "python")
    np.testing.assert_allclose(python["state"], compiled["state"], rtol=1e-9, atol=1e-12)
    for key in ("supply", "copper", "analyzer"):
        assert python[key] == pytest.approx(compiled[key], rel=1e-9), key


# --- which kernel, and saying so -----------------------------------------------------------------------


def test_kernel_is_the_compiled_one_where_installed() -> None:
    switched_off = os.environ.get("ARMSIM_NO_EXTENSIONS", "") not in ("", "0")
    for module, compiled in KERNELS.items():
        expected = "compiled" if has_compiled(compiled) and not switched_off else "python"
        assert expected == importlib.import_module(module).KERNEL, module


FALLBACK_WARNINGS = """
    import logging, numpy as np
    records = []
    class Keep(logging.Handler):
        def emit(self, record):
            records.append((record.name, record.levelname, record.getMessage()))
    logging.getLogger().addHandler(Keep())
    from firmware_sim.hardware import KERNEL as HARDWARE, Hardware
    from firmware_sim.rig import Rig
    from host.planning.search import KERNEL as SEARCH, search
    from protocol.robot import load_robot
    assert (SEARCH, HARDWARE) == ("python", "python"), (SEARCH, HARDWARE)
    assert not records, records  # importing says nothing; using it does, once
    for _ in range(3):
        search(np.ones((5, 5)), (0, 0), (4, 4))
        Rig(load_robot(), None)
    for name, level, message in records:
        print(name, level, message)
"""


def test_the_fallback_warns_once_through_logging() -> None:
    out = run_python(FALLBACK_WARNINGS, env={"ARMSIM_NO_EXTENSIONS": "1"})
    lines = out.splitlines()
    assert len(lines) == 2, out
    assert lines[0].startswith("host.planning.search WARNING ") and "slower" in lines[0]
    assert lines[1].startswith("firmware_sim.hardware WARNING ") and "slower" in lines[1]


@needs_compiled_search
def test_asking_for_a_kernel_that_is_not_there_is_an_error() -> None:
    code = """
        import numpy as np
        from firmware_sim.errors import SimConfigError
        from firmware_sim.hardware import Hardware
        from firmware_sim.rig import Rig
        from host.planning.search import search
        from protocol.robot import load_robot
        try:
            search(np.ones((3, 3)), (0, 0), (2, 2), kernel="compiled")
        except ValueError as exc:
            print(exc)
        rig = Rig(load_robot(), None)
        try:
            Hardware(rig.plant, rig.motors, kernel="compiled")
        except SimConfigError as exc:
            print(exc)
    """
    out = run_python(code, env={"ARMSIM_NO_EXTENSIONS": "1"}).splitlines()
    assert len(out) == 2 and all("not installed" in line for line in out), out


# --- the default paths without the POSIX-only modules --------------------------------------------------

WITHOUT_POSIX = """
    import contextlib, io, json, os, sys
    import serial  # pyserial picks its backend by os.name (serialwin32 on Windows): loaded as it is here
    for name in ("fcntl", "termios", "tty", "pty", "resource", "grp", "pwd"):
        sys.modules[name] = None  # what Windows lacks: `import fcntl` now raises ImportError
    del os.fchmod  # Windows has none before Python 3.13
    try:
        import termios
    except ImportError:
        pass
    else:
        raise SystemExit("the block does not work")
    from firmware_sim.cli import main as device
    from host.cli import main as host

    results = {}
    for name, main, argv in (
        ("run", host, ["run", "--start", "0,0", "--goal", "10,0", "--method", "linear", "--json"]),
        ("plan", host, ["plan", "--start", "0,0", "--goal", "90,0", "--method", "exact", "--json",
                        "--output", "plan.json"]),
        ("serve", device, ["serve", "-i", "virtual", "-c", "no-posix", "--lockstep", "--duration", "0.05",
                           "--status-every", "0"]),
        ("run serial", host, ["run", "--start", "0,0", "--goal", "10,0", "--method", "linear", "--json",
                              "--transport", "serial"]),
        ("serve on a pty", device, ["serve", "--serial", "pty", "--duration", "0.05"]),
        ("slcan on a pty", device, ["serve", "-i", "slcan", "-c", "pty", "--duration", "0.05"]),
    ):
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(argv)
        results[name] = (code, out.getvalue(), err.getvalue())
    results["loaded"] = sorted(n for n in ("fcntl", "termios", "tty", "pty") if sys.modules.get(n))
    print(json.dumps(results))
"""


def test_default_paths_run_without_the_posix_only_modules(tmp_path: Path) -> None:
    # Windows has no fcntl, termios, tty or pty (nor os.fchmod before 3.13): `armhost run` on the
    # virtual bus, `armhost plan --output` and `armsim-device serve` on a python-can bus need none.
    results = json.loads(run_python(WITHOUT_POSIX, cwd=tmp_path))
    assert results["loaded"] == []
    for name in ("run", "run serial", "plan", "serve"):
        assert results[name][0] == 0, results[name]
    paths = json.loads(results["run"][1])["paths"]
    assert [p["method"] for p in paths] == ["linear"] and paths[0]["applied"] == paths[0]["setpoints"]
    assert json.loads(results["plan"][1])["moves"] == 114
    written = tmp_path / "plan.json"
    assert json.loads(written.read_text(encoding="utf-8")) == json.loads(results["plan"][1])
    assert "stopped after 50 ticks" in results["serve"][1]
    assert json.loads(results["run serial"][1])["paths"] == paths  # the same run on either link
    for name in ("serve on a pty", "slcan on a pty"):  # what needs a pty says so
        code, _, err = results[name]
        assert code == 1 and err.count("\n") == 1, results[name]
        assert err.startswith("error: a pseudo-terminal (pty) needs a POSIX system"), err
    if os.name == "posix":  # without fchmod the mode is mkstemp's 0600; with it, open()'s
        umask = os.umask(0)
        os.umask(umask)
        assert written.stat().st_mode & 0o777 == 0o600


# --- without the atlas extra -----------------------------------------------------------------------

WITHOUT_ATLAS = """
    import contextlib, io, json, sys
    for name in ("dask", "distributed"):  # what `pip install .` without [atlas] lacks
        sys.modules[name] = None
    from host.cli import main

    results = {}
    for name, argv in (
        ("plan", ["plan", "--start", "0,0", "--goal", "90,0", "--step", "5", "--json"]),
        ("run", ["run", "--start", "0,0", "--goal", "10,0", "--method", "linear", "--json"]),
        ("atlas", ["atlas", "--moves", "2"]),
        ("atlas report", ["atlas", "report", "nowhere"]),
    ):
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(argv)
        results[name] = (code, out.getvalue(), err.getvalue())
    results["loaded"] = sorted(n for n in ("dask", "distributed") if sys.modules.get(n))
    print(json.dumps(results))
"""


def test_plan_and_run_need_no_atlas_extra_and_atlas_names_it(tmp_path: Path) -> None:
    results = json.loads(run_python(WITHOUT_ATLAS, cwd=tmp_path))
    assert results["loaded"] == []
    for name in ("plan", "run"):
        assert results[name][0] == 0 and json.loads(results[name][1]), results[name]
    for name in ("atlas", "atlas report"):
        code, out, err = results[name]
        assert code == 1 and out == "" and err.count("\n") == 1, results[name]
        assert err == "error: the atlas needs dask, distributed, not installed: pip install 'armsim[atlas]'\n"


def test_json_files_get_the_mode_open_would_give(tmp_path: Path) -> None:
    from host.files import write_json_file

    write_json_file(tmp_path / "x.json", {"a": 1})
    assert json.loads((tmp_path / "x.json").read_text(encoding="utf-8")) == {"a": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.json"]  # no temporary left behind
    if os.name == "posix":
        umask = os.umask(0)
        os.umask(umask)
        assert (tmp_path / "x.json").stat().st_mode & 0o777 == 0o666 & ~umask


# --- --version, py.typed, what is installed ----------------------------------------------------------


@pytest.mark.parametrize(("main", "prog"), [(host_main, "armhost"), (device_main, "armsim-device")])
def test_version_comes_from_the_package_metadata(main, prog: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exited:
        main(["--version"])
    assert exited.value.code == 0
    assert capsys.readouterr().out == f"{prog} {importlib.metadata.version('armsim')}\n"


def test_every_package_is_marked_typed() -> None:
    for package in PACKAGES:
        spec = importlib.util.find_spec(package)
        assert spec is not None and spec.origin is not None
        assert (Path(spec.origin).parent / "py.typed").is_file(), package


def installed_files() -> list[str] | None:
    """The files of the installed distribution, or None when the packages are imported from the
    source tree (an editable install, or none)."""
    import host

    if Path(host.__file__).resolve().parent.parent == ROOT:
        return None
    return [str(f) for f in importlib.metadata.distribution("armsim").files or []]


def test_an_installed_copy_has_its_markers_and_data_and_no_c_sources() -> None:
    files = installed_files()
    if files is None:
        pytest.skip("imported from the source tree: the CI's second environment checks an installed copy")
    for package in PACKAGES:
        assert f"{package}/py.typed" in files, package
    for data in ("protocol/data/paper_arm.toml", "protocol/data/armsim.dbc"):
        assert data in files
    assert not [f for f in files if f.endswith(".c")]
    stems = {f.rsplit("/", 1)[-1].split(".", 1)[0] for f in files if f.endswith((".so", ".pyd"))}
    assert stems <= {"_gridsearch", "_hardware"}, stems
