"""Build script for the two compiled kernels (planner search, rig hardware); metadata is in pyproject.toml.

Both are optional. Where they cannot be built (no C compiler, no Python headers) pip installs the
package without them, and ``ARMSIM_NO_EXTENSIONS=1`` in the environment skips them (a pure
``py3-none-any`` wheel); the package then runs its pure-Python kernels, which give the same results
more slowly (``host.planning.search.KERNEL`` and ``firmware_sim.hardware.KERNEL`` say which is in
use).
"""

from __future__ import annotations

import os

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

NO_EXTENSIONS = os.environ.get("ARMSIM_NO_EXTENSIONS", "") not in ("", "0")

FLAGS = {
    "msvc": ["/O2"],
    "unix": ["-O3", "-std=c99", "-Wall", "-Wextra"],  # gcc and clang; also mingw32 and cygwin
}


class BuildExt(build_ext):
    """build_ext with the optimisation flags of whichever compiler was found."""

    def build_extensions(self) -> None:
        flags = FLAGS.get(self.compiler.compiler_type, FLAGS["unix"])
        for ext in self.extensions:
            ext.extra_compile_args = flags
        super().build_extensions()


FIRMWARE_C = "firmware_sim/firmware/c"  # the device firmware in C99: the same sources build the MCU image


def firmware(name: str, *sources: str) -> list[Extension]:
    """An extension of the C firmware, built from ``sources`` in :data:`FIRMWARE_C` where they are
    all there (each part of the firmware arrives with its sources)."""
    paths = [f"{FIRMWARE_C}/{s}" for s in sources]
    if not all(os.path.exists(p) for p in paths):
        return []
    return [Extension(name, sources=paths, include_dirs=[FIRMWARE_C], optional=True)]


EXTENSIONS = [
    Extension("host.planning._gridsearch", sources=["host/planning/_gridsearch.c"], optional=True),
    Extension("firmware_sim._hardware", sources=["firmware_sim/_hardware.c"], optional=True),
    *firmware("firmware_sim.firmware._control", "control.c", "py_control.c"),
    *firmware("firmware_sim.firmware._protocol", "protocol.c", "control.c", "device.c", "py_protocol.c"),
]

setup(ext_modules=[] if NO_EXTENSIONS else EXTENSIONS, cmdclass={"build_ext": BuildExt})
