"""`rigd ctl`: the control socket's requests, what they do to a run, and the server.

The language (:mod:`rigd.service.ctl_requests`) is tested pure; its commands against the
runner and the simulated rig on a simulated clock; the server in an event loop
of the test's own; and the whole of it end to end: the real daemon against
`rigd sim` over a pty, steered by the real `rigd ctl`.
"""

from __future__ import annotations

import asyncio
import json
import math
import socket
import stat
import subprocess
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from ptykit import RIGD, Daemon, ctl, device, first, sim, watch
from rich.console import Console

from logcheck import only_log, read_log
from rigd.cli.watchview import render
from rigd.config import RigConfig, StepConfig
from rigd.core.clock import SimClock
from rigd.core.experiments import FreeSwing
from rigd.core.requests import (
    MAX_PROFILE_STEPS,
    MAX_REQUEST_BYTES,
    LandRequest,
    ProfileRequest,
    RequestError,
    SetpointRequest,
    StatusRequest,
    StopRequest,
    WatchRequest,
    parse_request,
)
from rigd.core.runner import Runner
from rigd.core.safety import State
from rigd.core.setpoint import RemoteSetpoint
from rigd.core.sink import MemorySink
from rigd.service.ctl_requests import apply
from rigd.service.ctl_socket import CtlError, CtlServer, _Bucket
from rigd.sim.faults import FaultPlan
from rigd.sim.virtual import VirtualRig

# -- the language ---------------------------------------------------------------------

GOOD = [
    (b'{"cmd": "status"}\n', StatusRequest),
    (b'{"cmd": "watch"}', WatchRequest),
    (b'{"cmd": "watch", "hz": 2}', WatchRequest),
    (b'{"cmd": "setpoint", "deg": 60}', SetpointRequest),
    (b'{"cmd": "profile", "steps": [{"t_s": 0, "setpoint_deg": 45}]}', ProfileRequest),
    (b'{"cmd": "land"}', LandRequest),
    (b'{"cmd": "stop"}', StopRequest),
]


@pytest.mark.parametrize(("line", "kind"), GOOD)
def test_each_command_parses(line: bytes, kind: type) -> None:
    """Each of the six commands parses to its request."""
    assert isinstance(parse_request(line), kind)


BAD = [
    (b"status", "Invalid JSON"),
    (b"[1, 2]", "object"),
    (b"{}", "cmd: must be one of"),
    (b'{"cmd": "arm"}', "cmd: must be one of"),
    (b'{"cmd": "set", "key": "control.kp"}', "cmd: must be one of"),
    (b'{"cmd": "status", "x": 1}', "x: Extra inputs"),
    (b'{"cmd": "setpoint"}', "deg: Field required"),
    (b'{"cmd": "setpoint", "deg": "sixty"}', "deg: Input should be a valid number"),
    (b'{"cmd": "setpoint", "deg": NaN}', "deg"),
    (b'{"cmd": "watch", "hz": 1000}', "hz: Input should be less than or equal to 50"),
    (b'{"cmd": "profile", "steps": []}', "steps: List should have at least 1 item"),
    (
        b'{"cmd": "profile", "steps": [{"t_s": 5, "setpoint_deg": 45},'
        b' {"t_s": 1, "setpoint_deg": 60}]}',
        "time order",
    ),
    (b'{"cmd": "profile", "steps": [{"t_s": -1, "setpoint_deg": 45}]}', "steps.0.t_s"),
    (b"\xff\xfe", "Invalid JSON"),
    (b'{"cmd": "status", "pad": "' + b"x" * MAX_REQUEST_BYTES + b'"}', "longer than"),
]


@pytest.mark.parametrize(("line", "says"), BAD)
def test_bad_requests_are_refused_with_one_line_saying_why(line: bytes, says: str) -> None:
    """A malformed, unknown, out-of-range or oversized request raises RequestError
    with one line naming what is wrong."""
    with pytest.raises(RequestError) as exc:
        parse_request(line)
    assert says in str(exc.value) and "\n" not in str(exc.value)


def test_a_profile_has_at_most_its_step_bound() -> None:
    """A profile of more than MAX_PROFILE_STEPS steps is refused."""
    steps = [{"t_s": k, "setpoint_deg": 45} for k in range(MAX_PROFILE_STEPS + 1)]
    with pytest.raises(RequestError, match="at most"):
        parse_request(json.dumps({"cmd": "profile", "steps": steps}).encode())


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_any_bytes_parse_or_are_refused(line: bytes) -> None:
    """Arbitrary bytes: a request, or RequestError; never another exception."""
    with suppress(RequestError):
        parse_request(line)


