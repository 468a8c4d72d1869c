"""Both programs' terminal conventions (protocol/cli/console.py, protocol/cli/launch.py): Ctrl-C at any moment
is one ``error: interrupted`` line and status 130, a closed stdout ends quietly, a terminal that cannot
encode θ gets ASCII, library log lines reach stderr with a prefix."""

from __future__ import annotations

import gc
import io
import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from protocol.cli.console import INTERRUPTED, PIPE_CLOSED, Console

HOST = [sys.executable, "-m", "host"]
SHORT_RUN = ["run", "--start", "0,0", "--goal", "30,0", "--method", "linear"]
# about 2 s here (three motions planned and streamed), well beyond the latest interrupt below
LONG_RUN = ["run", "--start", "0,0", "--goal", "90,0", "--compare", "paper", "--compare", "linear"]


def run_console(command: object) -> tuple[int, str]:
    err = io.StringIO()
    code = Console(stderr=err).run(command)  # type: ignore[arg-type]
    return code, err.getvalue()


def test_an_interrupt_is_one_line_and_130() -> None:
    def command() -> int:
        raise KeyboardInterrupt

    assert run_console(command) == (INTERRUPTED, "error: interrupted\n")


def test_an_interrupt_while_the_console_installs_itself(monkeypatch: pytest.MonkeyPatch) -> None:
    """A SIGINT 43 ms into ``armhost run`` once landed in Console's own set-up, after its handler was
    in place but before the command's ``try``: a traceback and status -2."""
    import protocol.cli.console as console_module

    real = console_module._tolerant

    def tolerant(stream: object) -> None:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.5)  # the handler runs here and raises
        real(stream)  # type: ignore[arg-type]

    monkeypatch.setattr(console_module, "_tolerant", tolerant)
    assert run_console(lambda: 0) == (INTERRUPTED, "error: interrupted\n")


def test_launch_imports_nothing_python_has_not_loaded() -> None:
    """Until launch() has put its handler in place an interrupt is Python's traceback; importing
    ``signal`` for it (its enums: enum, functools, collections) took ~10 ms of that window."""
    code = (
        "import sys; before = set(sys.modules); import protocol.cli.launch; "
        "print(sorted(set(sys.modules) - before))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded = "['__future__', 'protocol', 'protocol.cli', 'protocol.cli.launch']"
    assert done.stdout.strip() == loaded, done.stdout


def test_an_interrupt_a_library_swallowed_still_ends_the_program() -> None:
    """python-can's clean-up once swallowed the KeyboardInterrupt and the run exited 0: the signal is
    remembered, not only raised."""

    def command() -> int:
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1)  # the handler runs here and raises
        except KeyboardInterrupt:
            pass  # what a careless library does
        return 0

    assert run_console(command) == (INTERRUPTED, "error: interrupted\n")


def test_an_interrupt_inside_a_destructor_is_not_printed(capsys: pytest.CaptureFixture[str]) -> None:
    class Bus:
        def __del__(self) -> None:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1)

    def command() -> int:
        Bus()  # collected at once: the interrupt lands in __del__, which Python cannot raise from
        gc.collect()
        return 0

    assert run_console(command) == (INTERRUPTED, "error: interrupted\n")
    assert "Exception ignored" not in capsys.readouterr().err


def test_an_interrupt_turned_into_another_error_is_still_an_interrupt() -> None:
    """numpy's import turns a KeyboardInterrupt into an ImportError."""

    def command() -> int:
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1)
        except KeyboardInterrupt as exc:
            raise ImportError("PyCapsule_Import could not import module 'datetime'") from exc
        return 0

    assert run_console(command) == (INTERRUPTED, "error: interrupted\n")


def test_other_errors_are_not_hidden() -> None:
    def command() -> int:
        raise ZeroDivisionError("a bug")

    with pytest.raises(ZeroDivisionError):
        Console(stderr=io.StringIO()).run(command)


def test_log_lines_have_a_prefix_and_levels() -> None:
    err = io.StringIO()
    console = Console(stderr=err)

    def command() -> int:
        console.configure(verbose=0)
        logging.getLogger("host.x").info("not shown")
        logging.getLogger("host.x").warning("shown")
        console.configure(verbose=1)
        logging.getLogger("protocol.y").info("now shown")
        return 0

    assert console.run(command) == 0
    assert err.getvalue() == "warning: shown\nnote: now shown\n"


