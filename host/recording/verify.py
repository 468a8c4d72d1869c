"""Verifying a recording before Rerun's decoders see it: Rerun's framing checked in Python
(:func:`check_framing`), then ``rerun rrd verify`` in a process of its own under a time and memory
limit (:func:`verify_file`); and finding the rerun CLI (:func:`rerun_executable`)."""

from __future__ import annotations

import logging
import os
import re
import struct
import subprocess
import sys
import time
from importlib.util import find_spec
from pathlib import Path
from typing import TYPE_CHECKING

import rerun as rr

from host.errors import RecordingError

if TYPE_CHECKING:
    pass

log = logging.getLogger(__name__)

VERIFY_TIMEOUT_S = 5.0  # `rerun rrd verify` of a recording (s), plus VERIFY_S_PER_MB; it takes 0.05 s a MB
VERIFY_S_PER_MB = 1.0
VERIFY_MEMORY_BYTES = 1 << 30  # its resident memory, plus 4x the file (RSS ~60 MB on a recording)
VERIFY_POLL_S = 0.02  # how often its time and memory are looked at (a runaway grew ~0.8 GB/s)


# Rerun's framing (rerun-sdk 0.41, "RRD format: File layout" in Rerun's docs; all integers LE):
# a 12-byte stream header (FourCC, version, compression, serializer, two reserved zero bytes), then
# messages of a 16-byte header (kind, payload length: u64) and the payload, the last of kind End with
# the footer as payload; after it the trailer: per footer an entry (its payload's offset and length:
# u64, its xxHash32: u32), then FourCC, "FOOT" and the number of entries (u32).
_FOURCC = b"RRF2"
_OLD_FOURCCS = (b"RRF0", b"RRF1")
_STREAM_HEADER = 12
_MESSAGE_HEADER = struct.Struct("<QQ")  # kind, payload length
_MESSAGE_KINDS = (0, 1, 2, 3)  # End, SetStoreInfo, ArrowMsg, BlueprintActivationCommand
_TRAILER_ENTRY = struct.Struct("<QQI")  # the footer payload's offset and length, its xxHash32
_TRAILER_TAIL = struct.Struct("<4s4sI")  # FourCC, b"FOOT", number of entries
_FOOTER_SEED = 7850921  # of the footer's xxHash32: "RERUN" in base 26


