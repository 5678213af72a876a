"""What a cycle depends on besides bytes and time: one definition, logged and replayed by name.

The Runner fills a :class:`RunInputs` each cycle from the stop requests, the
link, the fault latch, the operator's and the experiment's requests. When it
differs from the last cycle's, the whole of it is logged (an ``input`` event,
:meth:`RunInputs.event_fields`), and replay rebuilds it from that event
(:meth:`RunInputs.from_event`). Both walk its fields, so a field added here is
logged and replayed without another line anywhere; ``tests/test_inputs.py``
checks the round trip through the log's encoding.

Both types are immutable named tuples rather than frozen dataclasses: one of each
is made every cycle, and a frozen dataclass took twice as long to make and five
times as long to compare (5.0 and 1.1 µs against 2.6 and 0.2 µs here), a few per
cent of the cycle. rigd builds them by keyword only.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

STOP_NONE, STOP_LAND, STOP_KILL = 0, 1, 2


class RunInputs(NamedTuple):
    stop: int = STOP_NONE  # STOP_LAND: land, then disarm; STOP_KILL: disarm now
    link_up: bool = True
    link_error: str = ""  # why the link went down, when it did
    release: bool = False  # an experiment asks to cut the motor while holding
    target_rad: float | None = None  # the operator's or an experiment's setpoint (None: profile)
    target_rate_rad_s: float | None = None  # how fast to ramp to it (None: the config's)
    locked: str = ""  # the fault latch's cause: never arm (empty: no latch)
    # An experiment asks the beam to rest at 0°: motor idle but for braking a
    # swing's downswings, integrator cleared (rigd.core.restbrake)
    rest: bool = False
    # Gains to fly instead of the config's, for its mode (`rigd tune --fly`'s
    # candidate): a JSON object of [control] or [control.trajectory] keys; "" = the
    # config's. A string, so that the input event logs it as it is compared.
    gains: str = ""

    def event_fields(self) -> dict[str, Any]:
        """Every field by name, for the ``input`` event."""
        return self._asdict()

    @classmethod
    def from_event(cls, event: Mapping[str, Any]) -> RunInputs:
        """The inputs an ``input`` event logged; a field an older log lacks keeps
        its default (the value every cycle of that log had)."""
        return cls(**{name: event[name] for name in cls._fields if name in event})


class CycleInput(NamedTuple):
    t_ns: int  # cycle time, ns since the run started (injected clock)
    late_ns: int = 0  # how far behind its deadline the cycle began
    rx: Sequence[tuple[int, bytes]] = ()  # (arrival t_ns, chunk) since the last cycle
    run: RunInputs = RunInputs()
