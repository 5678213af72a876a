"""The device check, phase by phase, with the propeller off: it listens, walks
the device rules of docs/protocol.md at 3 % throttle (never over 5 %), and
listens again, so that the MCU clock's drift is read over the whole check."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

from rigd.core.protocol import Status
from rigd.devicecheck import checks
from rigd.devicecheck import rate as rate_checks
from rigd.devicecheck.checks import Check
from rigd.devicecheck.session import Session

LOW = 300  # 3 %: enough to see the throttle echoed, not enough to fly
# Each listen is the disarmed heartbeat. The drift is read off the floor of the
# frames' delay from the first listen to the last, and a floor that wanders by W
# misreads it by up to 2 W over the span: beside two busy processes, with one 5 s
# listen (7 s of frames) a +200 ppm clock read 189-226 ppm, with two of 10 s (22 s)
# 197-210 (bench/devicecheck_load.py). A user waits about 23 s for the whole check.
LISTEN_S = 10.0
CLOCK_LISTEN_S = 10.0
MAX_WAIT_S = 1.0


def _armed(s: Status) -> bool:
    return s.armed


def _off(s: Status) -> bool:
    return not s.armed or s.throttle_applied == 0


def run(session: Session, progress: Callable[[str], None] = lambda _: None) -> list[Check]:
    """Every phase in turn; the checks in the order of the table."""
    rec = session.rec
    progress("listening (disarmed heartbeat)")
    t0 = session.mark("listen")
    session.run(LISTEN_S)
    rate, status_period = checks.status_rate(rec, t0, t0 + LISTEN_S)
    out = [rate]
    progress("ARM with a throttle after a disarm")
    out.append(_refused(session, "ARM at 3 % while disarmed is refused"))
    out += _arm_and_echo(session, "ARM at throttle 0 is accepted")
    progress("the watchdog")
    at_watchdog = len(out)
    trial = _watchdog(session)
    out.append(trial.flag)
    out.append(_refused(session, "after the watchdog, a throttle without re-arm is ignored"))
    out += _arm_and_echo(session, "re-arm at throttle 0 after the watchdog")
    progress("ARM clear")
    out.append(_disarm(session))
    progress("the MCU clock (listening again; swing the beam by hand now, for the rate)")
    session.mark("clock")
    session.run(CLOCK_LISTEN_S)
    out += checks.frame_timing(rec)
    out += rate_checks.checks(rec, t0 + LISTEN_S)
    out += checks.link_integrity(rec, session.decoder.stats)
    out.append(checks.status_consistent(rec))
    out.append(checks.device_overruns(rec))
    # judged last: the frame that followed the trip's STATUS has been read by now
    last_cmd, off = trial.last_command_s, trial.off_index
    off_at = rec.status[off][0] if off is not None else None
    late = checks.host_lateness_s(rec, last_cmd, off) if off is not None else 0.0
    out.insert(at_watchdog, checks.watchdog(last_cmd, off_at, status_period, late))
    return out


def _refused(session: Session, name: str) -> Check:
    """ARM at 3 % for half a second, while disarmed: the device must not arm."""
    t = session.mark(name)
    session.run(0.5, LOW, arm=True)
    return checks.never_armed(name, session.rec.status_since(t + 0.05))


class _WatchdogTrial(NamedTuple):
    last_command_s: float
    off_index: int | None  # the STATUS that said the motor is off (None: none came)
    flag: Check  # the watchdog flag's check


def _watchdog(session: Session) -> _WatchdogTrial:
    """Armed at 3 %, the commands stop: until a STATUS says the motor is off. Its
    time is judged after the last listen (the frame after that STATUS is read by
    then); the flag's check now."""
    rec = session.rec
    session.mark("watchdog")
    last_cmd = rec.sent[-1][0]
    cut = session.run(MAX_WAIT_S, send=False, until=_off)
    after = [k for k, (t, _) in enumerate(rec.status) if t >= last_cmd]
    off = next((k for k in after if _off(rec.status[k][1])), None) if cut else None
    flagged = any(rec.status[k][1].watchdog for k in after)
    flag = Check("watchdog flag in STATUS", "set" if flagged else "not set", "set", flagged)
    return _WatchdogTrial(last_cmd, off, flag)


def _disarm(session: Session) -> Check:
    """ARM clear: the motor is off in the next STATUS (the first may have left the
    device before the command arrived)."""
    t = session.mark("disarm")
    session.run(MAX_WAIT_S, 0, arm=False, until=_off)
    after = session.rec.status_since(t)
    k = next((k for k, (_, s) in enumerate(after) if _off(s)), None)
    figure = "never" if k is None else f"in STATUS #{k + 1} after"
    limit = "the next STATUS (or the one in flight)"
    return Check("ARM clear → motor off", figure, limit, k is not None and k <= 1)


def _arm_and_echo(session: Session, name: str) -> list[Check]:
    rec = session.rec
    t = session.mark("arm")
    armed = session.run(MAX_WAIT_S, 0, arm=True, until=_armed)
    first = next((tt for tt, s in rec.status_since(t) if s.armed), None)
    figure = f"armed after {(first - t) * 1e3:.0f} ms" if first is not None else "not armed"
    result = [Check(name, figure, f"armed within {MAX_WAIT_S:.0f} s", armed)]
    t = session.mark("echo")
    session.run(0.3, LOW, arm=True)
    late = rec.status_since(t + 0.1)
    applied = late[-1][1].throttle_applied if late else -1
    result.append(
        Check("applied throttle echoes the command", f"{applied}", f"{LOW}", applied == LOW)
    )
    return result
