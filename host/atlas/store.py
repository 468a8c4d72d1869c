"""The atlas's store: a directory that is an append-only Parquet dataset.

- ``_manifest.json``: the move list, the settings and the robot file's digest (and, for people, how
  the moves were made and which code started the atlas). Written once, atomically, when the atlas
  starts; a resume must bring the same moves, settings and robot, or it is refused.
- ``batch-<first move>-<moves>.parquet``: one file per finished batch, every row of its moves (one
  per move × method, :data:`SCHEMA`). Written to a hidden temporary name in the directory, synced
  and renamed (:func:`host.files.write_atomically`): a reader, or a resume after a SIGKILL at
  any moment, sees a batch whole or not at all. A leftover temporary file (the kill came mid-write)
  is removed on the next open.

The names starting with ``_`` and ``.`` are what pyarrow's dataset discovery skips, so the directory
reads back as one table::

    import pyarrow.parquet as pq
    table = pq.read_table("DIR")                     # every stored row
    table = table.sort_by([("move_id", "ascending"), ("method", "ascending")])
    rows = table.to_pylist()                         # or: duckdb.sql("SELECT * FROM 'DIR/*.parquet'")

Such a read takes every file in the directory (and its subdirectories) whose name does not start
with ``_`` or ``.``: a batch file copied beside the others (``copy.parquet``) would count its moves
twice. So this module's readers — :func:`read_table`, hence ``armhost atlas report``, and
:meth:`Store.stored_moves`, hence ``--resume`` — read what that read would and refuse a directory in
which a file is not one of the atlas's batches (by its name, and the moves it holds against the
name) or a move is stored twice, naming the files: a directory they accept reads back with pyarrow
alone, every move once.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pyarrow as pa  # type: ignore[import-untyped]
import pyarrow.dataset as ds  # type: ignore[import-untyped]
import pyarrow.parquet as pq  # type: ignore[import-untyped]

from host.atlas.moves import Move
from host.errors import AtlasError
from host.files import write_atomically

__all__ = ["FORMAT", "MANIFEST", "SCHEMA", "Store", "read_table"]

FORMAT = "armsim-atlas/2"  # 2: the slowed straight line's row and the savings against it
MANIFEST = "_manifest.json"
COMPARED = ("format", "robot_digest", "settings", "moves")  # what a resume must bring unchanged

SCHEMA = pa.schema(
    [
        ("move_id", pa.int64()),
        ("start_theta1_deg", pa.float64()),
        ("start_theta2_deg", pa.float64()),
        ("goal_theta1_deg", pa.float64()),
        ("goal_theta2_deg", pa.float64()),
        ("move_length_deg", pa.float64()),
        ("method", pa.string()),
        ("status", pa.string()),  # ok, infeasible (cannot be planned or produced), failed (stream)
        ("infeasible", pa.bool_()),
        ("reason", pa.string()),
        ("deadline_s", pa.float64()),
        ("window_s", pa.float64()),  # the window it was measured over: the shared one unless late
        ("energy_j", pa.float64()),  # supply energy over the window, the power analyzer's
        ("predicted_energy_j", pa.float64()),  # the host's energy model's
        ("prediction_error_pct", pa.float64()),
        ("copper_loss_j", pa.float64()),
        ("duration_s", pa.float64()),
        ("max_tracking_error_rad", pa.float64()),
        ("tracking_bound_rad", pa.float64()),
        ("tracking_ok", pa.bool_()),
        ("saturated_s", pa.float64()),
        ("setpoints", pa.int64()),
        ("applied", pa.int64()),
        ("moves", pa.int64()),  # grid moves of a grid path
        ("grid_cost", pa.float64()),
        ("arrives_by_deadline", pa.bool_()),
        ("late", pa.bool_()),
        ("saving_pct", pa.float64()),  # supply energy saved against linear over the shared window
        ("copper_saving_pct", pa.float64()),
        # against the straight line slowed to the deadline (None where the deadline is linear's)
        ("slowed_saving_pct", pa.float64()),
        ("slowed_copper_saving_pct", pa.float64()),
        # against the cheaper of the two straight lines measured (host.baselines.honest_baseline)
        ("line_saving_pct", pa.float64()),
        ("code_version", pa.string()),
        ("robot_digest", pa.string()),
    ]
)


BATCH = re.compile(r"batch-(\d{7,})-(\d+)\.parquet")  # batch-<first move>-<moves>.parquet


def read_table(directory: str | Path) -> pa.Table:
    """Every stored row, sorted by move and method (the order does not depend on which batch
    finished first); :class:`AtlasError` if ``directory`` does not exist, is not an atlas, or holds
    a file that is not one of its batches or a move twice (see the module doc)."""
    tables = _batches(directory)
    if not tables:
        return SCHEMA.empty_table()
    table = pa.concat_tables(tables.values())
    return table.sort_by([("move_id", "ascending"), ("method", "ascending")])


def _batches(directory: str | Path, columns: list[str] | None = None) -> dict[str, pa.Table]:
    """Each batch file's rows (``columns`` of them), by its name in ``directory``, once every file
    that a plain read of the directory reads is checked to be a batch of its own moves."""
    path = Path(directory)
    if not path.exists():
        raise AtlasError(f"{directory} does not exist")
    if not path.is_dir():
        raise AtlasError(f"{directory} is not a directory")
    if not (path / MANIFEST).is_file():
        raise AtlasError(f"{directory} is not an atlas (no {MANIFEST})")
    try:  # what pq.read_table(directory) reads: pyarrow's discovery, "_" and "." names skipped
        found = ds.dataset(str(path), schema=SCHEMA, format="parquet").files
    except (OSError, pa.ArrowException) as exc:
        raise AtlasError(f"{directory}: cannot list the stored rows: {exc}") from None
    tables: dict[str, pa.Table] = {}
    ids_of: dict[str, list[int]] = {}
    problems: dict[str, list[str]] = {}  # file → what is wrong with it
    for name in sorted(Path(file).relative_to(path).as_posix() for file in found):
        batch = BATCH.fullmatch(name)
        if batch is None:
            problems.setdefault(name, []).append(
                "is not named as a batch file of the atlas (batch-<first move>-<moves>.parquet)"
            )
        try:
            table = pq.read_table(path / name, columns=columns, schema=SCHEMA)
        except (OSError, pa.ArrowException) as exc:
            if batch is None:
                continue  # not Parquet, or not the atlas's: said already
            raise AtlasError(f"{path / name}: cannot read: {exc}") from None
        tables[name], ids = table, sorted(set(table.column("move_id").to_pylist()))
        ids_of[name] = ids
        if batch is not None and not _named_for(name, ids):
            problems.setdefault(name, []).append(
                f"is named for {batch[2]} from move {int(batch[1])} but holds {_moves_text(ids)}"
            )
    held: dict[int, str] = {}  # move → the file that holds it: a batch whose name says so, if one does
    for name in sorted(ids_of, key=lambda name: (not _named_for(name, ids_of[name]), name)):
        twice = [i for i in ids_of[name] if i in held]
        for other in sorted({held[i] for i in twice}):
            problems.setdefault(name, []).append(
                f"holds {_moves_text([i for i in twice if held[i] == other])}, as {other} does"
            )
        held.update((i, name) for i in ids_of[name] if i not in held)
    if problems:
        raise AtlasError(
            f"{directory}: "
            + "; ".join(f"{name} {' and '.join(why)}" for name, why in sorted(problems.items()))
            + " (a plain read of the directory would count their "
            "rows too): remove the files that are not the atlas's batches, or move them out of it"
        )
    return tables


def _named_for(name: str, ids: list[int]) -> bool:
    """Whether ``name`` is a batch file's name for the moves ``ids``."""
    batch = BATCH.fullmatch(name)
    return batch is not None and ids[:1] == [int(batch[1])] and len(ids) == int(batch[2])


