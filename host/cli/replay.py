"""``armhost replay``: read a recording back and print the run's summary, recomputed from it."""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess

from host.errors import HostError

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
    from host.recording import read_report  # rerun-sdk: imported only here
    from host.report import paths_table, summary_json

    report, settings = read_report(args.file)
    if args.json:
        print(json.dumps({**summary_json(report), "settings": settings, "file": args.file}))
    else:
        print(f"{args.file}: " + ", ".join(f"{k} {v}" for k, v in settings.items()))
        print("\n".join(paths_table(report)))
    if args.viewer:
        viewer = shutil.which("rerun")
        if viewer is None:
            raise HostError("--viewer: the 'rerun' viewer is not on PATH (it comes with rerun-sdk)")
        # the viewer also serves gRPC; keep it on loopback (its default is every interface)
        subprocess.Popen([viewer, "--bind", "127.0.0.1", args.file])
    return 0
