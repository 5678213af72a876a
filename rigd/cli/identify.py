"""``rigd identify LOG.mcap``: the beam's physics from a free-swing or staircase log."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path

from ..config import load
from ..errors import ConfigError
from ..identify.freeswing import identify
from ..identify.fromlog import free_swing
from ..runner import EXIT_USAGE


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rigd identify", description=__doc__)
    p.add_argument("log", type=Path, help="a `rigd experiment free-swing` or `staircase` log")
    p.add_argument("--config", type=Path, help="rig.toml whose [model] gives mass and l_m")
    p.add_argument("--mass-kg", type=float, help="beam + motor + sensor mass (scale)")
    p.add_argument("--l-m-m", type=float, help="axis to centre of mass (balance point)")
    p.add_argument("--plot", type=Path, metavar="PNG", help="the swing against the models")
    return p


def _has_release(path: Path) -> bool:
    import orjson

    from ..replay.mcapscan import McapScan

    for _, _, data in McapScan(path, ["/rigd/event"]):
        ev = orjson.loads(data)
        if ev.get("kind") == "state" and ev.get("event") == "release":
            return True
    return False


def _staircase(path: Path) -> int:
    from ..identify import staircase

    res = staircase.identify(staircase.plateaus(path))
    print(
        f"staircase: {res['plateaus']} plateaus, u = u0 + K·sin θ: K = {res['hover_gain']:.5f}"
        f" ± {res['hover_gain_sigma']:.1e}, u0 = {res['u0']:.5f} ± {res['u0_sigma']:.1e}, "
        f"R² {res['r2']:.5f}, RMS {res['rms']:.5f}"
    )
    print()
    print(f"[control]  # from rigd identify {path.name}")
    print(f"ks = {res['hover_gain']:.5f}  # = m·g·l_m / (F_max·l_T), the feed-forward gain")
    print("# in [model], choose f_max_n so that mass_kg·g·l_m_m / (f_max_n·l_t_m) equals ks")
    return 0


def main(argv: Sequence[str]) -> int:
    args = build_parser().parse_args(list(argv))
    try:
        if not _has_release(args.log):
            return _staircase(args.log)
        mass, l_m = args.mass_kg, args.l_m_m
        if args.config is not None and (mass is None or l_m is None):
            model = load(args.config).model
            if model is not None:
                mass, l_m = mass or model.mass_kg, l_m or model.l_m_m
        if mass is None or l_m is None:
            raise ConfigError(
                str(args.config or "command line"),
                "model",
                "need mass_kg and l_m_m (--mass-kg, --l-m-m or [model])",
            )
        swing = free_swing(args.log)
        res = identify(swing, mass, l_m)
    except (ConfigError, ValueError, OSError) as exc:
        print(f"rigd identify: {exc}".splitlines()[0], file=sys.stderr)
        return EXIT_USAGE
    best = res["best"]
    print(
        f"free swing: {res['peaks']} peaks, period {res['period_s']:.4f} s "
        f"(small-amplitude), ω0 = {res['w0_rad_s']:.4f} rad/s"
    )
    for f in res["fits"]:
        print(
            f"  {f.method:<22} k_v = {f.k_v:.4e} ± {f.k_v_sigma:.1e}, k_a = {f.k_a:.4e} ± "
            f"{f.k_a_sigma:.1e}; RMS {math.degrees(f.rms_rad):.3f}°, R² {f.r2:.5f}"
        )
    print(f"  better fit: {best.method}")
    print()
    print("[model]  # from rigd identify " + args.log.name)
    print(f"mass_kg = {mass}")
    print(f"l_m_m = {l_m}")
    print(f"j_kgm2 = {res['j_kgm2']:.6e}  # ± {res['j_sigma']:.1e}")
    print(f"k_v = {best.k_v:.4e}  # ± {best.k_v_sigma:.1e}, {best.method}")
    print(f"k_a = {best.k_a:.4e}  # ± {best.k_a_sigma:.1e}")
    print("# l_t_m, f_max_n: from a staircase (hover gain); motor_tau_s: from steps")
    if args.plot is not None:
        from ..identify.freeswing import plot

        plot(res, args.plot)
        print(f"plot: {args.plot}")
    return 0