def _moves_text(ids: list[int]) -> str:
    shown = ", ".join(str(i) for i in ids[:5]) + (", …" if len(ids) > 5 else "")
    return f"move {shown}" if len(ids) == 1 else "no move" if not ids else f"moves {shown}"


class Store:
    """An atlas directory opened for appending (see the module doc)."""

    def __init__(self, directory: str | Path, manifest: dict[str, Any], *, resume: bool) -> None:
        self.path = Path(directory)
        manifest = {"format": FORMAT, **manifest}
        existing = self.path / MANIFEST
        if existing.is_file():
            if not resume:
                raise AtlasError(
                    f"--out: {directory} already holds an atlas; --resume continues it, "
                    "or choose another --out"
                )
            self.manifest = self._check(existing, manifest)
        else:
            if resume and self.path.exists() and any(self.path.iterdir()):
                raise AtlasError(f"--resume: {directory} is not an atlas (no {MANIFEST})")
            if self.path.exists() and any(self.path.iterdir()):
                raise AtlasError(f"--out: {directory} is not empty and holds no atlas")
            try:
                self.path.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise AtlasError(f"--out: cannot create {directory}: {exc.strerror or exc}") from None
            self._write_atomically(existing, (json.dumps(manifest, indent=1) + "\n").encode("utf-8"))
            self.manifest = manifest
        for leftover in self.path.glob(".*.partial"):  # a write a kill interrupted
            leftover.unlink(missing_ok=True)

    def _check(self, existing: Path, manifest: dict[str, Any]) -> dict[str, Any]:
        try:
            stored = json.loads(existing.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise AtlasError(f"--resume: cannot read {existing}: {exc}") from None
        if not isinstance(stored, dict):
            raise AtlasError(f"--resume: {existing} is not an atlas manifest")
        differ = [key for key in COMPARED if stored.get(key) != manifest.get(key)]
        if differ:
            detail = []
            if "settings" in differ and isinstance(stored.get("settings"), dict):
                was, now = stored["settings"], manifest["settings"]
                detail = [f"{k} {was.get(k)!r} → {now.get(k)!r}" for k in now if was.get(k) != now.get(k)]
            if "moves" in differ:
                detail.append(
                    f"{len(stored.get('moves') or [])} moves → {len(manifest['moves'])} (or other ones)"
                )
            if "robot_digest" in differ:
                detail.append("another robot file")
            raise AtlasError(
                f"--resume: {self.path} was started with other {' and '.join(differ)}"
                + (f" ({'; '.join(detail)})" if detail else "")
                + ": run with the settings it was started with, or choose another --out"
            )
        return stored

    @property
    def moves(self) -> list[Move]:
        return [Move.from_json(k, item) for k, item in enumerate(self.manifest["moves"])]

    def stored_moves(self) -> set[int]:
        """The ids of the moves whose rows are stored; :class:`AtlasError` if the directory holds a
        file that is not one of its batches or a move twice (see the module doc)."""
        try:
            tables = _batches(self.path, columns=["move_id"])
        except AtlasError as exc:
            raise AtlasError(f"--resume: {exc}") from None
        return {i for table in tables.values() for i in table.column("move_id").to_pylist()}

    def append(self, rows: list[dict[str, Any]]) -> Path:
        """Store one finished batch's rows as one file, atomically; returns its path."""
        if not rows:
            raise AtlasError("an empty batch")
        table = pa.Table.from_pylist(rows, schema=SCHEMA)
        ids = sorted({int(r["move_id"]) for r in rows})
        target = self.path / f"batch-{ids[0]:07d}-{len(ids)}.parquet"
        sink = pa.BufferOutputStream()
        pq.write_table(table, sink)
        self._write_atomically(target, sink.getvalue().to_pybytes())
        return target

    def _write_atomically(self, target: Path, data: bytes) -> None:
        try:
            write_atomically(target, data)
        except OSError as exc:
            raise AtlasError(f"--out: cannot write {target}: {exc.strerror or exc}") from None
