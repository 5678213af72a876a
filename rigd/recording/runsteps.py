"""Which cycles of a run are which step's response, and which are a push while
holding: the one segmentation that both the log's own run summary (written as
the run is logged, :mod:`.digest`) and ``rigd replay`` (rigd.replay.summary)
use, so that the two always report the same steps.

A step starts at the record of the cycle whose setpoint event set a new target
at least :data:`MIN_STEP_RAD` from the angle then, and ends when the beam lands
or is lost, when a disturbance of its hold begins (rigd.recording.disturbances),
or at the next step. Pure; feed it the records in log order.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from rigd.recording.disturbances import DisturbanceTracker
from rigd.recording.steps import StepTracker

if TYPE_CHECKING:  # the record types: pydantic's import is 0.1 s of `rigd runs`
    from rigd.core.records import CycleRecord, SetpointEvent

MIN_STEP_RAD = math.radians(0.5)


class StepSegmenter:
    def __init__(self) -> None:
        self.steps: list[dict[str, Any]] = []  # each closed step's metrics
        self.current: StepTracker | None = None
        self._last_step: StepTracker | None = None  # the step that reached the hold
        self._last: CycleRecord | None = None
        self._disturbances = DisturbanceTracker()

    def cycle(self, c: CycleRecord) -> bool:
        """One cycle's record; True when its angle joined the open step."""
        self._last = c
        t, state, theta, sp = c["t"], c["state"], c["theta"], c["setpoint"]
        step = self.current if self.current is not None else self._last_step
        # the setpoint is logged to 6 digits, the step's target exact
        reached = step is not None and sp is not None and abs(step.target - sp) < 1e-5
        size = step.y_final if reached and step is not None else None
        pushed = self._disturbances.add(t, theta, sp, state == "RUN", size)
        if self.current is None:
            return False
        if state in ("RUN", "LANDING") and theta is not None and not pushed:
            self.current.add(t, theta)
            return True
        self._close_step()  # landed, lost, or its hold disturbed: the response is over
        return False

    def setpoint(self, ev: SetpointEvent) -> bool:
        """A new target (the event follows the record of the cycle it happened in);
        True when it started a step, whose first sample is that cycle's angle."""
        self._close_step()
        last = self._last
        if last is None or last["theta"] is None:
            return False
        if abs(ev["target"] - last["theta"]) < MIN_STEP_RAD:
            return False
        self.current = StepTracker(
            last["t"], last["theta"], ev["target"], landing=last["state"] == "LANDING"
        )
        self.current.add(last["t"], last["theta"])
        return True

    def close(self) -> list[dict[str, Any]]:
        """The end of the log: the open step closed; the disturbances found."""
        self._close_step()
        self._disturbances.close()
        return self._disturbances.found

    def _close_step(self) -> None:
        if self.current is not None:
            self.steps.append(self.current.metrics())
            self._last_step, self.current = self.current, None
