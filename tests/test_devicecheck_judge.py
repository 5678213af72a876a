"""The device check's watchdog verdict, from recordings made up here: the time
the host itself added (its frames' delay over its floor) is taken out, and only
that, so a busy bench PC does not fail a correct device, nor pass a slow one."""

from __future__ import annotations

from rigd.core.protocol import STATUS_WATCHDOG, FrameType, Orientation, Status
from rigd.devicecheck import checks
from rigd.devicecheck.session import Recording

FRAME_S = 0.005  # 200 Hz
DELAY_S = 0.001  # the floor of host − MCU time (transport), the clocks' offset 0
STATUS_PERIOD_S = 0.05
LAST_CMD_S = 2.0
IDENTITY = (127, 0, 0, 0, 127, 0, 0, 0, 127)


def recording(off_sent_s: float, host_late_s: float) -> tuple[Recording, int]:
    """Frames every 5 ms on the MCU's clock, each read DELAY_S after it left, except
    that from the STATUS saying "off" (sent at ``off_sent_s``) on, the host reads
    ``host_late_s`` late: that STATUS and every frame it has not yet caught up on."""
    rec = Recording()
    read_at = off_sent_s + DELAY_S + host_late_s
    off_index = -1
    for k in range(round(3.0 / FRAME_S)):
        t = k * FRAME_S
        if off_index < 0 and t >= off_sent_s - 1e-9:
            rec.status.append((read_at, Status(0, STATUS_WATCHDOG, 0)))
            rec.status_frames_before.append(len(rec.frames))
            off_index = len(rec.status) - 1
        host = t + DELAY_S if off_index < 0 else max(read_at, t + DELAY_S)
        frame = Orientation(k & 0xFF, round(t * 1e6), IDENTITY, FrameType.ORIENT8)
        rec.frames.append((host, frame))
    return rec, off_index


def verdict(off_sent_s: float, host_late_s: float) -> checks.Check:
    rec, off = recording(off_sent_s, host_late_s)
    late = checks.host_lateness_s(rec, LAST_CMD_S, off)
    return checks.watchdog(LAST_CMD_S, rec.status[off][0], STATUS_PERIOD_S, late)


def test_a_host_that_read_late_is_not_the_devices_fault() -> None:
    """The device said "off" 150 ms after the last command (its bound is 155 ms);
    the host read it 200 ms late. Judged on the wire alone it failed at 351 ms."""
    check = verdict(LAST_CMD_S + 0.150, 0.200)
    assert check.passed, check
    assert check.figure.startswith("351 ms (151 ms less the host's 200)"), check.figure


def test_a_slow_device_fails_however_late_the_host_was() -> None:
    """A device 200 ms to cut the motor fails, read on time or 200 ms late: only
    what the host added is taken out."""
    assert not verdict(LAST_CMD_S + 0.200, 0.0).passed
    assert not verdict(LAST_CMD_S + 0.200, 0.200).passed


def test_on_time_the_figure_is_the_wire_time() -> None:
    check = verdict(LAST_CMD_S + 0.120, 0.0)
    assert check.passed and check.figure == "121 ms", check


def test_without_the_status_there_is_nothing_to_judge() -> None:
    check = checks.watchdog(LAST_CMD_S, None, STATUS_PERIOD_S)
    assert not check.passed and check.figure == "never (1 s)"
