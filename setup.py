"""Build script for the compiled kernels (planner search, rig hardware); metadata is in pyproject.toml."""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "host.planning._gridsearch",
            sources=["host/planning/_gridsearch.c"],
            extra_compile_args=["-O3", "-std=c99", "-Wall", "-Wextra"],
        ),
        Extension(
            "firmware_sim._hardware",
            sources=["firmware_sim/_hardware.c"],
            extra_compile_args=["-O3", "-std=c99", "-Wall", "-Wextra"],
        ),
    ]
)
