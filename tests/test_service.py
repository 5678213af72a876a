"""The service on the bench PC: systemd notifications, the fault latch, the unit.

The notification logic (:class:`rigd.service.supervisor.Supervisor`) is driven cycle by
cycle with hand-made frames; the daemon itself runs against `rigd sim` over a
pty with a fake ``$NOTIFY_SOCKET``, a datagram socket the test binds, as
systemd would.
"""

from __future__ import annotations

import itertools
import json
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from ptykit import RIGD, device, rigd, sim

from cyclekit import Driver
from logcheck import only_log, read_log
from rigd.core.protocol import STATUS_ARMED
from rigd.core.safety import State
from rigd.service import latch
from rigd.service.supervisor import Supervisor

ROOT = Path(__file__).resolve().parent.parent
WATCHDOG_NS = 200_000_000


def supervisor(d: Driver) -> Supervisor:
    return Supervisor(WATCHDOG_NS, 100_000_000, d.period_ns)


def messages_of(sup: Supervisor, d: Driver, late_ns: int = 0, stopping: bool = False) -> list[str]:
    return sup.after_cycle(d.cycle.snapshot, d.t_ns, late_ns, stopping)


# -- the notification logic -----------------------------------------------------------


def test_ready_once_valid_frames_arrived_while_disarmed() -> None:
    """No READY before a valid frame; READY=1 exactly once, in the first cycle with one."""
    d = Driver()
    sup = supervisor(d)
    for _ in range(3):
        d.tick()
        assert "READY=1" not in messages_of(sup, d)
    d.tick(d.pose_frame(0.0))
    assert "READY=1" in messages_of(sup, d)
    later: list[str] = []
    for _ in range(50):
        d.tick(d.pose_frame(0.0))
        later += messages_of(sup, d)
    assert "READY=1" not in later


