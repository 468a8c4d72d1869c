"""The session layer, both roles side by side: the host's :class:`HostClient` and the device's
:class:`DeviceEndpoint` (docs/PROTOCOL.md, "Session").

Delivery contract: setpoints carry 16-bit sequence numbers; the device accepts only the next one
expected, so every accepted setpoint is accepted once and in order; a gap is dropped and reported
(``AckFlags.GAP``), a repeat ignored (``AckFlags.DUPLICATE``). The host keeps what is not yet
acknowledged and sends it again from the first unacknowledged one (go-back-N) when acks stop
advancing or report a gap.

Flow control: the device's ``credit_limit`` = setpoints retired + FIFO depth (mod 2¹⁶). The host
never sends a sequence number at or beyond it, so the FIFO cannot overflow; since the limit never
decreases, a late or reordered ack is harmless.

End of stream: when the device applies the last setpoint in its FIFO with nothing queued behind
it, the stream has run dry: it goes to HOLDING at that setpoint and says so (:class:`StreamEnd`),
no fault. Watchdog: while streaming, ``watchdog_ticks`` without any message from the host latches
``FaultCode.WATCHDOG``; while enabled, ``host_timeout_ticks`` of silence latches ``HOST_LOST``.

The device endpoint reads no clock: it runs on the firmware's integer ticks, passed in. The host
client's clock is a constructor parameter (``time.monotonic`` by default).

The package's rooms: :mod:`~protocol.session.common` (what both roles share),
:mod:`~protocol.session.device` (the device's endpoint) and :mod:`~protocol.session.host` (the
host's client); the names below are the package's interface.
"""

from protocol.session.common import (
    SEQ_MOD,
    DeviceConfig,
    DeviceEvent,
    Validator,
    announced_joints,
    event_text,
    seq_diff,
    tick_lead,
)
from protocol.session.device import DeviceEndpoint
from protocol.session.host import DRAIN_LIMIT, HostClient

__all__ = [
    "DRAIN_LIMIT", "SEQ_MOD", "DeviceConfig", "DeviceEndpoint", "DeviceEvent", "HostClient", "Validator",
    "announced_joints", "event_text", "seq_diff", "tick_lead",
]  # fmt: skip