JSON = st.recursive(
    st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=10),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=12,
)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(["status", "watch", "setpoint", "profile", "land", "stop", "x"]), JSON)
def test_any_json_arguments_parse_or_are_refused(cmd: str, args: Any) -> None:
    """A known (or unknown) command with arbitrary JSON arguments: a request, or
    RequestError; never another exception."""
    body = {"cmd": cmd, **args} if isinstance(args, dict) else {"cmd": cmd, "deg": args}
    with suppress(RequestError):
        parse_request(json.dumps(body).encode())


def test_remote_profile_holds_the_earlier_setpoint_until_its_first_step() -> None:
    """A profile is timed from its arrival; before its first step the angle asked
    before it still holds, and after its last step the last one does."""
    remote = RemoteSetpoint()
    assert remote.target_rad(0) is None
    remote.hold(50.0)
    steps = [StepConfig(t_s=2.0, setpoint_deg=70.0), StepConfig(t_s=4.0, setpoint_deg=80.0)]
    remote.follow(steps, t0_ns=10 * 10**9)
    at = [remote.target_rad(round(t * 1e9)) for t in (10.0, 11.9, 12.0, 13.9, 14.0, 99.0)]
    assert at == pytest.approx([math.radians(d) for d in (50, 50, 70, 70, 80, 80)])


def test_the_rate_bound_makes_a_fast_sender_wait() -> None:
    """A client may send a second's worth of requests at once; then one every
    1/rate seconds (on the injected clock)."""
    bucket = _Bucket(10.0, 0)
    waits = [bucket.wait_s(0) for _ in range(12)]
    assert waits[:10] == [0.0] * 10 and waits[10] == pytest.approx(0.1)
    assert waits[11] == pytest.approx(0.2)
    assert _Bucket(10.0, 0).wait_s(5 * 10**9) == 0.0


# -- what the commands do to a run (simulated rig, simulated clock) -----------------------


class VirtualRun:
    """The daemon's runner against the simulated rig, cycle by cycle."""

    def __init__(
        self,
        cfg: RigConfig | None = None,
        experiment: FreeSwing | None = None,
        faults: FaultPlan | None = None,
    ) -> None:
        self.cfg = cfg or RigConfig()
        self.sink = MemorySink()
        self.rig = VirtualRig(self.cfg, None, faults, self.sink, experiment)
        self.clock, self.runner = self.rig.clock, self.rig.runner

    def ask(self, line: str) -> dict[str, Any]:
        return apply(self.runner, parse_request(line.encode()), self.clock.t_ns)

    def run_for(self, seconds: float) -> None:
        self.rig.run_for(seconds)

    def until(self, state: State, limit_s: float = 20.0) -> None:
        for _ in range(round(limit_s * 10)):
            if self.runner.state is state:
                return
            self.run_for(0.1)
        raise AssertionError(f"never reached {state}: in {self.runner.state}")

    def theta_deg(self) -> float:
        return math.degrees(self.runner.cycle.snapshot.theta_rad)


def test_setpoint_moves_the_beam_and_is_logged_for_replay() -> None:
    """`setpoint 60` while holding 90°: the beam settles at 60° ±1°, the target is
    logged as a cycle input (so replay feeds it back) and the command as a `ctl`
    event."""
    v = VirtualRun()
    v.until(State.RUN)
    v.run_for(3.0)
    assert v.ask('{"cmd": "setpoint", "deg": 60}') == {"ok": True, "setpoint_deg": 60.0}
    v.run_for(4.0)
    assert abs(v.theta_deg() - 60.0) < 1.0
    inputs = [e for e in v.sink.events if e["kind"] == "input"]
    assert inputs[-1]["target_rad"] == pytest.approx(math.radians(60.0))
    assert [e["cmd"] for e in v.sink.events if e["kind"] == "ctl"] == ["setpoint"]


def test_a_profile_steps_through_its_angles_from_its_arrival() -> None:
    """`profile` [0 s: 70°, 3 s: 110°] sent while holding: 70° at 2.5 s after it, 110°
    at 6 s."""
    v = VirtualRun()
    v.until(State.RUN)
    steps = [{"t_s": 0.0, "setpoint_deg": 70.0}, {"t_s": 3.0, "setpoint_deg": 110.0}]
    assert v.ask(json.dumps({"cmd": "profile", "steps": steps}))["steps"] == 2
    v.run_for(2.5)
    assert abs(v.theta_deg() - 70.0) < 1.5
    v.run_for(3.5)
    assert abs(v.theta_deg() - 110.0) < 1.5


