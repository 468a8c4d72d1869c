"""``armhost replay``: read a recording back and print the run's summary, recomputed from it."""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess

from host.cli.run import paths_json, paths_table, saving_pct
from host.errors import HostError
from host.streaming import summarize

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    parser = sub.add_parser(
        "replay",
        help="recompute a run's summary from its Rerun recording",
        description=(
            "Read a recording written by 'armhost run --record' with the Rerun SDK's own reader and print "
            "the per-path summary recomputed from the recorded samples (the same figures run printed)."
        ),
    )
    parser.add_argument("file", metavar="FILE.rrd", help="a recording written by armhost run --record")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--viewer", action="store_true", help="also open the Rerun viewer on the file")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from host.recording import read_samples  # rerun-sdk: imported only here

    samples, meta = read_samples(args.file)
    summaries = [summarize(s) for s in samples]
    moves = [int(m) for m in meta["moves"]]
    costs = [float(c) for c in meta["grid_cost"]]
    if args.json:
        print(
            json.dumps(
                {
                    "paths": paths_json(summaries, moves, costs),
                    "saving_pct": saving_pct(summaries),
                    "copper_saving_pct": saving_pct(summaries, copper=True),
                    "settings": meta["settings"],
                    "file": args.file,
                }
            )
        )
    else:
        print(f"{args.file}: " + ", ".join(f"{k} {v}" for k, v in meta["settings"].items()))
        print("\n".join(paths_table(summaries, moves)))
    if args.viewer:
        viewer = shutil.which("rerun")
        if viewer is None:
            raise HostError("--viewer: the 'rerun' viewer is not on PATH (it comes with rerun-sdk)")
        # the viewer also serves gRPC; keep it on loopback (its default is every interface)
        subprocess.Popen([viewer, "--bind", "127.0.0.1", args.file])
    return 0
