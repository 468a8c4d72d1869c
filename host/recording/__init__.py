"""Rerun recordings of a run (rerun-sdk 0.41), reading them back, and showing them in Rerun's viewer.

A package of four rooms: :mod:`~host.recording.export` writes a run as a recording (the Rerun
export), :mod:`~host.recording.blocks` is the format (the blocks, their digests, reading them back),
:mod:`~host.recording.verify` vouches for a file before Rerun's decoders read it, and
:mod:`~host.recording.viewer` shows recordings in Rerun's viewer. Their public names are here.

Layout of a recording (application ``armsim``, a fresh UUID as recording id for every run):

- timelines: ``sim_time`` (a duration: controller time, the paths one after the other in the order
  they were streamed, the first sample of the run at 0; a path on the same controller clock as the
  one before keeps the real gap, a path on a fresh controller starts :data:`PATH_GAP_S` after the
  previous one's last sample) and ``tick`` (a sequence: the controller's own tick that stamped the
  sample, the number its event log speaks in). Every time-indexed sample is on both; nothing is on
  ``log_time`` (everything goes through ``send_columns``).
- ``world`` (static: ``ViewCoordinates`` right-handed, Z up) and ``world/arm/<method>`` — the arm in
  3D (base, elbow, end effector, m) at about 50 Hz;
- ``map`` (static) — the energy map W(θ1, θ2) as a colour-mapped image; ``map/paths/<method>``, the
  grid path, ``map/executed/<method>``, the telemetered one;
- ``paths/<method>/…`` — time series, each with a static ``SeriesLines`` naming it for the legend
  ("equal-time θ1"): ``position/θk``, ``planned/θk``, ``velocity/θk``, ``current/θk``, ``torque/θk``
  (from current by the gearbox law: η driving, 1/η back-driven), ``supply_power``, ``analyzer/power``,
  ``analyzer/energy``, ``predicted/power`` (the host's energy model along the streamed motion);
- ``events/<method>`` — what the host saw of the path as a text log at its ticks (the stream's start
  and end, setpoints submitted, applied and retransmitted, gaps in telemetry, the energy window, and
  the controller's own event log where the samples carry one);
- static blocks read back by :func:`read_samples`: ``paths/<method>/samples`` (the raw arrays
  :func:`host.streaming.summarize` needs), ``run`` (methods, moves, grid costs, deadline, late
  paths, recording id), ``run/settings`` (one typed value per setting) and, logged last after a
  flush, ``run/complete``.

Integrity: every block carries the SHA-256 ``digest`` of its own values (dtype, shape and bytes of
each array, in name order); ``run/complete`` carries the digest of the format name, the run's and
every path's digests, in run order. Reading is bounded in time and memory whatever the file holds,
in three steps, each before anything of Rerun's sees what the step before did not vouch for:

1. Rerun's framing, checked here in Python (:func:`check_framing`): the ``RRF2`` stream header (a
   file without it is not a Rerun recording), every message header (a known kind, a length within
   the file) up to the one End message, and the trailer after it, which must point at that
   message's payload, the footer (Rerun's manifest of the chunks), and match its xxHash32. A file
   cut short ends before the trailer. Rerun's decoders trust these lengths and the manifest: a
   flipped byte there once made ``rerun rrd verify`` allocate 12 GB in 15 s, and replay hang.
2. ``rerun rrd verify`` decodes every message, in a process of its own (the decoder aborts on some
   damaged chunks) with a time limit and a cap on its resident memory, watched from here, so a
   decoder that runs away on a damaged chunk fails in seconds instead of growing (:func:`verify_file`).
3. The SDK's reader, in this process, reads the blocks, and their digests are checked.

So ``armhost replay`` prints exactly what ``armhost run`` printed, or fails with one error.

Writing encodes the recording in memory (a ``BinaryStream``) and writes it with Python's own I/O to a
temporary file that is renamed over the target only when complete: an error (a full disk) is one
exception, never the SDK's log lines or a hung writer thread, and never a partial file.
"""

from host.errors import RecordingError
from host.recording.blocks import FORMAT, read_report, read_samples
from host.recording.export import PATH_GAP_S, blueprint, encode, record
from host.recording.verify import rerun_executable
from host.recording.viewer import Viewer, check_ports, check_viewer, open_viewer, serve

__all__ = [
    "FORMAT",
    "PATH_GAP_S",
    "RecordingError",
    "Viewer",
    "blueprint",
    "check_ports",
    "check_viewer",
    "encode",
    "open_viewer",
    "read_report",
    "read_samples",
    "record",
    "rerun_executable",
    "serve",
]