@pytest.mark.parametrize("deg", [-5.0, 151.0, 175.0])
def test_a_setpoint_outside_the_bounds_is_refused_and_changes_nothing(deg: float) -> None:
    """Angles outside [ctl.setpoint_min_deg, ctl.setpoint_max_deg] (or at the
    over-angle limit) are refused; the hold goes on at 90°."""
    v = VirtualRun()
    v.until(State.RUN)
    with pytest.raises(RequestError, match="outside"):
        v.ask(json.dumps({"cmd": "setpoint", "deg": deg}))
    v.run_for(3.0)
    assert abs(v.theta_deg() - 90.0) < 1.0
    assert v.runner.remote.target_rad(v.clock.t_ns) is None


def test_the_upper_bound_stays_below_the_over_angle_fault() -> None:
    """With ctl.setpoint_max_deg above safety.max_angle_deg, the over-angle limit
    still bounds a remote setpoint."""
    cfg = RigConfig.model_validate({"ctl": {"setpoint_max_deg": 179.0}})
    v = VirtualRun(cfg)
    with pytest.raises(RequestError, match=r"\[0, 169\]"):
        v.ask('{"cmd": "setpoint", "deg": 170}')


def test_land_lands_then_the_run_stays_up_disarmed_until_stop() -> None:
    """`land`: LANDING, then DONE, disarmed; the run is not finished (the daemon
    stays up and logs) until `stop`; a setpoint is refused once landing."""
    v = VirtualRun()
    v.until(State.RUN)
    v.ask('{"cmd": "land"}')
    v.until(State.DONE)
    v.run_for(5.0)
    assert not v.runner.finished and not v.runner.stopping
    assert v.runner.cycle.record()["arm"] is False
    with pytest.raises(RequestError, match="DONE"):
        v.ask('{"cmd": "setpoint", "deg": 60}')
    v.ask('{"cmd": "stop"}')
    assert v.runner.stopping
    v.run_for(0.01)
    assert v.runner.finished and v.runner.exit_code == 0


def test_stop_while_holding_lands_before_ending() -> None:
    """`stop` while holding is a landing (never the immediate disarm of a second
    signal), then the end of the run."""
    v = VirtualRun()
    v.until(State.RUN)
    v.ask('{"cmd": "stop"}')
    v.run_for(0.1)
    assert v.runner.state is State.LANDING
    v.until(State.DONE)
    v.run_for(0.01)
    assert v.runner.finished and v.runner.stop_reason == "ctl stop"


def test_a_signal_after_ctl_land_does_not_cut_a_landing_short() -> None:
    """SIGTERM during a `land` landing ends the run after it, not with an instant
    disarm: only a second signal escalates."""
    v = VirtualRun()
    v.until(State.RUN)
    v.ask('{"cmd": "land"}')
    v.run_for(0.1)
    v.runner.request_stop("SIGTERM")
    v.run_for(0.1)
    assert v.runner.state is State.LANDING
    v.runner.request_stop("SIGTERM")
    v.run_for(0.02)
    assert v.runner.state is State.DONE


def test_nothing_to_steer_in_fault_and_land_is_refused() -> None:
    """In FAULT: setpoint and land are refused (the motor is already off); status
    names the fault; stop ends the run."""
    v = VirtualRun(faults=FaultPlan(stop_at_s=8.0))  # the frames stop: FAULT(stale)
    v.until(State.FAULT)
    status = v.ask('{"cmd": "status"}')["status"]
    assert status["state"] == "FAULT" and status["fault"]["code"] == "stale"
    for line in ('{"cmd": "setpoint", "deg": 60}', '{"cmd": "land"}'):
        with pytest.raises(RequestError, match="FAULT"):
            v.ask(line)
    v.ask('{"cmd": "stop"}')
    v.run_for(0.01)
    assert v.runner.finished and v.runner.exit_code == 3


def test_an_experiment_owns_the_setpoint() -> None:
    """While an experiment runs, a remote setpoint is refused."""
    v = VirtualRun(experiment=FreeSwing())
    with pytest.raises(RequestError, match="experiment"):
        v.ask('{"cmd": "setpoint", "deg": 60}')


# -- the server, in the test's own event loop ------------------------------------------


