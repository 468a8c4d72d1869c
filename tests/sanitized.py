"""A test file's tests again on a build of the C protocol extension (``_protocol``: the protocol,
the ISR and the device) under UndefinedBehaviorSanitizer and AddressSanitizer that aborts on the
first finding, without Python's ``-fwrapv`` (signed overflow is undefined again)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

C_DIR = Path(__file__).resolve().parent.parent / "firmware_sim" / "firmware" / "c"
SOURCES = ("protocol.c", "control.c", "device.c", "py_protocol.c")


def rerun_sanitized(
    tmp_path: Path, test_file: str, *pytest_args: str, env: dict[str, str] | None = None
) -> None:
    """Build the sanitized ``_protocol`` into ``tmp_path`` and run ``test_file``'s tests on it in a
    subprocess (``pytest_args`` select them; ``ARMSIM_SANITIZED_RUN=1`` tells the tests to scale
    down); fails on any failure or sanitizer report, and unless the run used that build. Skips where
    gcc or libasan is missing."""
    gcc = shutil.which("gcc")
    asan = subprocess.run([gcc or "gcc", "-print-file-name=libasan.so"], capture_output=True, text=True)
    if gcc is None or not Path(asan.stdout.strip()).is_file():
        pytest.skip("gcc with libasan is not installed (Debian packages gcc, libasan8)")
    module = tmp_path / f"_protocol{sysconfig.get_config_var('EXT_SUFFIX')}"
    subprocess.run(
        [gcc, "-shared", "-fPIC", "-O1", "-g", "-std=c99", "-fsanitize=undefined,address",
         "-fno-sanitize-recover=all", "-fno-omit-frame-pointer", f"-I{sysconfig.get_paths()['include']}",
         f"-I{C_DIR}", *(str(C_DIR / s) for s in SOURCES), "-o", str(module)],
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    args = [test_file, "-q", "-x", "-p", "no:cacheprovider", *pytest_args]
    runner = (
        "import importlib.util, sys\n"
        f"spec = importlib.util.spec_from_file_location('firmware_sim.firmware._protocol', {str(module)!r})\n"
        "m = importlib.util.module_from_spec(spec); spec.loader.exec_module(m)\n"
        "sys.modules['firmware_sim.firmware._protocol'] = m\n"
        "import pytest\n"
        f"code = pytest.main({args!r})\n"
        "used = sys.modules['firmware_sim.firmware._protocol'].__file__\n"
        f"assert used == {str(module)!r}, f'the run used {{used}}, not the sanitized build'\n"
        "sys.exit(code)\n"
    )
    full_env = {
        **os.environ, "LD_PRELOAD": asan.stdout.strip(), "PYTHONMALLOC": "malloc",
        "ASAN_OPTIONS": "detect_leaks=0", "UBSAN_OPTIONS": "print_stacktrace=1",
        "ARMSIM_SANITIZED_RUN": "1", **(env or {}),
    }  # fmt: skip
    run = subprocess.run(
        [sys.executable, "-c", runner], capture_output=True, text=True, env=full_env, timeout=900
    )
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert " passed" in run.stdout and "runtime error" not in run.stderr
