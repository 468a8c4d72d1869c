"""The savings atlas: every method's saving against linear over a whole set of moves, measured on the
rig, on a distributed engine (``armhost atlas``).

- :mod:`host.atlas.moves` — the moves: sampled over the joint limits, a goal grid from one start, or
  a file;
- :mod:`host.atlas.engine` — one comparison per move (:class:`host.experiment.Experiment` on the
  in-process lockstep rig), batches of moves as the tasks of a Dask ``distributed`` cluster (a local
  one on 127.0.0.1 by default, any scheduler with ``--scheduler``);
- :mod:`host.atlas.cluster` — the local cluster, which opens no HTTP port without the dashboard;
- :mod:`host.atlas.store` — the append-only Parquet dataset, resumable after a kill at any moment;
- :mod:`host.atlas.report` and :mod:`host.atlas.figures` — what ``armhost atlas report`` prints and
  draws.

An atlas directory reads back with pyarrow alone (no pandas needed)::

    import pyarrow.parquet as pq
    table = pq.read_table("DIR")   # one row per move × method; _manifest.json is skipped
    table.to_pylist()              # or table.to_pandas(), or DuckDB: SELECT * FROM 'DIR/*.parquet'

That read takes every file in DIR (a copied batch file too, which would count its moves twice).
:func:`host.atlas.store.read_table` reads the same, sorts the rows by move and method, and refuses
a directory holding a file that is not one of its batches or a move twice, naming the files
(``armhost atlas report`` and ``--resume`` read through it): a directory it accepts reads back with
pyarrow alone, each move once.

The atlas needs the ``atlas`` extra (dask's ``distributed`` and pyarrow), which planning and
running a move do not: :func:`require_extra` says how to install what is missing.
"""

from __future__ import annotations

import importlib.util
import sys

from host.errors import AtlasError

__all__ = ["EXTRA_MODULES", "require_extra"]

EXTRA_MODULES = ("dask", "distributed", "pyarrow")  # what ``pip install 'armsim[atlas]'`` brings


def _installed(name: str) -> bool:
    if name in sys.modules:  # None there: an import that is blocked
        return sys.modules[name] is not None
    return importlib.util.find_spec(name) is not None


def require_extra() -> None:
    """Raise :class:`~host.errors.AtlasError` naming the modules of the ``atlas`` extra that are not
    installed, and the command that installs them."""
    missing = [name for name in EXTRA_MODULES if not _installed(name)]
    if missing:
        raise AtlasError(f"the atlas needs {', '.join(missing)}, not installed: pip install 'armsim[atlas]'")