@contextmanager
def short_dir() -> Iterator[Path]:
    """A directory with a short path: a Unix socket's path has at most 107 bytes."""
    with tempfile.TemporaryDirectory(prefix="rigd-") as where:
        yield Path(where)


async def _served(cfg: RigConfig, path: Path, body: Any) -> Any:
    runner = Runner(cfg, MemorySink())
    server = CtlServer(runner, path, SimClock())
    await server.start()
    try:
        return await body(server)
    finally:
        await server.close()


def test_a_barrage_is_answered_one_request_per_loop_pass() -> None:
    """500 bad requests in one write each get an error reply, in order, and the
    event loop makes a pass between any two (its timer and port callbacks, the
    cycle's, run in between), so a barrage cannot hold the loop."""
    cfg = RigConfig.model_validate({"ctl": {"requests_per_s": 10_000}})
    n = 500
    passes = 0

    async def body(server: CtlServer) -> None:
        nonlocal passes
        loop = asyncio.get_running_loop()

        def tick() -> None:
            nonlocal passes
            passes += 1
            loop.call_soon(tick)

        reader, writer = await asyncio.open_unix_connection(str(server.path))
        writer.write(b"".join(b'{"cmd": "setpoint", "deg": "x%d"}\n' % k for k in range(n)))
        loop.call_soon(tick)
        start = passes
        replies = [json.loads(await reader.readline()) for _ in range(n)]
        assert all(not r["ok"] and "deg" in r["error"] for r in replies)
        assert passes - start >= n
        assert server.rejected == n
        writer.close()

    with short_dir() as where:
        asyncio.run(_served(cfg, where / "c.sock", body))


def test_while_cycles_run_a_request_waits_for_the_slack_after_one() -> None:
    """While cycles run, a request is answered right after the next cycle (when
    the next deadline is furthest away), never in between."""

    async def body(server: CtlServer) -> None:
        clock = server.clock
        assert isinstance(clock, SimClock)

        def cycle() -> None:
            for hook in server.runner.after_cycle:
                hook(clock.t_ns, 0)

        cycle()
        reader, writer = await asyncio.open_unix_connection(str(server.path))
        writer.write(b'{"cmd": "status"}\n')
        reply = asyncio.ensure_future(reader.readline())
        parked = asyncio.ensure_future(server.waiting.wait())
        await asyncio.wait({reply, parked}, return_when=asyncio.FIRST_COMPLETED)
        assert parked.done() and not reply.done()  # read, then waiting for a cycle
        assert server.requests == 0
        clock.advance(server.runner.period_ns)
        cycle()
        assert json.loads(await reply)["ok"] and server.requests == 1
        writer.close()

    with short_dir() as where:
        asyncio.run(_served(RigConfig(), where / "c.sock", body))


def test_an_oversized_request_gets_an_error_and_the_connection_closes() -> None:
    """A line longer than MAX_REQUEST_BYTES: one error reply, then EOF; the server
    still serves the next client."""

    async def body(server: CtlServer) -> None:
        reader, writer = await asyncio.open_unix_connection(str(server.path))
        writer.write(b"x" * (MAX_REQUEST_BYTES + 10) + b"\n")
        reply = json.loads(await reader.readline())
        assert not reply["ok"] and "longer than" in reply["error"]
        assert await reader.read() == b""
        reader, writer = await asyncio.open_unix_connection(str(server.path))
        writer.write(b'{"cmd": "status"}\n')
        assert json.loads(await reader.readline())["status"]["state"] == "WAIT"
        writer.close()

    with short_dir() as where:
        asyncio.run(_served(RigConfig(), where / "c.sock", body))


def test_more_clients_than_the_bound_are_refused() -> None:
    """Past ctl.max_clients connections, a new one gets an error reply and EOF."""
    cfg = RigConfig.model_validate({"ctl": {"max_clients": 2}})

    async def body(server: CtlServer) -> None:
        held = []
        for _ in range(2):
            reader, writer = await asyncio.open_unix_connection(str(server.path))
            writer.write(b'{"cmd": "status"}\n')
            await reader.readline()  # connected and served
            held.append(writer)
        reader, writer = await asyncio.open_unix_connection(str(server.path))
        reply = json.loads(await reader.readline())
        assert not reply["ok"] and "too many" in reply["error"]
        assert await reader.read() == b""

    with short_dir() as where:
        asyncio.run(_served(cfg, where / "c.sock", body))


