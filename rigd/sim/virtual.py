"""The simulated rig in-process, on a simulated clock: fast and deterministic.

:class:`VirtualLink` is a link backend like the serial one (python-can's
virtual bus is the model): the runner cannot tell it from a port. The bytes it
carries are the exact wire bytes; only the transport and the clock differ.
"""

from __future__ import annotations

from collections.abc import Callable

from rigd.config import RigConfig
from rigd.core.clock import SimClock
from rigd.core.experiments import Experiment
from rigd.core.protocol import FrameType
from rigd.core.runner import Runner
from rigd.core.sink import MemorySink, Sink
from rigd.sim.device import SimDevice
from rigd.sim.faults import FaultPlan
from rigd.sim.timing import UsbDelivery, usb_pair

DEFAULT_LATENCY_NS = 200_000  # one way, USB-CDC-like


class VirtualLink:
    """The device's bytes a fixed ``latency_ns`` each way, or with the device's
    ``[sim.timing] transport = "usb"``, as USB-CDC delivers them (rigd.sim.timing)."""

    def __init__(self, device: SimDevice, clock: SimClock, latency_ns: int = DEFAULT_LATENCY_NS):
        self.device = device
        self.clock = clock
        self.latency_ns = latency_ns
        self._usb: tuple[UsbDelivery, UsbDelivery] | None = usb_pair(device.cfg)
        self._inflight: list[tuple[int, bytes]] = []
        self.bytes_rx = 0
        self.bytes_tx = 0

    @property
    def up(self) -> bool:
        return not self.device.closed

    def take_rx(self) -> list[tuple[int, bytes]]:
        """Everything the device sent that has arrived by now, with arrival times."""
        now = self.clock.now_ns()
        if self._usb is None:
            lat = self.latency_ns
            self._inflight.extend((t + lat, b) for t, b in self.device.advance(now - lat))
        else:
            up = self._usb[0]
            self._inflight.extend((up.arrival_ns(t), b) for t, b in self.device.advance(now))
        ready = [c for c in self._inflight if c[0] <= now]
        self._inflight = [c for c in self._inflight if c[0] > now]
        self.bytes_rx += sum(len(b) for _, b in ready)
        return ready

    def send(self, data: bytes) -> None:
        if not self.up:
            return
        now = self.clock.now_ns()
        if self._usb is None:
            t, lat = now + self.latency_ns, self.latency_ns
            self._inflight.extend((ts + lat, b) for ts, b in self.device.advance(t))
        else:
            up, down = self._usb
            t = down.arrival_ns(now)
            self._inflight.extend((up.arrival_ns(ts), b) for ts, b in self.device.advance(t))
        self.device.receive(data, t)
        self.bytes_tx += len(data)


def frame_type_of(cfg: RigConfig) -> FrameType:
    return FrameType.orientation(cfg.serial.frame_type)


class VirtualRig:
    """The daemon's runner against the simulated rig on a simulated clock, cycle by
    cycle: the one loop the simulated-clock runs share (``run_virtual``, the tests
    that steer a run between cycles). Each step is read → update → write at the
    clock's time, then the clock moves one period."""

    def __init__(
        self,
        cfg: RigConfig,
        duration_s: float | None = None,
        faults: FaultPlan | None = None,
        sink: Sink | None = None,
        experiment: Experiment | None = None,
        device: SimDevice | None = None,
        start_ns: int = 3_000_000,
    ) -> None:
        self.cfg = cfg
        self.clock = SimClock(start_ns)
        self.device = device or SimDevice(cfg.sim, frame_type_of(cfg), faults)
        self.link = VirtualLink(self.device, self.clock)
        self.sink: Sink = sink if sink is not None else MemorySink()
        self.runner = Runner(cfg, self.sink, duration_s, experiment)

    def step(self) -> None:
        runner, link = self.runner, self.link
        link.send(runner.tick(self.clock.t_ns, 0, link.take_rx(), link.up))
        self.clock.advance(runner.period_ns)

    def run_for(self, seconds: float) -> None:
        """``seconds`` of cycles, fewer if the run finishes first."""
        for _ in range(round(seconds * self.cfg.loop.rate_hz)):
            if self.runner.finished:
                return
            self.step()

    def run(self, each_cycle: Callable[[SimDevice], None] | None = None) -> Runner:
        """To the run's end, then its last stats and end event; the sink closed."""
        runner = self.runner
        while not runner.finished:
            self.step()
            if each_cycle is not None:
                each_cycle(self.device)
        runner.finish(self.clock.t_ns - runner.period_ns)
        self.sink.close()
        return runner


def run_virtual(
    cfg: RigConfig,
    duration_s: float | None,
    faults: FaultPlan | None = None,
    sink: Sink | None = None,
    start_ns: int = 3_000_000,
    experiment: Experiment | None = None,
    each_cycle: Callable[[SimDevice], None] | None = None,
) -> tuple[Runner, SimDevice]:
    """Run the daemon's runner against the simulated rig for ``duration_s``;
    ``each_cycle`` sees the device (its true plant state) after every cycle."""
    rig = VirtualRig(cfg, duration_s, faults, sink, experiment, start_ns=start_ns)
    return rig.run(each_cycle), rig.device