def check_framing(target: Path) -> None:
    """Raise :class:`RecordingError` unless ``target`` is one Rerun stream whose framing holds: a
    stream header, message headers of known kinds whose lengths tile the file up to one End message,
    and a trailer that points at that message's payload (the footer) and matches its xxHash32. Reads
    the headers and the footer only; what it reads is bounded by the file's size."""
    size = target.stat().st_size
    with target.open("rb") as f:
        head = f.read(_STREAM_HEADER)
        if not head or head[:4] != _FOURCC[: len(head[:4])]:  # a prefix of it: cut short, below
            if head[:4] in _OLD_FOURCCS:
                raise RecordingError(
                    f"{target} is a Rerun recording of a format older than Rerun 0.23 ({head[:4].decode()}), "
                    f"which rerun-sdk {rr.__version__} does not read"
                )
            looks = " (it looks like JSON)" if head.lstrip()[:1] in (b"{", b"[") else ""
            what = "it is empty" if not head else "it does not begin with Rerun's RRF2 header"
            raise RecordingError(f"{target} is not a Rerun recording (.rrd): {what}{looks}")
        tail_at = size - _TRAILER_TAIL.size
        if len(head) < _STREAM_HEADER or tail_at < _STREAM_HEADER + _MESSAGE_HEADER.size:
            raise RecordingError(
                f"{target} is cut short: it ends before Rerun's footer (the writer did not finish)"
            )
        compression, serializer, reserved = head[8], head[9], head[10:12]
        if compression not in (0, 1) or serializer != 2 or reserved != b"\0\0":
            raise RecordingError(f"{target} is damaged: its stream header has unknown encoding options")
        f.seek(tail_at)
        fourcc, identifier, entries = _TRAILER_TAIL.unpack(f.read(_TRAILER_TAIL.size))
        if (fourcc, identifier) != (_FOURCC, b"FOOT"):
            raise RecordingError(
                f"{target} is cut short: it ends before Rerun's footer (the writer did not finish)"
            )
        if entries != 1:
            raise RecordingError(
                f"{target} is damaged: its trailer lists {entries} footers; an armsim recording has one"
            )
        end = tail_at - _TRAILER_ENTRY.size  # where the messages end
        f.seek(end)
        footer_at, footer_len, crc = _TRAILER_ENTRY.unpack(f.read(_TRAILER_ENTRY.size))
        at = _STREAM_HEADER
        while True:
            f.seek(at)
            header = f.read(_MESSAGE_HEADER.size)
            if at + _MESSAGE_HEADER.size > end or len(header) < _MESSAGE_HEADER.size:
                raise RecordingError(f"{target} is damaged: its messages run past its footer (byte {at})")
            kind, length = _MESSAGE_HEADER.unpack(header)
            if kind not in _MESSAGE_KINDS:
                raise RecordingError(f"{target} is damaged: a message of an unknown kind at byte {at}")
            payload_at = at + _MESSAGE_HEADER.size
            if length > end - payload_at:
                raise RecordingError(f"{target} is damaged: the message at byte {at} runs past its footer")
            at = payload_at + length
            if kind == 0:  # End: its payload is the footer, and the trailer follows
                break
        if at != end or (footer_at, footer_len) != (payload_at, length):
            raise RecordingError(
                f"{target} is damaged: its trailer does not point at its footer (byte {payload_at})"
            )
        f.seek(footer_at)
        footer = f.read(footer_len)
    if _xxh32(footer, _FOOTER_SEED) != crc:
        raise RecordingError(
            f"{target} is damaged: its footer (Rerun's manifest of the chunks) does not match its checksum"
        )


_P1, _P2, _P3, _P4, _P5 = 2654435761, 2246822519, 3266489917, 668265263, 374761393
_U32 = 0xFFFFFFFF


def _xxh32(data: bytes, seed: int) -> int:
    """xxHash32 of ``data`` (Yann Collet's specification; the checksum of Rerun's footer), ~70 ms a MB."""
    n = len(data)
    whole = n - n % 16
    if n >= 16:
        v1, v2, v3, v4 = (seed + _P1 + _P2) & _U32, (seed + _P2) & _U32, seed & _U32, (seed - _P1) & _U32
        for a, b, c, d in struct.iter_unpack("<4I", memoryview(data)[:whole]):
            v1 = (v1 + a * _P2) & _U32
            v1 = (((v1 << 13) | (v1 >> 19)) * _P1) & _U32
            v2 = (v2 + b * _P2) & _U32
            v2 = (((v2 << 13) | (v2 >> 19)) * _P1) & _U32
            v3 = (v3 + c * _P2) & _U32
            v3 = (((v3 << 13) | (v3 >> 19)) * _P1) & _U32
            v4 = (v4 + d * _P2) & _U32
            v4 = (((v4 << 13) | (v4 >> 19)) * _P1) & _U32
        h = ((v1 << 1) | (v1 >> 31)) + ((v2 << 7) | (v2 >> 25)) + ((v3 << 12) | (v3 >> 20))
        h = (h + ((v4 << 18) | (v4 >> 14))) & _U32
    else:
        h = (seed + _P5) & _U32
    h = (h + n) & _U32
    at = whole
    while at + 4 <= n:
        (k,) = struct.unpack_from("<I", data, at)
        h = (h + k * _P3) & _U32
        h = (((h << 17) | (h >> 15)) * _P4) & _U32
        at += 4
    for byte in data[at:]:
        h = (h + byte * _P5) & _U32
        h = (((h << 11) | (h >> 21)) * _P1) & _U32
    h ^= h >> 15
    h = (h * _P2) & _U32
    h ^= h >> 13
    h = (h * _P3) & _U32
    return h ^ (h >> 16)