def test_the_socket_is_0660_and_a_live_one_is_not_taken_over() -> None:
    """The socket is born mode 0660; a second server on the path of a live one
    refuses to start; a stale socket file (a crash) is replaced."""

    async def body(server: CtlServer) -> None:
        assert stat.S_IMODE(server.path.stat().st_mode) == 0o660
        with pytest.raises(CtlError, match="another rigd"):
            await CtlServer(server.runner, server.path, SimClock()).start()

    with short_dir() as where:
        path = where / "c.sock"
        asyncio.run(_served(RigConfig(), path, body))
        assert not path.exists()
        stale = socket.socket(socket.AF_UNIX)
        stale.bind(str(path))  # bound, never listening: what a crash leaves
        stale.close()
        asyncio.run(_served(RigConfig(), path, _answers_status))


async def _answers_status(server: CtlServer) -> None:
    reader, writer = await asyncio.open_unix_connection(str(server.path))
    writer.write(b'{"cmd": "status"}\n')
    assert json.loads(await reader.readline())["ok"]
    writer.close()


# -- end to end: the daemon against `rigd sim`, steered by `rigd ctl` ---------------------


@pytest.mark.realtime
def test_ctl_steers_a_running_daemon_end_to_end(tmp_path: Path) -> None:
    """The daemon against `rigd sim`: `rigd ctl status`; `setpoint 60` moves the
    beam there; `setpoint 170` is refused; `land` lands and the daemon stays up,
    disarmed; `stop` ends it with exit 0; the log has the ctl commands, and
    `rigd replay --verify` re-executes the run exactly, remote setpoint included."""
    with short_dir() as where, device(sim()) as dev:
        sock = where / "rigd.sock"
        args = ["--port", dev.port, "--log-dir", str(tmp_path), "--raw", "--ctl-socket", str(sock)]
        with Daemon(args) as daemon:
            daemon.wait_for(lambda rec: rec.get("event") == "ctl listening")
            status = json.loads(ctl(sock, "status").stdout)
            assert status["state"] in {s.value for s in State}
            stream = watch(sock)
            first(stream, lambda s: s["state"] == "RUN")
            assert ctl(sock, "setpoint", "60").returncode == 0
            first(stream, lambda s: abs(s["theta_deg"] - 60.0) < 1.0)
            steps = tmp_path / "steps.toml"
            steps.write_text("profile = [{ t_s = 0.0, setpoint_deg = 75.0 }]\n")
            assert ctl(sock, "profile", str(steps)).returncode == 0
            first(stream, lambda s: abs(s["theta_deg"] - 75.0) < 1.0)
            lines = _watch_cli(sock, 3)
            assert [json.loads(line)["state"] for line in lines] == ["RUN"] * 3
            refused = ctl(sock, "setpoint", "170")
            assert refused.returncode == 1 and "outside" in refused.stderr
            assert ctl(sock, "land").returncode == 0
            done = first(stream, lambda s: s["state"] == "DONE")
            later = first(stream, lambda s: s["cycles"] > done["cycles"] + 1000)
            assert later["state"] == "DONE" and later["arm"] is False
            assert daemon.proc.poll() is None
            assert ctl(sock, "stop").returncode == 0
            assert daemon.wait() == 0
    log = read_log(only_log(tmp_path))
    commands = [e["cmd"] for e in log.events if e["kind"] == "ctl"]
    assert commands == ["setpoint", "profile", "land", "stop"]
    verify = subprocess.run(
        [*RIGD, "replay", "--verify", str(only_log(tmp_path))], capture_output=True, text=True
    )
    assert verify.returncode == 0, verify.stdout[-2000:] + verify.stderr[-2000:]


def _watch_cli(sock: Path, n: int) -> list[str]:
    """The first ``n`` lines of `rigd ctl watch` (JSON lines: its stdout is a pipe)."""
    proc = subprocess.Popen(
        [*RIGD, "ctl", "--socket", str(sock), "watch"], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None
    lines = [proc.stdout.readline() for _ in range(n)]
    proc.kill()
    proc.wait(10)
    return lines


def test_ctl_without_a_daemon_says_so() -> None:
    """No daemon on the socket: exit 1 and one line saying where it looked."""
    with short_dir() as where:
        r = ctl(where / "none.sock", "status")
    assert r.returncode == 1 and "none.sock" in r.stderr and "is rigd running" in r.stderr
    assert len(r.stderr.splitlines()) == 1


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("profile = [", "TOML syntax error"),
        ("steps = []", "profile: Input should be a valid list"),
        ("profile = [{ t_s = 0.0 }]", "profile.0.setpoint_deg: Field required"),
        ("profile = [{ t_s = 0.0, setpoint_deg = 200.0 }]", "profile.0.setpoint_deg"),
    ],
)
def test_a_bad_profile_file_is_refused_before_connecting(
    tmp_path: Path, text: str, says: str
) -> None:
    """A profile file that does not parse or validate: exit 2, one line naming the
    file and the key, and no connection attempted (there is no daemon here)."""
    bad = tmp_path / "steps.toml"
    bad.write_text(text)
    r = ctl(tmp_path / "none.sock", "profile", str(bad))
    assert r.returncode == 2 and says in r.stderr and str(bad) in r.stderr, r.stderr
    assert len(r.stderr.splitlines()) == 1


