"""Two hosts on one controller at once, across processes (issue 16, defect 3).

Six pairs of ``armhost run … --serial /dev/pts/N --json`` on one served controller once gave eleven
errors that blamed the port or the arm, and one run that exited 0 with a 0.9 s window and an energy
24.8% off its prediction: the two hosts read each other's bytes. Now a host opens its port for itself
alone (the serial port, or the SLCAN adapter's pty), and the controller refuses a second session
while one holds it. Every run of every pair either reports what a solo run reports or fails with one
``error:`` line that says another host has the controller.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from served import Served

PAIRS = 5  # per link: 10 pairs in all (issue 16 measured 20; the rule holds for each run alike)
MOVE = ["-m", "host", "run", "--start", "0,0", "--goal", "20,0", "--method", "linear", "--json"]
LINKS = {
    "serial": (("--serial", "pty"), ("--serial",)),
    "slcan": (("-i", "slcan", "-c", "pty"), ("-i", "slcan", "-c")),
}


def host(where: tuple[str, ...], port: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, *MOVE, *where, port], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def outcome(proc: subprocess.Popen[str]) -> tuple[int, str, str]:
    out, err = proc.communicate(timeout=60)
    return proc.returncode, out, err


@pytest.mark.parametrize("link", LINKS)
def test_two_hosts_at_once_never_give_a_wrong_result(link: str) -> None:
    serve, where = LINKS[link]
    served = Served(*serve)
    try:
        served.wait_for("DISABLED")
        code, out, err = outcome(host(where, served.port))
        assert code == 0, err
        (solo,) = json.loads(out)["paths"]
        results = []
        for _ in range(PAIRS):
            pair = [host(where, served.port), host(where, served.port)]
            results += [outcome(p) for p in pair]
        for code, out, err in results:
            lines = err.strip().splitlines()
            if code == 0:
                (path,) = json.loads(out)["paths"]
                assert path["window_s"] == solo["window_s"], path
                allowed = 2 * (0.0005 * solo["energy_j"] + 0.001 * 7.5 * solo["window_s"])
                assert abs(path["energy_j"] - solo["energy_j"]) <= allowed, (path, solo)
                assert path["applied"] == path["setpoints"] and path["tracking_ok"]
            else:
                assert "Traceback" not in err and lines and lines[-1].startswith("error: "), err
                assert sum(line.startswith("error: ") for line in lines) == 1, err
                assert "one host per controller" in lines[-1] or "another" in lines[-1], lines[-1]
        assert any(code != 0 for code, _, _ in results), "some pair overlapped"
        assert any(code == 0 for code, _, _ in results), "and a run of it was compared with the solo run"
    finally:
        served.stop()
