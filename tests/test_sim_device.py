"""The simulated MCU keeps the device rules of protocol v1."""

from __future__ import annotations

import math

from rigd.config import PlantConfig, RigConfig, SimConfig
from rigd.core.protocol import Decoder, FrameType, Orientation, Status, encode_command
from rigd.sim.device import SimDevice
from rigd.sim.plant import BeamPlant, PlantState

MS = 1_000_000


def device() -> SimDevice:
    return SimDevice(RigConfig().sim, FrameType.ORIENT8)


def statuses(chunks: list[tuple[int, bytes]]) -> list[Status]:
    dec = Decoder()
    return [f for _, c in chunks for f in dec.feed(c) if isinstance(f, Status)]


def drive(dev: SimDevice, until_ms: int, throttle: int, arm: bool, every_ms: int = 5):
    """Send a command every ``every_ms`` until ``until_ms``; return the device output."""
    out = []
    t = dev.t_ns // MS
    while t < until_ms:
        t += every_ms
        out += dev.advance(t * MS)
        dev.receive(encode_command(0, throttle, arm), t * MS)
    return out


def test_non_zero_throttle_is_ignored_until_the_rearm_handshake() -> None:
    """ARM with a throttle before ARM with throttle 0 does not start the motor."""
    dev = device()
    drive(dev, 50, 5000, True)
    assert not dev.armed and dev.counters.ignored_throttle > 0
    drive(dev, 60, 0, True)
    assert dev.armed
    drive(dev, 100, 5000, True)
    assert dev.throttle == 5000


def test_watchdog_cuts_the_motor_after_100_ms_without_commands() -> None:
    """No valid command for more than 100 ms: motor off, watchdog flag set, and a
    re-arm is needed before throttle is accepted again."""
    dev = device()
    drive(dev, 20, 0, True)
    drive(dev, 200, 3000, True)
    dev.advance(200 * MS + 100 * MS)
    assert dev.armed
    dev.advance(200 * MS + 102 * MS)
    assert not dev.armed and dev.watchdog_flag and dev.throttle == 0
    out = drive(dev, 400, 3000, True)
    assert not dev.armed
    assert statuses(out)[-1].watchdog


def test_disarm_command_stops_the_motor() -> None:
    """ARM clear turns the motor off at once."""
    dev = device()
    drive(dev, 20, 0, True)
    drive(dev, 40, 4000, True)
    drive(dev, 45, 4000, False)
    assert not dev.armed and dev.throttle == 0


def test_frame_and_status_rates() -> None:
    """ORIENT frames at frame_rate_hz and STATUS at ≥ 10 Hz."""
    dev = device()
    out = dev.advance(1000 * MS)
    dec = Decoder()
    frames = [f for _, c in out for f in dec.feed(c)]
    n_orient = sum(isinstance(f, Orientation) for f in frames)
    n_status = sum(isinstance(f, Status) for f in frames)
    assert n_orient == 200 and n_status >= 10


def test_free_swing_decays_with_the_seed_period() -> None:
    """Released from −39° the beam swings at the pendulum period of the seed's beam."""
    p = PlantConfig(motor_tau_s=0.0)
    plant = BeamPlant(p, PlantState(theta=math.radians(-39)))
    crossings, prev = [], plant.s.theta
    for k in range(1, 5000):
        th = plant.step(0.0, 0.001).theta
        if prev < 0 <= th:
            crossings.append(k * 0.001)
        prev = th
    period = (crossings[-1] - crossings[0]) / (len(crossings) - 1)
    small = 2 * math.pi * math.sqrt(p.j_kgm2 / (p.mass_kg * p.g_m_s2 * p.l_m_m))
    # a 39° swing is ≈ 3 % slower than the small-angle period
    assert 1.01 * small < period < 1.05 * small


def test_mounting_and_noise_are_seeded() -> None:
    """The same SimConfig gives the same bytes: runs are reproducible."""
    a = SimDevice(SimConfig(), FrameType.ORIENT8).advance(300 * MS)
    b = SimDevice(SimConfig(), FrameType.ORIENT8).advance(300 * MS)
    assert a == b


class SteppingClock:
    """Advances 1 ms per reading, and once jumps 300 ms: the simulator itself paused."""

    def __init__(self) -> None:
        self.t, self.reads = 0, 0

    def now_ns(self) -> int:
        self.reads += 1
        self.t += MS + (300 * MS if self.reads == 20 else 0)
        return self.t


def test_pty_rig_takes_its_own_pause_out_of_device_time() -> None:
    """A 300 ms gap in the simulator's own wake-ups is not lived by the device: its
    clock (so its beam and its watchdog) skips it. End to end, with SIGSTOP, in
    test_e2e_pty.py::test_whole_machine_stall_is_not_a_fault."""
    from rigd.sim.pty import PtyRig

    clock = SteppingClock()
    rig = PtyRig(device(), clock)
    iterations = iter(range(40))
    rig.serve(lambda: next(iterations, None) is None)
    assert 299 * MS <= rig.paused_ns < 310 * MS
    assert rig.device.t_ns <= clock.t - 299 * MS