def test_the_watch_view_shows_the_rig_at_a_glance() -> None:
    """The terminal view has the state, the angle against the setpoint, the
    throttle, the frame age, the lateness and, in FAULT, its reason."""
    status = {
        "state": "FAULT",
        "theta_deg": 14.25,
        "setpoint_deg": None,
        "target_deg": None,
        "u": 0.0,
        "arm": False,
        "frame_age_ms": 130.5,
        "late_us": 61.0,
        "cycles": 9000,
        "missed_deadlines": 2,
        "fault": {"code": "stale", "message": "no frame for 100 ms", "values": {}},
    }
    console = Console(record=True, width=80)
    console.print(render(status))
    text = console.export_text()
    for part in ("FAULT", "14.2°", "0.000", "disarmed", "130.5 ms", "61 µs", "missed 2"):
        assert part in text, part
    assert "stale: no frame for 100 ms" in text


@pytest.mark.realtime
def test_a_barrage_of_bad_requests_does_not_disturb_the_hold(tmp_path: Path) -> None:
    """While holding, 3 clients send 2 000 bad requests each (bad JSON, unknown
    commands, out-of-range angles, oversized lines): every one gets an error
    reply, the status stream keeps flowing, the beam holds 90° ±1° and nothing
    faults. (How much the lateness moves is measured in bench/ctl_barrage.py.)"""
    cfg = tmp_path / "rig.toml"
    cfg.write_text('[serial]\nport = "sim"\n[ctl]\nrequests_per_s = 5000.0\n')
    kinds = [b"nope\n", b'{"cmd": "arm"}\n', b'{"cmd": "setpoint", "deg": 999}\n', b"[]\n"]
    with short_dir() as where, device(sim()) as dev:
        sock = where / "rigd.sock"
        args = ["--config", str(cfg), "--port", dev.port, "--log-dir", str(tmp_path / "logs")]
        with Daemon([*args, "--ctl-socket", str(sock)]) as daemon:
            daemon.wait_for(lambda rec: rec.get("event") == "ctl listening")
            stream = watch(sock)
            start = first(stream, lambda s: s["state"] == "RUN" and s["t"] > 8.0, within=600)
            replies = _barrage(sock, [kinds[k % 4] for k in range(2000)], clients=3)
            assert replies == [(2000, 0)] * 3
            after = [next(stream) for _ in range(20)]
            assert all(abs(s["theta_deg"] - 90.0) < 1.0 for s in after)
            assert after[-1]["state"] == "RUN" and after[-1]["t"] > start["t"]
            oversized = _barrage(sock, [b"y" * (MAX_REQUEST_BYTES + 1) + b"\n"], clients=1)
            assert oversized == [(1, 0)]
            assert ctl(sock, "stop").returncode == 0
            assert daemon.wait() == 0
    log = read_log(only_log(tmp_path / "logs"))
    assert not log.faults()
    run = [c for c in log.cycles if c["state"] == "RUN" and c["t"] > start["t"]]
    assert max(abs(math.degrees(c["theta"]) - 90.0) for c in run) < 1.0


def _barrage(sock: Path, lines: list[bytes], clients: int) -> list[tuple[int, int]]:
    """Send ``lines`` on each of ``clients`` connections at once; per client, the
    number of error replies and of other replies."""

    async def one() -> tuple[int, int]:
        reader, writer = await asyncio.open_unix_connection(str(sock))
        writer.write(b"".join(lines))
        errors = others = 0
        for _ in lines:
            reply = json.loads(await reader.readline())
            errors, others = (errors + 1, others) if not reply["ok"] else (errors, others + 1)
        writer.close()
        return errors, others

    async def all_of() -> list[tuple[int, int]]:
        return list(await asyncio.gather(*(one() for _ in range(clients))))

    return asyncio.run(all_of())
