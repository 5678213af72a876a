"""Record the golden logs: real runs of the daemon against `rigd sim` over a pty,
with the raw bytes (`--raw`), made once with the code before issue 16's
restructuring and committed beside this file. tests/test_golden.py has `rigd
replay --verify` re-execute each of them: the restructured code must give the
same commands, states and records from the same bytes and inputs.

Plain command, not a test: `python tests/golden/record.py` (about a minute).
It overwrites the logs; only do that on purpose, with the behaviour change that
makes it necessary named in the commit.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from ptykit import Daemon, ctl, device, first, rigd, sim, watch  # noqa: E402

PROFILE = (
    "[control]\nprofile = [{ t_s = 0.0, setpoint_deg = 90.0 }, "
    "{ t_s = 6.0, setpoint_deg = 60.0 }, { t_s = 10.0, setpoint_deg = 120.0 }]\n"
)


# The trajectory mode on the simulated beam's own model (ModelConfig.of_plant of the
# defaults): recorded before issue 27 wrote the beam's equation once, which the
# mode's reference steps every cycle.
TRAJECTORY = (
    '[control]\nmode = "trajectory"\nprofile = [{ t_s = 0.0, setpoint_deg = 90.0 }, '
    "{ t_s = 4.0, setpoint_deg = 30.0 }, { t_s = 7.0, setpoint_deg = 120.0 }]\n"
    "[model]\nmass_kg = 0.181\nl_m_m = 0.13882\nl_t_m = 0.254\nf_max_n = 10.0\n"
    "j_kgm2 = 0.0055247116244\nk_v = 1.850e-4\nk_a = 1.058e-4\nmotor_tau_s = 0.03\n"
)


def keep(log_dir: Path, name: str) -> None:
    (log,) = log_dir.glob("*.mcap")
    shutil.copyfile(log, HERE / f"{name}.mcap")
    print(f"{name}.mcap: {log.stat().st_size / 1e3:.0f} kB", flush=True)


def bounded(name: str, sim_flags: list[str], seconds: float, toml: str = "") -> None:
    """A run of ``seconds`` against `rigd sim` with ``sim_flags``."""
    with tempfile.TemporaryDirectory() as tmp:
        cfg = Path(tmp) / "rig.toml"
        cfg.write_text(toml)
        with device(sim(*sim_flags)) as dev:
            r = rigd("--port", dev.port, "--config", str(cfg), "--duration", str(seconds),
                     "--log-dir", tmp, "--raw")  # fmt: skip
        print(f"{name}: exit {r.returncode}", flush=True)
        keep(Path(tmp), name)


def steered() -> None:
    """A run steered over `rigd ctl`: a setpoint, a profile, a landing, a stop."""
    with tempfile.TemporaryDirectory(dir="/tmp") as tmp:
        sock = Path(tmp) / "rigd.sock"
        steps = Path(tmp) / "steps.toml"
        steps.write_text("profile = [{ t_s = 0.0, setpoint_deg = 75.0 }]\n")
        args = ["--port", "", "--log-dir", tmp, "--raw", "--ctl-socket", str(sock)]
        with device(sim()) as dev:
            args[1] = dev.port
            with Daemon(args) as daemon:
                daemon.wait_for(lambda rec: rec.get("event") == "ctl listening")
                stream = watch(sock)
                first(stream, lambda s: s["state"] == "RUN")
                ctl(sock, "setpoint", "60")
                first(stream, lambda s: abs(s["theta_deg"] - 60.0) < 1.0)
                ctl(sock, "profile", str(steps))
                first(stream, lambda s: abs(s["theta_deg"] - 75.0) < 1.0)
                ctl(sock, "land")
                first(stream, lambda s: s["state"] == "DONE")
                ctl(sock, "stop")
                print(f"steered: exit {daemon.wait()}", flush=True)
        keep(Path(tmp), "steered")


def main() -> None:
    bounded("profile", [], 14.0, PROFILE)
    bounded("tip_over", ["--tip-at", "9"], 14.0)
    bounded("corrupted_link", ["--corrupt-rate", "0.0005", "--drop-rate", "0.01"], 12.0)
    steered()
    bounded("trajectory", [], 14.0, TRAJECTORY)


if __name__ == "__main__":
    main()
