"""The recording's format: the static blocks a recording carries (each path's samples, the run, its
settings, the completion mark), their digests, and reading them back (:func:`read_samples`,
:func:`read_report`) once :mod:`host.recording.verify` has vouched for the file."""

from __future__ import annotations

import hashlib
import json
import logging
import math
import re
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa  # type: ignore[import-untyped]
import rerun as rr

from host.errors import RecordingError
from host.streaming import PathSamples, summarize

if TYPE_CHECKING:
    from host.report import Report
from host.recording.verify import check_framing, verify_file

log = logging.getLogger(__name__)

FORMAT = "armsim-recording/3"  # what the blocks below mean; part of every digest
_SCALARS: dict[str, type[np.generic]] = {
    "rate_hz": np.float64,
    "start_tick": np.int64,
    "end_tick": np.int64,
    "window_end_tick": np.int64,
    "resistance_ohm": np.float64,
    "submitted": np.int64,
    "applied": np.int64,
    "retransmissions": np.int64,
    "tracking_bound_rad": np.float64,
}
_ARRAYS: dict[str, type[np.generic]] = {
    "planned_t": np.float64,
    "planned_q": np.float64,
    "telemetry_tick": np.int64,
    "position": np.float64,
    "velocity": np.float64,
    "current": np.float64,
    "supply_power": np.float64,
    "reading_tick": np.int64,
    "reading_power": np.float64,
    "reading_energy": np.float64,
    "saturated": np.uint8,
    "reading_flags": np.uint8,
}

# A block's values as logged and as read back: numeric arrays, lists of text, or None (a null).
Value = np.ndarray | list[str] | None
Block = dict[str, Value]


def sample_block(s: PathSamples) -> Block:
    block: Block = {"method": [s.method]}
    for name, dtype in _SCALARS.items():
        block[name] = np.array([getattr(s, name)], dtype=dtype)
    for name, dtype in _ARRAYS.items():
        array = np.asarray(getattr(s, name))
        block[name] = np.ascontiguousarray(array, dtype=dtype).ravel()
        block[f"{name}__shape"] = np.array(array.shape, dtype=np.int64)
    return block


def settings_block(settings: Mapping[str, object]) -> Block:
    """The run's settings, each as a typed value (bool, int64, float64, text or null)."""
    block: Block = {}
    for key, value in settings.items():
        if value is None:
            block[key] = None
        elif isinstance(value, bool | np.bool_):
            block[key] = np.array([bool(value)], dtype=np.bool_)
        elif isinstance(value, int | np.integer):
            block[key] = np.array([int(value)], dtype=np.int64)
        elif isinstance(value, float | np.floating):
            block[key] = np.array([float(value)], dtype=np.float64)
        elif isinstance(value, str):
            block[key] = [value]
        else:
            raise RecordingError(f"setting {key!r}: cannot record a value of type {type(value).__name__}")
    return block


def prefixed(settings: Block) -> Block:
    return {f"settings/{key}": value for key, value in settings.items()}


def arrow_of(block: Block) -> dict[str, Any]:
    return {name: pa.nulls(1) if value is None else value for name, value in block.items()}


def block_digest(block: Mapping[str, Value]) -> str:
    """SHA-256 of a block: per value in name order, its name, kind, dtype, shape and bytes."""
    h = hashlib.sha256(FORMAT.encode())
    for name in sorted(block):
        value = block[name]
        h.update(name.encode() + b"\0")
        if value is None:
            h.update(b"null\0")
        elif isinstance(value, list):
            h.update(b"text\0" + json.dumps(value, ensure_ascii=False).encode() + b"\0")
        else:
            array = np.ascontiguousarray(value)
            array = array.astype(array.dtype.newbyteorder("<"), copy=False)
            h.update(f"array {array.dtype.str} {array.shape}\0".encode())
            h.update(array.tobytes())
    return h.hexdigest()


def chain_digest(run_digest: str, path_digests: Sequence[str]) -> str:
    return hashlib.sha256("\n".join([FORMAT, run_digest, *path_digests]).encode()).hexdigest()


def read_samples(path: str | Path) -> tuple[list[PathSamples], dict[str, Any]]:
    """The per-path samples stored in a recording written by :func:`record`, in run order, and the
    run's own values: ``methods``, ``moves``, ``grid_cost`` (per method, NaN where none), ``late``
    (the methods that arrived after the deadline), ``deadline_s``, ``recording_id`` and
    ``settings`` (each value with the type it was recorded with).

    Raises :class:`RecordingError` if the file cannot be read, is not an armsim recording, is cut
    short, or is damaged (Rerun cannot decode it, or a block does not match its digest).
    """
    blocks = _read_blocks(Path(path))
    run = blocks.get("/run")
    marker = blocks.get("/run/complete")
    if run is None or marker is None:
        missing = "run" if run is None else "run/complete"
        raise RecordingError(f"{path} holds no complete armsim run (no {missing} block)")
    settings = blocks.get("/run/settings", {})
    for stamped in (marker, run):
        found = _texts(stamped, "format", path)
        if found != [FORMAT]:
            raise RecordingError(
                f"{path} is damaged or of another version: it says {', '.join(found)!r}, not {FORMAT!r}"
            )
    run_digest = _check(run, f"{path}: the run's values", extra=prefixed(settings))
    methods = _texts(run, "methods", path)
    samples: list[PathSamples] = []
    digests: list[str] = []
    for method in methods:
        found_block = blocks.get(f"/paths/{method}/samples")
        if found_block is None:
            raise RecordingError(f"{path} is damaged: the samples of path {method!r} are missing")
        digests.append(_check(found_block, f"{path}: the samples of path {method!r}"))
        samples.append(_path_samples(found_block))
    if _texts(marker, "digest", path) != [chain_digest(run_digest, digests)]:
        raise RecordingError(f"{path} is damaged: its blocks do not match its completion marker")
    values: dict[str, Any] = {
        "methods": methods,
        "moves": [float(v) for v in _array(run, "moves", path)],
        "grid_cost": [float(v) for v in _array(run, "grid_cost", path)],
        "late": [m for m, late in zip(methods, _array(run, "late", path), strict=True) if late],
        "deadline_s": float(_array(run, "deadline_s", path)[0]),
        "predicted_j": [float(v) for v in _array(run, "predicted_j", path)],
        "recording_id": _texts(run, "recording_id", path)[0],
        "settings": {key: _python(settings[key]) for key in sorted(settings)},
    }
    return samples, values


