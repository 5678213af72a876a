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

DEFAULT_LATENCY_NS = 200_000  # one way, USB-CDC-like


class VirtualLink:
    def __init__(self, device: SimDevice, clock: SimClock, latency_ns: int = DEFAULT_LATENCY_NS):
        self.device = device
        self.clock = clock
        self.latency_ns = latency_ns
        self._inflight: list[tuple[int, bytes]] = []
        self.bytes_rx = 0
        self.bytes_tx = 0

    @property
    def up(self) -> bool:
        return not self.device.closed

    def take_rx(self) -> list[tuple[int, bytes]]:
        """Everything the device sent that has arrived by now, with arrival times."""
        now = self.clock.now_ns()
        lat = self.latency_ns
        self._inflight.extend((t + lat, b) for t, b in self.device.advance(now - lat))
        ready = [c for c in self._inflight if c[0] <= now]
        self._inflight = [c for c in self._inflight if c[0] > now]
        self.bytes_rx += sum(len(b) for _, b in ready)
        return ready

    def send(self, data: bytes) -> None:
        if not self.up:
            return
        t = self.clock.now_ns() + self.latency_ns
        lat = self.latency_ns
        self._inflight.extend((ts + lat, b) for ts, b in self.device.advance(t))
        self.device.receive(data, t)
        self.bytes_tx += len(data)


def frame_type_of(cfg: RigConfig) -> FrameType:
    return FrameType.orientation(cfg.serial.frame_type)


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
    clock = SimClock(start_ns)
    device = SimDevice(cfg.sim, frame_type_of(cfg), faults)
    link = VirtualLink(device, clock)
    runner = Runner(cfg, sink if sink is not None else MemorySink(), duration_s, experiment)
    deadline = start_ns
    while not runner.finished:
        clock.t_ns = deadline
        tx = runner.tick(deadline, 0, link.take_rx(), link.up)
        link.send(tx)
        if each_cycle is not None:
            each_cycle(device)
        deadline += runner.period_ns
    runner.finish(deadline - runner.period_ns)
    runner.sink.close()
    return runner, device
