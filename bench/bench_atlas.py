"""Atlas engine benchmark: moves per second on the Dask engine with 1 and 2 workers, and the engine
against a bare ``concurrent.futures.ProcessPoolExecutor`` running the same batches, side by side in
one run; from these, the cluster size and time of a 100,000-move atlas.

    python bench/bench_atlas.py [--moves N] [--batch N] [--json]

Every run does the same work: the same sampled moves (seed 1, the default methods, the default
deadline), cut into the same batches and dealt in the same order (the engine's, longest first:
:func:`host.atlas.engine.longest_first`), each batch one task of :func:`host.atlas.engine.run_batch`. The
engine's runs are :func:`host.atlas.engine.run_atlas` itself, storing every batch into a Parquet
store as ``armhost atlas`` does; the pool's only collects the rows. Both are timed from the moment
every worker has built its rig (the cluster's and the pool's start-up are reported apart), and both
must produce the same rows. Also measured: the engine's cost per task with no work in it (scheduling
and the round trip, and the store's write of one batch), as a share of one batch's work; and the
bare pool with one worker too, so that the engine's scaling stands beside the machine's own for the
same work. Batches of one move by default: 24 moves in tasks of ``armhost atlas``'s 4 are six tasks,
too few for two workers to finish together (the per-task cost is measured apart, and is what the
batch size of an atlas is chosen by).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import multiprocessing
import os
import platform
import statistics
import sys
import tempfile
import time
from typing import Any

from host.atlas.engine import (
    DEFAULT_BATCH,
    DEFAULT_METHODS,
    Job,
    Settings,
    batches,
    code_version,
    longest_first,
    run_atlas,
    run_batch,
    warm,
)
from host.atlas.moves import sample_moves
from host.atlas.store import Store
from host.grid import Grid
from protocol.robot import load_robot, robot_text

ATLAS_MOVES = 100_000


def _job() -> Job:
    settings = Settings(tuple(DEFAULT_METHODS), None, 20.0, 100, "slowest", "can")
    return Job.of(robot_text(None), settings, code_version())


def _sorted(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return sorted(rows, key=lambda r: (r["move_id"], r["method"]))


def engine(job: Job, work: list[list[Any]], workers: int) -> dict[str, Any]:
    """``run_atlas`` on a local cluster of ``workers``, timed from the rigs being built."""
    began = time.perf_counter()
    marks: dict[str, float] = {}
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="bench-atlas-") as tmp:
        store = Store(tmp + "/atlas", {"robot_digest": job.robot_digest, "moves": []}, resume=False)

        def keep(batch: list[dict[str, Any]]) -> None:
            store.append(batch)
            rows.extend(batch)

        def started(_: str) -> None:
            marks["ready"] = time.perf_counter()

        def progress(done: int, total: int) -> None:
            if done == total:
                marks["done"] = time.perf_counter()

        run_atlas(job, work, keep, workers=workers, progress=progress, started=started)
    ended = time.perf_counter()
    moves = sum(len(b) for b in work)
    work_s = marks["done"] - marks["ready"]
    return {
        "workers": workers,
        "startup_s": marks["ready"] - began,
        "work_s": work_s,
        "shutdown_s": ended - marks["done"],
        "moves_per_s": moves / work_s,
        "rows": _sorted(rows),
    }


def pool(job: Job, work: list[list[Any]], workers: int) -> dict[str, Any]:
    """The same batches on a bare process pool (spawned, as the cluster's workers are)."""
    began = time.perf_counter()
    context = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(
        workers, mp_context=context, initializer=warm, initargs=(job,)
    ) as ex:
        list(ex.map(time.sleep, [0.5] * workers))  # every worker started and its rig built
        ready = time.perf_counter()
        rows: list[dict[str, Any]] = []
        # in the engine's order: the same work, dealt the same way
        submitted = [ex.submit(run_batch, job, b) for b in longest_first(work)]
        for future in concurrent.futures.as_completed(submitted):
            rows.extend(future.result())
        done = time.perf_counter()
    moves = sum(len(b) for b in work)
    return {
        "workers": workers,
        "startup_s": ready - began,
        "work_s": done - ready,
        "moves_per_s": moves / (done - ready),
        "rows": _sorted(rows),
    }


def task_overhead(job: Job, batch: list[Any], tasks: int) -> dict[str, float]:
    """The engine's cost of one task with no work (scheduling, the round trip) and of storing one
    batch of rows, in milliseconds."""
    from distributed import Client, LocalCluster

    rows = run_batch(job, batch)
    with (
        LocalCluster(
            n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
        ) as cluster,
        Client(cluster) as client,
    ):
        client.submit(len, [0], pure=False).result()
        began = time.perf_counter()
        for _ in range(tasks):  # one after the other: the latency a task adds, not the throughput
            client.submit(len, rows, pure=False).result()
        round_trip = (time.perf_counter() - began) / tasks
    writes = []
    with tempfile.TemporaryDirectory(prefix="bench-atlas-") as tmp:
        store = Store(tmp + "/atlas", {"robot_digest": job.robot_digest, "moves": []}, resume=False)
        for k in range(20):
            began = time.perf_counter()
            store.append([{**r, "move_id": r["move_id"] + 1000 * k} for r in rows])
            writes.append(time.perf_counter() - began)
    return {"round_trip_ms": 1e3 * round_trip, "store_write_ms": 1e3 * statistics.median(writes)}


def main() -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--moves", type=int, default=24, help="moves per run (default: 24)")
    parser.add_argument("--batch", type=int, default=1, help="moves per task (default: 1)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    robot = load_robot()
    job = _job()
    moves = sample_moves(Grid.for_robot(robot), args.moves, 1)
    work = batches(moves, args.batch)
    one = engine(job, work, 1)
    two = engine(job, work, 2)
    bare = pool(job, work, 2)
    bare_one = pool(job, work, 1)  # the machine's own scaling for this work, the anchor of ours
    same = one["rows"] == two["rows"] == bare["rows"] == bare_one["rows"]
    per_task = task_overhead(job, moves[:DEFAULT_BATCH], 50)
    batch_s = DEFAULT_BATCH / (one["moves_per_s"])  # one worker's time for a default batch
    overhead_share = (per_task["round_trip_ms"] + per_task["store_write_ms"]) / 1e3 / batch_s
    scaling = two["moves_per_s"] / one["moves_per_s"]
    pool_scaling = bare["moves_per_s"] / bare_one["moves_per_s"]
    engine_overhead = two["work_s"] / bare["work_s"] - 1.0
    per_worker = two["moves_per_s"] / 2  # moves per second per worker (one core each)
    core_hours = ATLAS_MOVES / per_worker / 3600
    efficiency = scaling / 2  # carried to a larger cluster: an assumption, stated
    estimates = {n: core_hours / n / efficiency for n in (2, 16, 64, 256)}
    doc = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
        "moves": args.moves,
        "batch": args.batch,
        "methods": list(DEFAULT_METHODS),
        "engine_1_worker": {k: v for k, v in one.items() if k != "rows"},
        "engine_2_workers": {k: v for k, v in two.items() if k != "rows"},
        "pool_2_workers": {k: v for k, v in bare.items() if k != "rows"},
        "pool_1_worker": {k: v for k, v in bare_one.items() if k != "rows"},
        "pool_scaling_1_to_2": pool_scaling,
        "same_rows": same,
        "scaling_1_to_2": scaling,
        "engine_over_pool": engine_overhead,
        "task_overhead": {**per_task, "default_batch": DEFAULT_BATCH, "share_of_a_batch": overhead_share},
        "atlas_100k": {
            "core_hours": core_hours,
            "hours_on_n_workers": estimates,
            "efficiency_assumed": efficiency,
        },
    }
    if args.json:
        print(json.dumps(doc))
        return 0 if same else 1
    print(f"{doc['machine']}; {args.moves} moves × {len(DEFAULT_METHODS)} methods in batches of {args.batch}")
    runs = (
        ("engine, 1 worker", one),
        ("engine, 2 workers", two),
        ("process pool, 1 worker", bare_one),
        ("process pool, 2 workers", bare),
    )
    for name, r in runs:
        print(
            f"  {name:<26}{r['moves_per_s']:6.2f} moves/s  ({r['work_s']:.1f} s of work; "
            f"start-up {r['startup_s']:.1f} s)"
        )
    print(
        f"scaling 1 → 2 workers: {scaling:.2f}× (target ≥ 1.8×); "
        f"the bare pool's on the same batches: {pool_scaling:.2f}×"
    )
    print(f"engine against a bare process pool, 2 workers: {100 * engine_overhead:+.1f}% (target ≤ 10%)")
    print(
        f"per task: {per_task['round_trip_ms']:.1f} ms round trip + "
        f"{per_task['store_write_ms']:.1f} ms to store a "
        f"batch = {100 * overhead_share:.2f}% of a {DEFAULT_BATCH}-move batch ({batch_s:.1f} s) (target < 5%)"
    )
    print(f"rows identical in all four runs: {same}")
    print(
        f"a {ATLAS_MOVES:,}-move atlas: {core_hours:.0f} core-hours at {per_worker:.2f} moves/s per worker; "
        + ", ".join(f"{h:.1f} h on {n} workers" for n, h in estimates.items())
        + f" (assuming the measured {100 * efficiency:.0f}% parallel efficiency holds)"
    )
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