def rerun_executable() -> str:
    """The ``rerun`` command-line program that comes with rerun-sdk (the one its ``rerun`` script
    runs; ``RERUN_CLI_PATH`` overrides it, as there); raises :class:`RecordingError` if it is missing."""
    override = os.environ.get("RERUN_CLI_PATH")
    if override:
        return override
    spec = find_spec("rerun_cli")
    if spec is None or not spec.submodule_search_locations:
        raise RecordingError("the rerun CLI (package rerun_cli, part of rerun-sdk) is not installed")
    folder = Path(next(iter(spec.submodule_search_locations)))
    suffix = ".exe" if sys.platform.startswith("win") else ""
    candidates = [folder / f"rerun{suffix}"]
    if sys.platform == "darwin":
        candidates.insert(0, folder / "Rerun.app" / "Contents" / "MacOS" / "Rerun")
    for candidate in candidates:
        if candidate.is_file():
            return str(candidate)
    raise RecordingError(f"the rerun CLI is missing from {folder}")


def verify_file(target: Path) -> None:
    """``rerun rrd verify``: the file decodes with Rerun's own decoder, in a process of its own (on
    some damaged input the decoder aborts), given :data:`VERIFY_TIMEOUT_S` (plus
    :data:`VERIFY_S_PER_MB`) and, where ``/proc`` tells a process's resident memory (Linux), at most
    :data:`VERIFY_MEMORY_BYTES` plus four times the file, watched every :data:`VERIFY_POLL_S`: a
    decoder that runs away on a damaged chunk is stopped at the cap, instead of growing by gigabytes
    a second. (An ``RLIMIT_DATA`` cap was tried first: the decoder's runtime then failed to start its
    threads at some limits and not at others, 1 GiB + 4 MB failing where 1 and 2 GiB did not.)
    Raises :class:`RecordingError`."""
    size = target.stat().st_size
    timeout_s = VERIFY_TIMEOUT_S + VERIFY_S_PER_MB * size / 1e6
    limit = VERIFY_MEMORY_BYTES + 4 * size
    command = [rerun_executable(), "rrd", "verify", str(target)]
    try:
        proc = subprocess.Popen(
            command,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            errors="replace",
            env={**os.environ, "NO_COLOR": "1", "RUST_BACKTRACE": "0"},
        )
    except OSError as exc:
        raise RecordingError(f"cannot check {target} with rerun rrd verify: {exc.strerror or exc}") from exc
    with proc:
        began = time.monotonic()
        why = ""
        while True:
            try:
                output, _ = proc.communicate(timeout=VERIFY_POLL_S)
                break
            except subprocess.TimeoutExpired:
                pass
            if time.monotonic() - began > timeout_s:
                why = f"Rerun's decoder did not finish with it in {timeout_s:.0f} s"
            elif (resident := _resident_bytes(proc.pid)) > limit:
                why = f"Rerun's decoder took {resident / 2**20:.0f} MiB on it (more than {limit / 2**20:.0f})"
            if why:
                proc.kill()
                proc.communicate()
                raise RecordingError(f"{target} is damaged: {why}")
    output = (output or "").strip()
    if proc.returncode != 0:
        log.info("rerun rrd verify %s (exit %d):\n%s", target, proc.returncode, output)
        raise RecordingError(f"{target} is damaged: Rerun cannot decode it ({_reason(output)})")


def _resident_bytes(pid: int) -> int:
    """The resident memory of process ``pid`` (bytes), from ``/proc``; 0 where there is none."""
    try:
        with open(f"/proc/{pid}/statm", "rb") as f:
            return int(f.read().split()[1]) * _PAGE
    except (OSError, ValueError, IndexError):
        return 0


_PAGE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096


def _reason(output: str) -> str:
    """The gist of the rerun CLI's complaint: its first line that says what went wrong."""
    lines = [line.strip() for line in output.splitlines() if line.strip()]
    for line in lines:
        if "panicked" in line:
            return "its decoder crashed: " + line.split("panicked at", 1)[-1].strip(" :'")[:160]
    for line in lines:
        if re.search(r"error|failed|corrupt", line, re.I) and "Troubleshooting" not in line:
            return line[:200]
    return lines[0][:200] if lines else "no reason given"