def interrupted(argv: list[str], *, delay_s: float = 0.0, after_line: str | None = None) -> tuple[str, str]:
    """Run ``armhost *argv``; SIGINT it ``delay_s`` after it starts, or as soon as it has printed a
    line containing ``after_line``. Returns its stdout and stderr, once it has exited with the status
    of an interrupt (not 0: a run that finished before the signal checked nothing)."""
    process = subprocess.Popen([*HOST, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert process.stdout is not None
    head = ""
    if after_line is None:
        time.sleep(delay_s)
    else:
        for line in process.stdout:
            head += line
            if after_line in line:
                break
    process.send_signal(signal.SIGINT)
    out, err = process.communicate(timeout=60)
    assert process.returncode != 0, f"it finished before the signal: lengthen the run\n{err}"
    assert process.returncode == INTERRUPTED, err
    return head + out, err


def assert_interrupted_cleanly(err: str, target: Path) -> None:
    """One line, no traceback, and no recording left at ``target`` unless it is complete."""
    assert err.endswith("error: interrupted\n") and "Traceback" not in err, err
    assert [line for line in err.splitlines() if line.startswith("error:")] == ["error: interrupted"]
    assert (
        not target.exists()
        or subprocess.run([*HOST, "replay", str(target)], capture_output=True).returncode == 0
    )
    assert not [p for p in target.parent.iterdir() if p.name.endswith(".partial")]  # no temporary file left


@pytest.mark.parametrize("delay_s", [0.25, 0.4, 0.7, 1.0])
def test_ctrl_c_from_start_up_to_the_end_of_a_run(tmp_path: Path, delay_s: float) -> None:
    """While Python imports the program (the first few hundred ms), while it plans and streams: one
    line, 130, and no recording left at the path unless it is complete. (A signal in the
    interpreter's own first milliseconds, before any code of ours runs, is Python's to handle.) The
    run is long enough for every delay to interrupt it; one that finished first fails the test."""
    target = tmp_path / "run.rrd"
    _, err = interrupted([*LONG_RUN, "--record", str(target)], delay_s=delay_s)
    assert_interrupted_cleanly(err, target)


def test_ctrl_c_while_the_recording_is_written(tmp_path: Path) -> None:
    """The results are printed before the recording is written: a signal sent as soon as they are
    lands in the recording (its "recording:" line never comes), and leaves no file, or a whole one."""
    target = tmp_path / "run.rrd"
    out, err = interrupted([*SHORT_RUN, "--record", str(target)], after_line="real time")
    assert "real time" in out and "recording:" not in out, out
    assert_interrupted_cleanly(err, target)


def test_a_closed_stdout_ends_quietly() -> None:
    plan = subprocess.Popen(
        [*HOST, "plan", "--start", "0,0", "--goal", "90,0", "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert plan.stdout is not None and plan.stderr is not None
    plan.stdout.close()  # the reader goes away at once, as `| head -c0` does
    err = plan.stderr.read()
    assert plan.wait(timeout=60) == PIPE_CLOSED
    assert err == b""


def test_a_terminal_that_cannot_encode_gets_ascii() -> None:
    env = {**os.environ, "PYTHONIOENCODING": "ascii"}
    out = subprocess.run(
        [*HOST, "plan", "--start", "0,0", "--goal", "90,0"], capture_output=True, env=env, check=True
    )
    text = out.stdout.decode("ascii")
    assert "(0 deg, 0 deg) -> (90 deg, 0 deg)" in text and "<= 20 rad/s^2" in text


def test_a_negative_angle_is_a_value_not_an_option(capsys: pytest.CaptureFixture[str]) -> None:
    from host.cli import main

    assert main(["plan", "--start", "-10,0", "--goal", "90,0"]) == 1
    err = capsys.readouterr().err
    assert err == "error: --start: θ1 = -10° is outside the joint limits [0°, 180°]\n"
    assert main(["plan", "--start", "10,-170", "--goal", "90,-10", "--json"]) == 0
