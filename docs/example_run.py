"""Make docs/example_run.png: a real daemon run against `rigd sim` over a pty, with a
setpoint step at 8 s and the stand tipping over at 17 s, through `rigd replay --plot`.
Run: `python docs/example_run.py` (about 25 s)."""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
RIGD = [sys.executable, "-m", "rigd"]
CONFIG = """[serial]
port = "{port}"
[control]
profile = [{{t_s = 0.0, setpoint_deg = 90.0}}, {{t_s = 8.0, setpoint_deg = 120.0}}]
"""


def make() -> Path:
    work = Path(tempfile.mkdtemp())
    sim = subprocess.Popen(
        [*RIGD, "sim", "--lifeline", "--tip-at", "17", "--tip-rate", "40"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert sim.stdout is not None and sim.stdin is not None
    port = sim.stdout.readline().split()[1]
    cfg = work / "rig.toml"
    cfg.write_text(CONFIG.format(port=port))
    subprocess.run(
        [
            *RIGD,
            "--config",
            str(cfg),
            "--duration",
            "24",
            "--log-dir",
            str(work),
            "--log-format",
            "json",
        ],
        capture_output=True,
        check=False,
    )
    sim.stdin.close()
    sim.wait(10)
    (log,) = work.glob("*.mcap")
    out = HERE / "example_run.png"
    subprocess.run([*RIGD, "replay", str(log), "--plot", str(out)], check=True)
    return out


if __name__ == "__main__":
    make()
