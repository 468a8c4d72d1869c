"""``armhost atlas``: a small atlas on a local Dask cluster, killed with SIGKILL and resumed, run on a
real scheduler and two workers in separate processes (one killed mid-run), and its bad inputs."""

from __future__ import annotations

import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from host.atlas.engine import Job, Settings, batches, run_atlas, run_batch
from host.atlas.moves import Move, goal_grid, read_moves_file, sample_moves
from host.atlas.store import MANIFEST, Store, read_table
from host.cli import main
from host.errors import AtlasError
from host.grid import Grid
from protocol.robot import Robot, robot_text

# five sampled moves, three motions each (the optimum, the paper's path and linear): a few seconds
ATLAS = ["atlas", "--moves", "5", "--seed", "7", "--method", "optimal", "--method", "paper", "--batch", "1"]
ARMHOST = [sys.executable, "-m", "host"]
KILL_SEED = 16  # of the moment the SIGKILL test kills the run: drawn, but the same every run


def armhost(*argv: str, **kw: Any) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*ARMHOST, *argv], capture_output=True, text=True, timeout=120, **kw)


def rows(directory: Path) -> list[dict[str, Any]]:
    return read_table(directory).to_pylist()  # type: ignore[no-any-return]


def measured(table: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows but their ``code_version``: ``git describe`` of the source tree, which moves when a
    commit lands between the reference run and a later one (the tree is shared while tests run)."""
    return [{k: v for k, v in r.items() if k != "code_version"} for r in table]


def wait_for(predicate: Any, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def batch_files(directory: Path) -> list[Path]:
    return sorted(directory.glob("batch-*.parquet"))


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[dict[str, Any]]]:
    """The uninterrupted run, on the default local cluster (two worker processes)."""
    out = tmp_path_factory.mktemp("atlas") / "ref"
    done = armhost(*ATLAS, "--out", str(out), "--json")
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["ran_moves"] == 5
    return out, rows(out)


def test_local_atlas_stores_every_move_and_method_once(reference: tuple[Path, list[dict[str, Any]]]) -> None:
    out, table = reference
    slowed = [r for r in table if r["method"] == "linear-slowed"]
    table = [r for r in table if r["method"] != "linear-slowed"]
    assert sorted((r["move_id"], r["method"]) for r in table) == [
        (m, method) for m in range(5) for method in ("linear", "optimal", "paper")
    ]
    # the straight line slowed to the deadline: a row of its own on every move whose deadline (the
    # slowest grid path's) is later than the straight line's, arriving at it within a sample
    assert slowed and len({r["move_id"] for r in slowed}) == len(slowed)
    for r in slowed:
        assert (
            r["status"] == "ok" and r["deadline_s"] - 1e-3 - 1e-9 <= r["duration_s"] <= r["deadline_s"] + 1e-9
        )
    by = {(r["move_id"], r["method"]): r for r in table + slowed}
    for m in range(5):
        lin, best = by[(m, "linear")], by[(m, "optimal")]
        slow = by.get((m, "linear-slowed"))
        if slow is None:
            assert lin["duration_s"] >= lin["deadline_s"] - 1e-3 and best["slowed_saving_pct"] is None
            continue
        assert best["slowed_saving_pct"] == pytest.approx(100 * (1 - best["energy_j"] / slow["energy_j"]))
        cheaper = min(lin["energy_j"], slow["energy_j"])
        assert best["line_saving_pct"] == pytest.approx(100 * (1 - best["energy_j"] / cheaper))
    manifest = json.loads((out / MANIFEST).read_text())
    assert len(batch_files(out)) == 5  # --batch 1: one file per move
    for r in table:
        assert r["status"] == "ok" and not r["infeasible"] and r["reason"] is None
        assert r["robot_digest"] == manifest["robot_digest"] and r["code_version"]
        assert r["window_s"] >= r["deadline_s"] >= r["duration_s"] - 1e-9  # the default: slowest
        assert r["applied"] == r["setpoints"] > 0 and isinstance(r["tracking_ok"], bool)
        assert 0 < r["copper_loss_j"] < r["energy_j"]
        assert abs(r["predicted_energy_j"] / r["energy_j"] - 1) < 0.05
        # no saving for the baseline, nor from a path the arm did not follow within its bound
        assert (r["saving_pct"] is None) == (r["method"] == "linear" or not r["tracking_ok"])
    by = {(r["move_id"], r["method"]): r for r in table}
    for m in range(5):  # one window per move: every method compared over the same one
        assert len({by[(m, x)]["window_s"] for x in ("linear", "optimal", "paper")}) == 1
        lin, paper = by[(m, "linear")], by[(m, "paper")]
        assert paper["saving_pct"] == pytest.approx(100 * (1 - paper["energy_j"] / lin["energy_j"]))
    # pyarrow alone reads the directory back (the manifest is skipped)
    import pyarrow.parquet as pq

    assert pq.read_table(out).num_rows == len(table) + len(slowed)


def test_rows_do_not_depend_on_the_batch_or_the_process(
    reference: tuple[Path, list[dict[str, Any]]], robot: Robot
) -> None:
    """A move's rows, run here alone and after another move, equal the workers' bit for bit."""
    out, table = reference
    manifest = json.loads((out / MANIFEST).read_text())
    settings = Settings(**{**manifest["settings"], "methods": tuple(manifest["settings"]["methods"])})
    job = Job.of(robot_text(None), settings, table[0]["code_version"])
    assert job.robot_digest == manifest["robot_digest"]
    moves = [Move.from_json(k, m) for k, m in enumerate(manifest["moves"])]
    alone = run_batch(job, [moves[3]])
    after = [r for r in run_batch(job, [moves[1], moves[3]]) if r["move_id"] == 3]
    stored = sorted((r for r in table if r["move_id"] == 3), key=lambda r: r["method"])
    for got in (alone, after):
        got = sorted(got, key=lambda r: r["method"])
        assert [{k: r.get(k) for k in stored[0]} for r in got] == stored


def test_report_prints_the_distribution_and_draws_the_figures(
    reference: tuple[Path, list[dict[str, Any]]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out, table = reference
    assert main(["atlas", "report", str(out), "--json", "--figures", str(tmp_path / "fig")]) == 0
    doc = json.loads(capsys.readouterr().out)
    paper = next(m for m in doc["methods"] if m["method"] == "paper")
    savings = sorted(r["saving_pct"] for r in table if r["method"] == "paper")
    q = paper["saving_pct"]
    assert q["min"] == savings[0] and q["max"] == savings[-1] and q["median"] == savings[2]
    assert q["min"] <= q["q1"] <= q["median"] <= q["q3"] <= q["max"]
    assert paper["loses_share"] == sum(s < 0 for s in savings) / 5
    assert paper["worst"][0]["saving_pct"] == savings[0]
    assert paper["over_optimal_pct"]["min"] >= -1.0  # the model's optimum: the rig agrees within ~1%
    for name in doc["figures"]:
        assert Path(name).stat().st_size > 10_000
    assert main(["atlas", "report", str(out)]) == 0
    text = capsys.readouterr().out
    assert "atlas of 5 of 5 moves" in text and "worst for paper" in text


def test_sigkill_at_a_random_moment_then_resume_gives_the_same_table(
    reference: tuple[Path, list[dict[str, Any]]], tmp_path: Path
) -> None:
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [*ARMHOST, "-q", *ATLAS, "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        start_new_session=True,  # its cluster's processes too: checked gone below
    )
    try:
        wait_for(lambda: len(batch_files(out)) >= 1 or proc.poll() is not None, 90, "the first batch")
        assert proc.poll() is None, proc.communicate()[1]
        delay = random.Random(KILL_SEED).uniform(0.0, 1.0)  # the same moment after the first batch, every run
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        assert proc.wait(10) == -signal.SIGKILL, f"finished before the kill ({delay:.2f} s after a batch)"
    finally:
        proc.kill()
        proc.wait()
    # the local cluster's worker processes notice their parent is gone and leave
    wait_for(lambda: not _group_alive(proc.pid), 30, "the killed run's worker processes to exit")
    stored = len(batch_files(out))
    assert 1 <= stored < 5, f"{stored} batches stored when killed {delay:.2f} s after the first"
    resumed = armhost(*ATLAS, "--out", str(out), "--resume", "--json")
    assert resumed.returncode == 0, resumed.stderr
    assert json.loads(resumed.stdout)["ran_moves"] == 5 - stored
    assert measured(rows(out)) == measured(reference[1])


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def test_scheduler_and_two_workers_lose_no_move_when_one_is_killed(
    reference: tuple[Path, list[dict[str, Any]]], tmp_path: Path
) -> None:
    """A worker is killed while it holds a batch (the scheduler says so, not a guess from the files):
    the scheduler runs that batch again on the other worker, and every move is stored once."""
    from distributed import Client

    dask = Path(sys.executable).with_name("dask")
    address_file = tmp_path / "scheduler.json"
    common = ["--no-dashboard", "--host", "127.0.0.1"]
    procs: list[subprocess.Popen[bytes]] = []

    def start(*argv: str) -> subprocess.Popen[bytes]:
        p = subprocess.Popen([str(dask), *argv], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        procs.append(p)
        return p

    out = tmp_path / "cluster"
    try:
        start("scheduler", "--port", "0", "--scheduler-file", str(address_file), *common)
        wait_for(address_file.exists, 60, "the scheduler's address file")
        wait_for(lambda: "address" in address_file.read_text(), 10, "the address")
        address = json.loads(address_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        names = ("victim", "survivor")
        worker = ["worker", "--scheduler-file", str(address_file), "--nthreads", "1", "--no-nanny", *common]
        workers = [start(*worker, "--name", name) for name in names]
        with Client(address, timeout=30) as watch:  # type: ignore[no-untyped-call]
            watch.wait_for_workers(2, timeout=60)  # type: ignore[no-untyped-call]
            info = watch.scheduler_info()  # type: ignore[no-untyped-call]
            victim, survivor = ({w["name"]: a for a, w in info["workers"].items()}[n] for n in names)
            run = subprocess.Popen(
                [*ARMHOST, *ATLAS, "--out", str(out), "--scheduler", address, "--json"],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            held: list[str] = []

            def holds_a_batch() -> bool:
                held[:] = watch.processing([victim]).get(victim, [])  # type: ignore[no-untyped-call]
                return bool(held) or run.poll() is not None

            # a batch the worker holds is not delivered yet, so the atlas is still running
            wait_for(holds_a_batch, 90, "the first worker to hold a batch")
            assert held, f"the atlas ended before the worker held a batch: {run.communicate()[1]}"
            workers[0].send_signal(signal.SIGKILL)
            assert workers[0].wait(10) == -signal.SIGKILL
            stdout, stderr = run.communicate(timeout=120)
            assert run.returncode == 0, stderr
            assert json.loads(stdout)["ran_moves"] == 5
            # what the scheduler did with the batches the killed worker held: sent again, to the other
            stories = {key: watch.story(key) for key in held}  # type: ignore[no-untyped-call]
        rerun = [
            key
            for key, story in stories.items()
            if sum(s[0] == "scheduler" and s[3] == "processing" for s in story) >= 2
            and any(s[0] == survivor and s[2] == "executing" and s[3] == "memory" for s in story)
        ]
        assert rerun, f"no batch the killed worker held was run again (it finished first?): {stories}"
    finally:
        for p in procs:
            p.kill()
            p.wait()
    table = rows(out)
    assert sorted((r["move_id"], r["method"]) for r in table) == sorted(
        (r["move_id"], r["method"]) for r in reference[1]
    )  # each move and method once
    assert measured(table) == measured(reference[1])


def _listening_ports() -> set[int]:
    """The TCP ports this process and its children listen on."""
    import psutil

    me = psutil.Process()
    return {
        c.laddr.port
        for p in (me, *me.children(recursive=True))
        for c in p.net_connections("tcp")
        if c.status == psutil.CONN_LISTEN
    }


def test_no_http_port_is_opened_without_the_dashboard() -> None:
    """Without the dashboard the local cluster listens for Dask's own connections only (the
    scheduler's, each nanny's and each worker's): no HTTP server, neither the scheduler's on
    127.0.0.1:8787 nor a worker's on a port of its choosing."""
    from distributed import default_client

    settings = Settings(("linear",), None, 20.0, 100, "slowest", "can")
    job = Job.of(robot_text(None), settings, "test")
    seen: dict[str, Any] = {}

    def started(where: str) -> None:
        info = default_client().scheduler_info()  # type: ignore[no-untyped-call]
        comms = {where, *info["workers"], *(w["nanny"] for w in info["workers"].values())}
        seen["comms"] = {int(a.rsplit(":", 1)[1]) for a in comms}
        seen["listening"] = _listening_ports()

    run_atlas(job, [[Move(0, ("10", "0"), ("11", "0"))]], lambda rs: None, workers=1, started=started)
    assert len(seen["comms"]) == 3 and seen["comms"] <= seen["listening"]  # the probe sees the cluster
    assert seen["listening"] - seen["comms"] == set(), "ports that are not Dask's comms (HTTP servers)"


def test_a_taken_dashboard_port_is_one_warning_line(tmp_path: Path) -> None:
    """``--dashboard`` while 127.0.0.1:8787 is taken: Dask serves it on another port, and says so
    in one line of ours, not in its raw ``UserWarning``."""
    import socket

    moves = tmp_path / "moves.csv"
    moves.write_text("start_theta1,start_theta2,goal_theta1,goal_theta2\n10,0,11,0\n")
    argv = ["atlas", "--moves-file", str(moves), "--method", "linear", "--workers", "1", "--dashboard"]
    with socket.socket() as taken:
        try:
            taken.bind(("127.0.0.1", 8787))
            taken.listen()
        except OSError:  # someone has it already: as good
            pass
        done = armhost(*argv, "--out", str(tmp_path / "a"), "--json")
    assert done.returncode == 0, done.stderr
    assert "Warning" not in done.stderr and "Perhaps" not in done.stderr, done.stderr
    lines = done.stderr.splitlines()
    port = [line for line in lines if "8787" in line]
    assert len(port) == 1 and port[0].startswith("warning: "), lines
    assert all(line.startswith(("warning: ", "note: ")) for line in lines), lines


def test_the_longest_moves_run_first() -> None:
    """One worker takes the batches longest first (by the joints' travel), not in move order: a
    long move dealt last would keep one worker busy while the others idle."""
    settings = Settings(("linear",), None, 20.0, 100, "slowest", "can")
    job = Job.of(robot_text(None), settings, "test")
    travel = {0: ("11", "0"), 1: ("30", "0"), 2: ("10", "5"), 3: ("10", "-40"), 4: ("12", "0")}
    moves = [Move(k, ("10", "0"), goal) for k, goal in travel.items()]
    assert [m.span_deg for m in moves] == [1, 20, 5, 40, 2]
    order: list[list[int]] = []
    run_atlas(job, batches(moves, 2), lambda rs: order.append(sorted({r["move_id"] for r in rs})), workers=1)
    assert order == [[2, 3], [0, 1], [4]]  # travel 45°, 21°, 2°


def test_a_write_a_kill_cut_short_is_cleared_on_the_next_open(tmp_path: Path) -> None:
    """A SIGKILL mid-write leaves the writer's hidden temporary (``.NAME.*.partial``) beside the
    batches: the store's next open removes it, and the dataset never reads it."""
    import tempfile

    out = tmp_path / "atlas"
    manifest = {"robot_digest": "sha256:x", "settings": {}, "moves": []}
    Store(out, manifest, resume=False).append([{"move_id": 0, "method": "linear", "status": "ok"}])
    fd, _ = tempfile.mkstemp(prefix=".batch-0000001-1.parquet.", suffix=".partial", dir=out)
    os.write(fd, b"PAR1 half a file")
    os.close(fd)
    assert [r["move_id"] for r in read_table(out).to_pylist()] == [0]  # skipped by the reader
    Store(out, manifest, resume=True)
    assert sorted(p.name for p in out.iterdir()) == [MANIFEST, "batch-0000000-1.parquet"]


def test_a_copied_or_stray_batch_file_is_an_error_naming_the_files(
    reference: tuple[Path, list[dict[str, Any]]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A plain read of the directory (``pyarrow.parquet.read_table(DIR)``) reads every Parquet file
    in it: a copied batch would count its moves twice. The store's reader, the report and
    ``--resume`` refuse such a directory, naming the files, rather than count or skip them."""
    import pyarrow.parquet as pq

    out = tmp_path / "copy"
    shutil.copytree(reference[0], out)
    first = batch_files(out)[0]
    shutil.copy(first, out / "copy.parquet")
    rows_of_0 = sum(1 for r in reference[1] if r["move_id"] == 0)
    assert pq.read_table(out).num_rows == len(reference[1]) + rows_of_0  # the plain read counts move 0 twice
    with pytest.raises(AtlasError, match=r"copy\.parquet"):
        read_table(out)
    code, line = _error(capsys, "atlas", "report", str(out))
    assert code == 1 and "copy.parquet" in line and first.name in line, line
    code, line = _error(capsys, *ATLAS, "--out", str(out), "--resume")
    assert code == 1 and "copy.parquet" in line and first.name in line, line
    (out / "copy.parquet").unlink()
    for stray, why in (
        (
            out / "batch-0000009-1.parquet",
            "named for 1 from move 9 but holds move 0",
        ),  # a batch's name, another's rows
        (out / f"{first.stem} (1).parquet", "not named as a batch file"),
        (out / "old" / first.name, "not named as a batch file"),  # a plain read recurses
    ):
        stray.parent.mkdir(exist_ok=True)
        shutil.copy(first, stray)
        with pytest.raises(AtlasError, match=re.escape(str(stray.relative_to(out)))) as caught:
            read_table(out)
        assert why in str(caught.value) and first.name in str(caught.value), caught.value
        stray.unlink()
    (out / "notes.txt").write_text("not Parquet")  # a plain read fails on it
    with pytest.raises(AtlasError, match=r"notes\.txt"):
        read_table(out)
    (out / "notes.txt").unlink()
    (out / "_notes.txt").write_text("skipped by a plain read, and by the store")
    assert rows(out) == reference[1]


def test_report_of_a_missing_directory_says_so(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, line = _error(capsys, "atlas", "report", str(tmp_path / "none"))
    assert code == 1 and "does not exist" in line and "not an atlas" not in line, line
    (tmp_path / "file").write_text("x")
    code, line = _error(capsys, "atlas", "report", str(tmp_path / "file"))
    assert code == 1 and "is not a directory" in line, line


def test_goal_grid_and_sampled_moves(robot: Robot, grid_1deg: Grid) -> None:
    grid = goal_grid(grid_1deg, ("0", "0"), "90")
    assert len(grid) == 3 * 5 - 1 and all(m.start == ("0", "0") and m.goal != m.start for m in grid)
    assert [m.id for m in grid] == list(range(14))
    a, b = sample_moves(grid_1deg, 50, 3), sample_moves(grid_1deg, 50, 3)
    assert a == b != sample_moves(grid_1deg, 50, 4)
    for m in a:
        grid_1deg.index_of(m.start, "start")  # on the grid, inside the limits
        assert m.start != m.goal
    fine = sample_moves(Grid.for_robot(robot, "0.5"), 20, 1)
    assert any("." in x for m in fine for x in (*m.start, *m.goal))  # exact half degrees as text


def test_moves_files(tmp_path: Path) -> None:
    csv = tmp_path / "moves.csv"
    csv.write_text(
        "# two moves\nstart_theta1,start_theta2,goal_theta1,goal_theta2,note\n0,0,90,0,a\n\n45,-90,10,30,b\n"
    )
    assert [(m.start, m.goal) for m in read_moves_file(str(csv))] == [
        (("0", "0"), ("90", "0")),
        (("45", "-90"), ("10", "30")),
    ]
    js = tmp_path / "moves.json"
    js.write_text(json.dumps([{"start": [0, 0], "goal": [90.5, "-10"]}]))
    assert [(m.start, m.goal) for m in read_moves_file(str(js))] == [(("0", "0"), ("90.5", "-10"))]
    for text, message in (
        ("start_theta1,start_theta2,goal_theta1\n0,0,90\n", "missing goal_theta2"),
        ("start_theta1,start_theta2,goal_theta1,goal_theta2\n0,0,ninety,0\n", ":2: goal_theta1: 'ninety'"),
        ("start_theta1,start_theta2,goal_theta1,goal_theta2\n0,0,90\n", ":2: 3 fields"),
        ("start_theta1,start_theta2,goal_theta1,goal_theta2\n", "holds no moves"),
        ('[{"start": [0, 0]}]', "move 0: expected"),
        ('[{"start": [0, 0], "goal": [1, "inf"]}]', "not a finite angle"),
        ("[1, 2", "not valid JSON"),
    ):
        bad = tmp_path / "bad.txt"
        bad.write_text(text)
        with pytest.raises(AtlasError, match=message.replace("(", r"\(").replace("[", r"\[")):
            read_moves_file(str(bad))


def _error(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str]:
    try:
        code = main(list(argv))
    except SystemExit as exc:  # argparse's usage errors
        code = int(exc.code or 0)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    return code, err[0]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--moves", "0"], "--moves: must be 1.."),
        (["--moves", "-3"], "--moves: must be 1.."),
        (["--moves-file", "/nonexistent/moves.csv"], "--moves-file: cannot read /nonexistent/moves.csv"),
        (["--goals-from", "0,0", "--goal-step", "0.7"], "not a multiple"),
        (["--goals-from", "200,0"], "--goals-from: θ1 = 200° is outside the grid"),
        ([], "which moves?"),
        (["--moves", "3", "--batch", "0"], "--batch: must be at least 1"),
        (["--moves", "3", "--workers", "0"], "--workers: must be 1..1024"),
        (["--moves", "3", "--acceleration-limit", "0.1"], "--acceleration-limit"),
    ],
)
def test_bad_input_is_one_error_line(
    argv: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, line = _error(capsys, "atlas", *argv, "--out", str(tmp_path / "a"))
    assert code == 1 and message in line
    assert not (tmp_path / "a").exists()  # refused before anything was written


def test_bad_options_and_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _error(capsys, "atlas", "--moves", "three", "--out", str(tmp_path))[0] == 2  # argparse's
    assert _error(capsys, "atlas", "--moves", "3", "--deadline", "soon", "--out", str(tmp_path))[0] == 2
    code, line = _error(capsys, "atlas", "--moves", "3")
    assert code == 1 and "--out DIR is needed" in line
    moves = tmp_path / "m.csv"
    moves.write_text("start_theta1,start_theta2,goal_theta1,goal_theta2\n0,0,90,0\n0,0,0,0\n")
    code, line = _error(capsys, "atlas", "--moves-file", str(moves), "--out", str(tmp_path / "x"))
    assert code == 1 and "--moves-file: move 1: the start and the goal are the same pose" in line
    moves.write_text("start_theta1,start_theta2,goal_theta1,goal_theta2\n0,0,90.5,0\n")
    code, line = _error(capsys, "atlas", "--moves-file", str(moves), "--out", str(tmp_path / "x"))
    assert code == 1 and "move 0 goal: θ1 = 90.5° is not on the 1° grid" in line
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "other.txt").write_text("x")
    code, line = _error(capsys, "atlas", "--moves", "2", "--out", str(tmp_path / "full"))
    assert code == 1 and "is not empty and holds no atlas" in line
    code, line = _error(capsys, "atlas", "report", str(tmp_path / "full"))
    assert code == 1 and "is not an atlas" in line


def test_resume_with_other_settings_is_refused(
    reference: tuple[Path, list[dict[str, Any]]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "copy"
    shutil.copytree(reference[0], out)
    base = [a for a in ATLAS if a != "--batch" and a != "1"]
    for change, named in (
        (["--seed", "8"], "other moves"),
        (["--acceleration-limit", "25"], "acceleration_limit 20.0 → 25.0"),
        (["--method", "exact"], "methods"),
        (["--deadline", "linear"], "deadline 'slowest' → 'linear'"),
    ):
        argv = [*base, *change] if change[0] != "--seed" else [*base[:4], "8", *base[5:]]
        code, line = _error(capsys, *argv, "--out", str(out), "--resume")
        assert code == 1 and "--resume:" in line and named in line, line
    code, line = _error(capsys, *ATLAS, "--out", str(out))
    assert code == 1 and "already holds an atlas; --resume continues it" in line
    # the same settings: nothing left to run, and the table is untouched
    assert main([*ATLAS, "--out", str(out), "--resume", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["ran_moves"] == 0
    assert rows(out) == reference[1]
