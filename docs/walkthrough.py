"""Walk docs/identification.md on the simulated rig, over a real pty, and make its
plots: free swing → identify → staircase → identify → steps → identify → tune →
step from rest → replay. Each `rigd identify --write` and `rigd tune --write`
updates one rig.toml, as a user would. Run: `python docs/walkthrough.py` (about
four minutes); the commands and their output go to stdout.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
# A new stand: what the scale, the tape measure and the motor's datasheet say,
# and the seed's gains. The simulated rig ([sim], read by the built-in `rigd sim`)
# is the seed's beam; rigd has to find it.
RIG_TOML = (
    (ROOT / "config" / "sim.toml").read_text()
    + """
[model]
mass_kg = 0.181      # scale
l_m_m = 0.13882      # balance point of the removed beam
l_t_m = 0.254        # tape measure, axis to propeller
f_max_n = 8.0        # datasheet guess; the staircase corrects it
"""
)


def rigd(*args: str) -> str:
    cmd = [sys.executable, "-m", "rigd", *args]
    print("$ rigd " + " ".join(args), flush=True)
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    print(out.stdout, flush=True)
    if out.returncode != 0:
        raise SystemExit(f"failed ({out.returncode}): {out.stderr[-2000:]}")
    return out.stdout


def newest(logs: Path, before: set[Path]) -> str:
    (new,) = set(logs.glob("*.mcap")) - before
    return str(new)


def experiment(logs: Path, toml: Path, *args: str) -> str:
    before = set(logs.glob("*.mcap"))
    log = ["--log-dir", str(logs), "--log-format", "json"]
    cmd = [sys.executable, "-m", "rigd", "experiment", *args, "--config", str(toml), *log]
    print("$ rigd experiment " + " ".join(args) + " --config rig.toml", flush=True)
    subprocess.run(cmd, check=True, capture_output=True, cwd=ROOT)
    return newest(logs, before)


def main() -> None:
    work = Path(tempfile.mkdtemp())
    toml, logs = work / "rig.toml", work / "logs"
    toml.write_text(RIG_TOML)
    logs.mkdir()
    swing = experiment(logs, toml, "free-swing", "--max-swing-s", "20")
    rigd("identify", swing, "--write", str(toml), "--plot", str(HERE / "free_swing.png"))
    stairs = experiment(logs, toml, "staircase")
    rigd("identify", stairs, "--write", str(toml), "--plot", str(HERE / "staircase.png"))
    steps = experiment(logs, toml, "steps", "--dwell-s", "2.5")
    rigd("identify", steps, "--write", str(toml), "--plot", str(HERE / "steps_lag.png"))
    rigd("tune", "--config", str(toml), "--write", "--plot", str(HERE / "tune.png"))
    step = experiment(logs, toml, "step-from-rest", "--dwell-s", "3")
    rigd("replay", step, "--plot", str(HERE / "tuned_step.png"))
    print(toml.read_text())


if __name__ == "__main__":
    main()