def test_watchdog_at_half_the_interval_only_while_healthy() -> None:
    """WATCHDOG=1 every WatchdogSec/2 while holding on time; none in a late cycle,
    none once the frames are older than safety.stale_ms."""
    d = Driver()
    d.to_run()
    sup = supervisor(d)
    times = []
    for _ in range(200):  # 1 s at 200 Hz
        d.tick(d.pose_frame(d.theta), d.status(STATUS_ARMED))
        if "WATCHDOG=1" in messages_of(sup, d):
            times.append(d.t_ns)
    gaps = {b - a for a, b in itertools.pairwise(times)}
    assert len(times) == 10 and gaps == {WATCHDOG_NS // 2}
    d.tick(d.pose_frame(d.theta), d.status(STATUS_ARMED), dt_ns=WATCHDOG_NS, late_ns=WATCHDOG_NS)
    assert "WATCHDOG=1" not in messages_of(sup, d, late_ns=WATCHDOG_NS)
    for _ in range(60):  # no frames: stale after 100 ms, then FAULT
        d.tick(d.status(STATUS_ARMED))
        sent = "WATCHDOG=1" in messages_of(sup, d)
        assert not (sent and d.cycle.snapshot.frame_age_ns >= 100_000_000)
    assert d.state is State.FAULT
    for _ in range(60):
        d.tick(d.status(STATUS_ARMED))
        assert "WATCHDOG=1" not in messages_of(sup, d)


def test_status_on_each_state_change_and_once_a_second() -> None:
    """STATUS= in the cycle the state changes, and again at least once a second."""
    d = Driver()
    sup = supervisor(d)
    seen: list[tuple[str, str]] = []
    for _ in range(400):
        before = d.state
        d.tick(d.pose_frame(0.0))
        status = [m for m in messages_of(sup, d) if m.startswith("STATUS=")]
        if d.state is not before:
            assert status, f"no STATUS on {before} → {d.state}"
        seen += [(d.state.value, m) for m in status]
    assert any(m.startswith("STATUS=ARMING ") for _, m in seen)
    calibrate = [m for s, m in seen if s == "CALIBRATE"]
    assert calibrate[0] == "STATUS=CALIBRATE — u=0.00"  # no angle before calibration


def test_fault_status_names_the_fault_and_the_angle() -> None:
    """In FAULT the status line carries the fault's code and the beam angle."""
    d = Driver()
    d.to_run()
    sup = supervisor(d)
    for _ in range(30):
        d.tick(d.status(STATUS_ARMED))  # frames stop: FAULT(stale)
    status = [m for m in messages_of(sup, d) if m.startswith("STATUS=")]
    assert d.state is State.FAULT and status[0].startswith("STATUS=FAULT stale ")


def test_stopping_once() -> None:
    """STOPPING=1 in the first cycle of a stop, never twice."""
    d = Driver()
    sup = supervisor(d)
    d.tick(d.pose_frame(0.0))
    assert "STOPPING=1" not in messages_of(sup, d)
    d.tick(d.pose_frame(0.0), stop=1)
    assert "STOPPING=1" in messages_of(sup, d, stopping=True)
    d.tick(d.pose_frame(0.0), stop=1)
    assert "STOPPING=1" not in messages_of(sup, d, stopping=True)


def test_a_latched_cycle_never_arms() -> None:
    """With the latch's cause as input, valid still frames lead to LOCKED, never to
    ARMING: every command has ARM clear and throttle 0."""
    d = Driver()
    for _ in range(600):  # 3 s of a still beam: CALIBRATE would have armed
        d.tick(d.pose_frame(0.0), d.status(STATUS_ARMED), locked="FAULT axis_tilt")
    assert d.state is State.LOCKED
    assert all(not c.arm and c.throttle == 0 for c in d.commands)
    waiting = d.cycle.snapshot.waiting
    assert waiting is not None and waiting.code == "latched"
    assert waiting.values == {"cause": "FAULT axis_tilt"}


# -- the latch files --------------------------------------------------------------------


def test_an_unclean_end_latches_the_next_start(tmp_path: Path) -> None:
    """A run that armed and never reached its controlled end leaves `running`, marked
    armed; the next start latches with that cause; a clean end of that one removes
    `running` but keeps the latch until it is cleared."""
    assert latch.begin_run(tmp_path) is None
    latch.mark_armed(tmp_path)
    held = latch.begin_run(tmp_path)  # the first never ended
    assert held is not None and "did not end cleanly" in held.cause
    assert held.details["pid"] == os.getpid()
    latch.end_run(tmp_path, None)
    assert not (tmp_path / latch.RUNNING).exists()
    assert latch.read(tmp_path) == held
    assert latch.clear(tmp_path) and latch.read(tmp_path) is None
    assert latch.begin_run(tmp_path) is None


def test_an_unclean_end_before_the_first_arm_latches_nothing(tmp_path: Path) -> None:
    """A run that died before it ever armed (a kill while it waited for rest): the
    motor never ran, so the next start is not latched; an unreadable marker is
    taken as armed."""
    assert latch.begin_run(tmp_path) is None
    assert latch.begin_run(tmp_path) is None  # the first never ended, never armed
    (tmp_path / latch.RUNNING).write_text("{damaged")
    held = latch.begin_run(tmp_path)
    assert held is not None and "did not end cleanly" in held.cause


def test_a_damaged_latch_file_still_latches(tmp_path: Path) -> None:
    """A latch file that does not parse is a latch, with a cause saying so."""
    (tmp_path / latch.LATCH).write_text("{not json")
    held = latch.read(tmp_path)
    assert held is not None and "cannot be read" in held.cause


# -- the daemon, with a fake $NOTIFY_SOCKET ------------------------------------------------


@contextmanager
def notify_socket() -> Iterator[tuple[str, list[tuple[float, str]]]]:
    """An abstract datagram socket, as systemd's; yields its name and the messages
    (arrival time, text) received until the block ends."""
    name = f"@rigd-test-{uuid.uuid4().hex}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind("\0" + name[1:])
    sock.settimeout(0.2)
    got: list[tuple[float, str]] = []
    done = threading.Event()

    def receive() -> None:
        while not done.is_set():
            try:
                data = sock.recv(4096)
            except TimeoutError:
                continue
            got.append((time.monotonic(), data.decode()))

    reader = threading.Thread(target=receive, daemon=True)
    reader.start()
    try:
        yield name, got
    finally:
        done.set()
        reader.join()
        sock.close()


@pytest.mark.realtime
def test_daemon_notifies_ready_status_watchdog_stopping_in_order(tmp_path: Path) -> None:
    """Against `rigd sim --stop-at 6`: READY=1 before any WATCHDOG=1, STATUS lines
    through the states, WATCHDOG=1 every half WATCHDOG_USEC while holding, none
    once the frames stop (FAULT stale) although the process goes on, and
    STOPPING=1 once, when the landing of the bounded run begins."""
    # The frames stop 6 s into the simulated MCU's time, which began before the
    # daemon's: about 4 s into the run, well after RUN (at 4 s, a slow start of the
    # daemon reached RUN after the frames had stopped). The run's landing begins at
    # 11 − 4 = 7 s (landing.timeout_s), after the fault.
    with notify_socket() as (name, got), device(sim("--stop-at", "6")) as dev:
        env = {"NOTIFY_SOCKET": name, "WATCHDOG_USEC": str(WATCHDOG_NS // 1000)}
        r = rigd("--port", dev.port, "--duration", "11", "--log-dir", str(tmp_path), env=env)
    assert r.returncode == 3, r.stderr[-2000:]
    texts = [m for _, m in got]
    assert texts.count("READY=1") == 1 and texts.count("STOPPING=1") == 1
    watchdogs = [k for k, m in enumerate(texts) if m == "WATCHDOG=1"]
    assert watchdogs and texts.index("READY=1") < watchdogs[0]
    states = [m.split()[0].removeprefix("STATUS=") for m in texts if m.startswith("STATUS=")]
    assert {"CALIBRATE", "ARMING", "LIFT", "RUN", "FAULT"} <= set(states)
    run_at = next(k for k, m in enumerate(texts) if m.startswith("STATUS=RUN"))
    fault_at = next(k for k, m in enumerate(texts) if m.startswith("STATUS=FAULT stale"))
    assert watchdogs[-1] < fault_at < texts.index("STOPPING=1")
    # While holding: one WATCHDOG per 100 ms of the daemon's own clock.
    log = read_log(only_log(tmp_path))
    t = {e["to"]: e["t"] for e in log.events if e["kind"] in ("state", "fault")}
    expected = (t["FAULT"] - t["RUN"]) / (WATCHDOG_NS / 2 / 1e9)
    held = [k for k in watchdogs if run_at < k < fault_at]
    assert abs(len(held) - expected) <= 2, (len(held), expected)


@pytest.mark.realtime
def test_fault_latches_and_the_next_start_stays_locked_until_cleared(tmp_path: Path) -> None:
    """A FAULT run leaves the latch in $STATE_DIRECTORY; the next start reads frames,
    logs and stays LOCKED, disarmed, for its whole run; `rigd clear-fault` shows
    the cause and clears it; the start after that arms and holds."""
    env = {"STATE_DIRECTORY": str(tmp_path / "state")}
    with device(sim("--tip-at", "6", "--tip-rate", "300")) as dev:  # after the lift
        r = rigd("--port", dev.port, "--duration", "11", "--log-dir", str(tmp_path / "a"), env=env)
    assert r.returncode == 3, r.stderr[-2000:]
    held = latch.read(tmp_path / "state")
    assert held is not None and held.cause.startswith("FAULT axis_tilt")
    with device(sim()) as dev:
        r = rigd("--port", dev.port, "--duration", "6", "--log-dir", str(tmp_path / "b"), env=env)
    assert r.returncode == 5, r.stderr[-2000:]  # a bounded run that never armed
    assert '"locked"' in r.stderr and "axis_tilt" in r.stderr
    assert '"never armed"' in r.stderr and "latched" in r.stderr
    log = read_log(only_log(tmp_path / "b"))
    assert {c["state"] for c in log.cycles} <= {"WAIT", "LOCKED", "DONE"}
    assert "LOCKED" in {c["state"] for c in log.cycles}
    assert not any(c["arm"] for c in log.cycles) and dev.summary["armed"] is False
    show = subprocess.run(
        [*RIGD, "clear-fault", "--yes"], capture_output=True, text=True, env={**os.environ, **env}
    )
    assert show.returncode == 0 and "axis_tilt" in show.stdout and "cleared" in show.stdout
    assert latch.read(tmp_path / "state") is None
    with device(sim()) as dev:
        r = rigd("--port", dev.port, "--duration", "9", "--log-dir", str(tmp_path / "c"), env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "RUN" in {c["state"] for c in read_log(only_log(tmp_path / "c")).cycles}


def test_clear_fault_without_a_terminal_needs_yes(tmp_path: Path) -> None:
    """Without a terminal and without --yes, the latch is shown, not cleared, exit 1."""
    latch.write(tmp_path, "FAULT stale: frames stopped", {"age_ms": 101})
    r = subprocess.run(
        [*RIGD, "clear-fault", "--state-dir", str(tmp_path)],
        capture_output=True,
        text=True,
        stdin=subprocess.DEVNULL,
    )
    assert r.returncode == 1 and "frames stopped" in r.stdout and "--yes" in r.stderr
    assert latch.read(tmp_path) is not None


def test_disarm_sends_disarm_frames_to_the_port() -> None:
    """`rigd disarm --port P` (the unit's ExecStopPost) sends commands with
    throttle 0 and ARM clear; the device receives them."""
    with device(sim()) as dev:
        r = subprocess.run([*RIGD, "disarm", "--port", dev.port], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    s = dev.summary
    assert s["commands"] >= 5 and s["armed"] is False and s["throttle"] == 0


# -- the unit and the udev rule ---------------------------------------------------------------


def _analyze(*args: str) -> subprocess.CompletedProcess[str]:
    exe = shutil.which("systemd-analyze")
    assert exe, "systemd-analyze is needed (.ci/run installs it: apt-get install systemd)"
    return subprocess.run([exe, *args], capture_output=True, text=True, timeout=60)


def _installed(unit: str, directory: Path) -> Path:
    """The unit with this venv's rigd as its binary, in a directory of its own
    (systemd finds an instance's template beside the instance's path)."""
    rigd_bin = Path(sys.executable).parent / "rigd"
    assert rigd_bin.exists(), rigd_bin
    path = directory / unit
    path.write_text(
        (ROOT / "systemd" / unit).read_text().replace("/opt/rigd/bin/rigd", str(rigd_bin))
    )
    return path


def _verify_problems(unit: Path, device: str) -> list[str]:
    """What `systemd-analyze verify` says of the unit, but for its missing device: only
    the device the unit binds to is missing on a build machine."""
    r = _analyze("verify", str(unit))
    lines = (r.stdout + r.stderr).splitlines()
    return [x for x in lines if x.strip() and device not in x]


def _score(unit: Path) -> float:
    r = _analyze("security", "--offline=yes", str(unit))
    line = next(x for x in r.stdout.splitlines() if "Overall exposure level" in x)
    return float(line.split(":")[1].split()[0])


def test_unit_verifies(tmp_path: Path) -> None:
    """`systemd-analyze verify` accepts the unit (with this venv's rigd as the binary)."""
    problems = _verify_problems(_installed("rigd.service", tmp_path), "dev-rig.device")
    assert not problems, problems


def test_unit_exposure_at_most_2() -> None:
    """`systemd-analyze security --offline=yes`: an overall exposure of at most 2.0."""
    assert _score(ROOT / "systemd" / "rigd.service") <= 2.0


def test_template_unit_verifies_and_is_as_safe_as_the_single_one(tmp_path: Path) -> None:
    """`systemd-analyze verify` accepts an instance of the template, and `security
    --offline=yes` scores it at most 1.0 and no worse than rigd.service."""
    template = _installed("rigd@.service", tmp_path)
    instance = tmp_path / "rigd@alpha.service"
    problems = _verify_problems(instance, "dev-rig\\x2dalpha.device")
    assert not problems, problems
    broken = template.read_text().replace("Type=notify", "Type=notify\nNoSuchKey=1")
    template.write_text(broken)  # the check can fail: a key systemd does not know
    assert "NoSuchKey" in _analyze("verify", str(instance)).stderr
    score = _score(ROOT / "systemd" / "rigd@.service")
    assert score <= 1.0 and score <= _score(ROOT / "systemd" / "rigd.service"), score


def _rendered(name: str) -> dict[str, list[str]]:
    """The template with its instance name, as systemd reads %i: key → values."""
    text = (ROOT / "systemd" / "rigd@.service").read_text().replace("%i", name)
    conf: dict[str, list[str]] = {}
    for line in text.splitlines():
        if "=" in line and not line.startswith("#"):
            key, value = line.split("=", 1)
            conf.setdefault(key, []).append(value)
    return conf


def _paths(conf: dict[str, list[str]]) -> set[str]:
    """Every file, device and directory an instance writes or binds to."""
    start = conf["ExecStart"][0].split()
    flags = {f: start[start.index(f) + 1] for f in ("--config", "--port", "--log-dir")}
    flags["--ctl-socket"] = start[start.index("--ctl-socket") + 1]
    dirs = {f"/var/log/{conf['LogsDirectory'][0]}", f"/var/lib/{conf['StateDirectory'][0]}"}
    return set(flags.values()) | dirs | set(conf["BindsTo"]) | set(conf["WorkingDirectory"])


def test_two_instances_share_no_path_and_ctl_finds_each() -> None:
    """rigd@alpha and rigd@beta: config, device, logs, state, socket and device unit
    all differ; they share only the runtime directory, which neither removes
    (RuntimeDirectoryPreserve); `rigd ctl --rig` and `rigd clear-fault --rig` use
    the paths the unit gives the daemon."""
    from rigd.cli import rigs

    alpha, beta = _rendered("alpha"), _rendered("beta")
    assert not _paths(alpha) & _paths(beta), _paths(alpha) & _paths(beta)
    assert alpha["RuntimeDirectory"] == beta["RuntimeDirectory"] == ["rigd"]
    assert alpha["RuntimeDirectoryPreserve"] == ["yes"]
    start = alpha["ExecStart"][0].split()
    assert start[start.index("--ctl-socket") + 1] == rigs.SOCKET.format("alpha")
    assert start[start.index("--config") + 1] == rigs.CONFIG.format("alpha")
    assert f"/var/lib/{alpha['StateDirectory'][0]}" == rigs.STATE_DIR.format("alpha")
    assert alpha["BindsTo"] == ["dev-rig\\x2dalpha.device"]  # /dev/rig-alpha's unit
    assert alpha["Conflicts"] == ["rigd.service"]  # never beside the single-rig unit
    single = {k: v for k, v in _rendered("x").items() if k not in _PER_RIG}
    ours = (ROOT / "systemd" / "rigd.service").read_text()
    for key, values in single.items():  # the rest is the single unit's, line for line
        for value in values:
            assert f"{key}={value}" in ours, (key, value)


_PER_RIG = {
    "Conflicts",
    "Description",
    "BindsTo",
    "After",
    "ExecStart",
    "ExecStopPost",
    "WorkingDirectory",
    "LogsDirectory",
    "StateDirectory",
    "RuntimeDirectoryPreserve",
}


def test_rig_names_systemd_cannot_carry_are_refused(capsys: pytest.CaptureFixture[str]) -> None:
    from rigd.cli import main

    with pytest.raises(SystemExit) as done:
        main(["ctl", "--rig", "bench-a", "status"])
    assert done.value.code == 2
    assert "letters, digits and _" in capsys.readouterr().err


def test_unit_keeps_what_the_daemon_needs() -> None:
    """The unit is a notify service with a watchdog, never restarts into a FAULT,
    config or log failure, and does not forbid the real-time settings."""
    unit = (ROOT / "systemd" / "rigd.service").read_text()
    keys = [line.split("=", 1) for line in unit.splitlines() if "=" in line and line[0] != "#"]
    conf = {k: v for k, v in keys}
    assert conf["Type"] == "notify" and conf["NotifyAccess"] == "main"
    assert conf["WatchdogSec"] and conf["Restart"] == "on-failure"
    assert set(conf["RestartPreventExitStatus"].split()) == {"2", "3", "4"}
    assert "StartLimitBurst" in conf and conf["ExecStopPost"].startswith("-")
    assert "RestrictRealtime" not in conf and "PrivateDevices" not in conf
    assert conf["RestrictAddressFamilies"] == "AF_UNIX" and conf["PrivateNetwork"] == "yes"


def test_udev_rule_names_the_mcu_for_systemd() -> None:
    """The udev rule matches by USB vendor, product and serial and gives /dev/rig,
    group dialout, the systemd tag and ModemManager's ignore flag."""
    rule = next(
        line
        for line in (ROOT / "systemd" / "99-rigd.rules").read_text().splitlines()
        if line and not line.startswith("#")
    )
    for part in (
        'SUBSYSTEM=="tty"',
        "ATTRS{idVendor}==",
        "ATTRS{idProduct}==",
        "ATTRS{serial}==",
        'SYMLINK+="rig"',
        'GROUP="dialout"',
        'TAG+="systemd"',
        'ENV{ID_MM_DEVICE_IGNORE}="1"',
    ):
        assert part in rule, part
    assert json.dumps(rule)  # one line, no continuation


def test_a_second_daemon_on_the_same_port_is_refused(tmp_path: Path) -> None:
    """Two daemons must never command one stand: the daemon locks its port
    (TIOCEXCL-like, pyserial's exclusive flock), so a second one, or a daemon on a
    port something else holds, is refused with one line naming serial.port, exit 2."""
    import serial

    with device(sim()) as dev, serial.Serial(dev.port, exclusive=True):
        r = rigd("--port", dev.port, "--duration", "1", "--log-dir", str(tmp_path))
    assert r.returncode == 2, r.stderr[-2000:]
    (line,) = [x for x in r.stderr.splitlines() if "serial.port" in x]
    assert "exclusively lock" in line, r.stderr[-2000:]


def test_udev_examples_give_each_board_one_name() -> None:
    """The commented per-rig lines carry serials of their own, none the /dev/rig
    line's: a board matching two lines would be one stand under two names."""
    lines = (ROOT / "systemd" / "99-rigd.rules").read_text().splitlines()
    serial_of = {}
    for line in lines:
        body = line.lstrip("# ")
        if body.startswith("SUBSYSTEM=="):
            serial = body.split('ATTRS{serial}=="')[1].split('"')[0]
            name = body.split('SYMLINK+="')[1].split('"')[0]
            serial_of[name] = serial
    assert set(serial_of) == {"rig", "rig-alpha", "rig-beta"}
    assert len(set(serial_of.values())) == 3, serial_of
