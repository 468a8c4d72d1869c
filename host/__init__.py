"""The host: plans energy-optimal motions of the arm offline, streams them to a controller and
measures them. The front door from Python is :mod:`host.api`, whose names are also here::

    from host import compare

    result = compare((0, 0), (90, 0), "optimal", "linear")

(They are imported on first use, so that importing one module of the host does not import them all.)
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from host.api import DEFAULT_METHODS, compare, plan_move, run_plan

__all__ = ["DEFAULT_METHODS", "compare", "plan_move", "run_plan"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from host import api

        return getattr(api, name)
    raise AttributeError(f"module 'host' has no attribute {name!r}")
