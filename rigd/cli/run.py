"""``rigd run`` (also plain ``rigd``): the daemon."""

from __future__ import annotations

import argparse
import asyncio
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import structlog

from rigd.cli import verbs
from rigd.cli.embedded import EmbeddedSim
from rigd.config import SIM_PORT, RigConfig, load, validate
from rigd.core.experiments import Experiment
from rigd.core.runner import EXIT_LOG, EXIT_NOT_ARMED, EXIT_OK, EXIT_USAGE, Runner
from rigd.errors import EXIT_START_FAILED, ConfigError, LinkError, LogError, WriterStartError
from rigd.recording.live import DEFAULT_PORT
from rigd.recording.mcapfile import log_path, run_metadata
from rigd.recording.parts import Split
from rigd.recording.retention import keep_of
from rigd.recording.writer import ProcessMcapSink
from rigd.runtime.daemon import serve, wall_and_clock
from rigd.runtime.diagnostics import configure
from rigd.runtime.link import check_port
from rigd.service import ctl_socket as ctl
from rigd.service import latch

log = structlog.get_logger("rigd")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="rigd",
        usage="rigd [VERB] [options]",
        description="Fly the propeller beam: calibrate, climb, hold, log to MCAP.",
        epilog=verbs.listing(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--config", help="rig.toml (default: the built-in simulated rig)")
    p.add_argument("--port", help="serial port, overrides serial.port ('sim': built-in rig)")
    p.add_argument("--log-dir", help="overrides log.dir")
    p.add_argument(
        "--raw",
        action="store_true",
        help="also log the raw bytes (log.raw = true), for `rigd replay --verify`",
    )
    p.add_argument(
        "--duration",
        type=float,
        metavar="SECONDS",
        help="bounded run of SECONDS × loop.rate_hz cycles, ending with the landing",
    )
    p.add_argument(
        "--ctl-socket", metavar="PATH", help="serve `rigd ctl` here (overrides ctl.socket)"
    )
    p.add_argument(
        "--live",
        nargs="?",
        type=int,
        const=DEFAULT_PORT,
        metavar="PORT",
        help=f"publish the log's channels live to Foxglove on 127.0.0.1:PORT "
        f"(default {DEFAULT_PORT}; needs rigd[live])",
    )
    p.add_argument("--log-format", choices=("auto", "console", "json"), default="auto")
    return p


def load_config(args: argparse.Namespace) -> RigConfig:
    overrides: dict[str, dict[str, Any]] = {}
    if args.port:
        overrides["serial"] = {"port": args.port}
    if args.log_dir:
        overrides["log"] = {"dir": args.log_dir}
    if args.raw:
        overrides.setdefault("log", {})["raw"] = True
    if args.ctl_socket:
        overrides["ctl"] = {"socket": args.ctl_socket}
    if args.config:
        return load(args.config, overrides)
    overrides.setdefault("serial", {}).setdefault("port", SIM_PORT)
    return validate(dict(overrides), "<built-in defaults>")


def main(argv: Sequence[str]) -> int:
    args = build_parser().parse_args(list(argv))
    if args.duration is not None and not 0 < args.duration <= 7 * 86400:
        print("rigd: --duration: must be > 0 and at most a week", file=sys.stderr)
        return EXIT_USAGE
    stream = configure(args.log_format)
    try:
        try:
            cfg = load_config(args)
        except ConfigError as exc:
            print(f"rigd: config error: {exc}", file=sys.stderr)
            return EXIT_USAGE
        return asyncio.run(_run(cfg, args))
    finally:
        stream.drain()  # the log lines out before the exit status


class _Refused(Exception):
    """A start refused: its one line, then its exit status. Usually the config's
    (exit 2, "config error"); a log writer that did not answer is the host's
    (exit 1, which the unit retries)."""

    def __init__(self, line: str, code: int = EXIT_USAGE, kind: str = "config error") -> None:
        super().__init__(line)
        self.code, self.kind = code, kind


async def _run(
    cfg: RigConfig, args: argparse.Namespace, experiment: Experiment | None = None
) -> int:
    where = args.config or "<built-in defaults>"
    try:
        state, locked = _begin(cfg, where)
    except _Refused as exc:
        return _refuse(exc)
    embedded: EmbeddedSim | None = None
    try:
        embedded, port = await _open_port(cfg, args.config, where)
        ctl_path = _ctl_path(cfg, where)
        wall0, clock = wall_and_clock()
        sink = _open_log(cfg, args, port, wall0, where)
    except _Refused as exc:
        if embedded:
            await embedded.stop()
        _end(state, None)
        return _refuse(exc)
    if args.live is not None:
        log.info("live view", url=f"ws://127.0.0.1:{args.live}", open_in="Foxglove")
    runner: Runner | None = None
    try:
        runner = await serve(
            cfg,
            port,
            sink,
            args.duration,
            clock,
            experiment,
            locked=locked,
            ctl_path=ctl_path,
            state_dir=state,
        )
    except (LinkError, ctl.CtlError) as exc:
        key = "serial.port" if isinstance(exc, LinkError) else "ctl.socket"
        _end(state, None)
        return _refuse(_Refused(f"{where}: {key}: {exc}"))
    finally:
        log_ok = _finish(sink, runner, clock.now_ns())
        if embedded:
            await embedded.stop()
    return _stopped(runner, sink, state, log_ok)


def _refuse(exc: _Refused) -> int:
    print(f"rigd: {exc.kind}: {exc}", file=sys.stderr)
    return exc.code


def _begin(cfg: RigConfig, where: str) -> tuple[Path | None, str]:
    """Mark the run as running; the latch's cause if an earlier one left one."""
    state = latch.state_dir(cfg.service.state_dir)
    if state is None:
        return None, ""
    try:
        held = latch.begin_run(state)
    except OSError as exc:
        raise _Refused(f"{where}: service.state_dir: {state}: {exc.strerror or exc}") from None
    if held is None:
        return state, ""
    log.warning(
        "locked", cause=held.describe(), action="stays disarmed; `rigd clear-fault`, then restart"
    )
    return state, held.describe()


async def _open_port(
    cfg: RigConfig, config_path: str | None, where: str
) -> tuple[EmbeddedSim | None, str]:
    """The port to fly on: the configured one, or the built-in simulated rig's pty."""
    port = cfg.serial.port
    try:
        if port == SIM_PORT:
            embedded = await EmbeddedSim.start(config_path)
            return embedded, embedded.path
        check_port(port)
    except LinkError as exc:
        raise _Refused(f"{where}: serial.port: {port}: {exc}") from None
    return None, port


def _ctl_path(cfg: RigConfig, where: str) -> Path | None:
    """The control socket's path, checked before the log is opened."""
    path = ctl.socket_path(cfg.ctl.socket)
    if path is not None:
        try:
            ctl.check_path(path)
        except ctl.CtlError as exc:
            raise _Refused(f"{where}: ctl.socket: {exc}") from None
    return path


def _rig_name(args: argparse.Namespace) -> str:
    """The stand's name for its logs when ``[log] rig`` is empty: ``--rig``'s, else
    the config file's (rigd@NAME.service reads /etc/rigd/NAME.toml)."""
    if getattr(args, "rig", None):
        return str(args.rig)
    stem = Path(args.config).stem if args.config else ""
    return re.sub(r"[^A-Za-z0-9_]", "_", stem)[:64]


def _open_log(
    cfg: RigConfig, args: argparse.Namespace, port: str, wall0: int, where: str
) -> ProcessMcapSink:
    try:
        return ProcessMcapSink(
            log_path(cfg.log.dir, wall0 / 1e9),
            run_metadata(
                cfg, port, wall0, args.duration, getattr(args, "kind", ""), _rig_name(args)
            ),
            wall0,
            cfg.log.chunk_kib,
            cfg.log.flush_s,
            raw=cfg.log.raw,
            zstd_level=cfg.log.zstd_level,
            live_port=args.live,
            split=Split(cfg.log.split_s, cfg.log.split_mib),
            nice=cfg.log.writer_nice,
            keep=keep_of(cfg.log),
        )
    except WriterStartError as exc:  # the host's, not the config's: try again
        raise _Refused(str(exc), EXIT_START_FAILED, "log") from None
    except LogError as exc:
        key = "" if str(exc).startswith("--live") else f"{where}: log.dir: "
        raise _Refused(f"{key}{exc}") from None


def _stopped(runner: Runner, sink: ProcessMcapSink, state: Path | None, log_ok: bool) -> int:
    """Say how the run ended, latch a FAULT; the exit status (a run that flew well
    but whose log could not be finished ends as a failed log)."""
    snap = runner.cycle.snapshot
    code = EXIT_LOG if runner.exit_code == EXIT_OK and not log_ok else runner.exit_code
    log.info(
        "stopped",
        state=snap.state.value,
        cycles=snap.cycles,
        missed_deadlines=snap.missed_deadlines,
        log=str(sink.path),
        exit_code=code,
    )
    if code == EXIT_NOT_ARMED:
        last = snap.last_refusal
        log.warning(
            "never armed",
            reason=last.line()
            if last
            else "none given: the run ended before the checks were done (too short?)",
            exit_code=EXIT_NOT_ARMED,
        )
    _end(state, None if snap.fault is None else dict(snap.fault.as_dict()))
    return code


def _end(state: Path | None, fault: dict[str, Any] | None) -> None:
    """A controlled end: latch a FAULT, and clear the mark of a running process."""
    if state is None:
        return
    try:
        latch.end_run(state, fault)
    except OSError as exc:  # the latch itself failed: say so; the next start latches anyway
        log.error("latch", error=str(exc), state_dir=str(state))


def _finish(sink: ProcessMcapSink, runner: Runner | None, t_ns: int) -> bool:
    """End the run's log; whether it was finished whole."""
    if runner is not None:
        runner.finish(t_ns)
    try:
        sink.close()
    except LogError as exc:
        log.error("log", error=str(exc))
        return False
    if Path(sink.path).exists():
        log.info("log written", path=str(sink.path))
    return True