def read_report(path: str | Path) -> tuple[Report, dict[str, Any]]:
    """The report of the run recorded in ``path`` (recomputed from its samples, as ``run`` computed
    it) and the run's values (:func:`read_samples`). Raises :class:`RecordingError`."""
    from host.report import Report

    samples, run = read_samples(path)

    def value(v: float) -> float | None:
        return None if math.isnan(v) else v

    moves = [value(v) for v in run["moves"]]
    report = Report(
        [summarize(s) for s in samples],
        [None if m is None else int(m) for m in moves],
        [value(v) for v in run["grid_cost"]],
        run["deadline_s"],
        run["late"],
        [value(v) for v in run["predicted_j"]],
    )
    return report, run


_WANTED = re.compile(r"^/run(/settings|/complete)?$|^/paths/[^/]+/samples$")


def _read_blocks(target: Path) -> dict[str, Block]:
    """The static blocks of the recording in ``target``, by entity path, as logged."""
    if not target.is_file():
        reason = "no such file" if not target.exists() else "not a file"
        raise RecordingError(f"cannot read {target}: {reason}")
    try:
        with target.open("rb"):
            pass
    except OSError as exc:
        raise RecordingError(f"cannot read {target}: {exc.strerror or exc}") from exc
    check_framing(target)
    verify_file(target)
    blocks: dict[str, Block] = {}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            reader = rr.chunk.RrdReader(str(target))
            recordings = reader.recordings()
            if len(recordings) != 1:
                raise RecordingError(
                    f"{target} holds {len(recordings)} recordings; an armsim recording holds one"
                )
            try:
                store = reader.store(store=recordings[0])
            except RuntimeError as exc:
                if "footer" in str(exc).lower():
                    raise RecordingError(
                        f"{target} is cut short: it ends before Rerun's footer (the writer did not finish)"
                    ) from exc
                raise
            for chunk in store.stream().filter(is_static=True):
                entity = str(chunk.entity_path)
                if _WANTED.match(entity):
                    blocks[entity] = _fields(chunk.to_record_batch())
        except RecordingError:
            raise
        except Exception as exc:  # the reader raises several kinds on a bad file
            raise RecordingError(f"{target} is damaged: {exc}") from exc
        finally:
            for warning in caught:  # the SDK's own words, for --debug (-v)
                log.info("rerun-sdk: %s", warning.message)
    return blocks


def _fields(batch: pa.RecordBatch) -> Block:
    fields: Block = {}
    for name in batch.schema.names:
        if name.startswith("rerun.") or ":" in name:
            continue
        column = batch.column(name)
        if not pa.types.is_list(column.type) or len(column) != 1:
            continue
        values = column[0].values
        kind = column.type.value_type
        if pa.types.is_null(kind):
            fields[name] = None
        elif pa.types.is_string(kind) or pa.types.is_large_string(kind):
            fields[name] = [str(v) for v in values.to_pylist()]
        else:
            fields[name] = np.asarray(values.to_numpy(zero_copy_only=False))
    return fields


def _check(block: Block, what: str, *, extra: Block | None = None) -> str:
    stored = block.get("digest")
    values = {name: value for name, value in block.items() if name != "digest"}
    digest = block_digest({**values, **(extra or {})})
    if not isinstance(stored, list) or stored != [digest]:
        path, _, thing = what.partition(": ")
        raise RecordingError(f"{path} is damaged: {thing} do not match their SHA-256 digest")
    return digest


def _texts(block: Block, name: str, path: str | Path) -> list[str]:
    value = block.get(name)
    if not isinstance(value, list) or not value:
        raise RecordingError(f"{path} is damaged: it has no {name!r} text where the recording keeps one")
    return value


def _array(block: Block, name: str, path: str | Path) -> np.ndarray:
    value = block.get(name)
    if not isinstance(value, np.ndarray):
        raise RecordingError(f"{path} is damaged: it has no {name!r} array where the recording keeps one")
    return value


def _path_samples(block: Block) -> PathSamples:
    kwargs: dict[str, Any] = {"method": _texts(block, "method", "recording")[0]}
    for name, dtype in _SCALARS.items():
        value = _array(block, name, "recording")[0]
        kwargs[name] = int(value) if dtype is np.int64 else float(value)
    for name in _ARRAYS:
        shape = tuple(int(v) for v in _array(block, f"{name}__shape", "recording"))
        kwargs[name] = _array(block, name, "recording").reshape(shape)
    return PathSamples(**kwargs)


def _python(value: Value) -> bool | int | float | str | None:
    """A recorded setting as the run had it."""
    if value is None:
        return None
    if isinstance(value, list):
        return value[0]
    item = value[0]
    if value.dtype == np.bool_:
        return bool(item)
    if np.issubdtype(value.dtype, np.integer):
        return int(item)
    return float(item)
