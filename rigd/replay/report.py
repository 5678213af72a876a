"""The summary as a plain dict (``--json``) and as text for a terminal."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from rigd.config import RigConfig
from rigd.recording.digest import ending
from rigd.recording.histogram import Histogram
from rigd.replay.summary import Summary


def _q(h: Histogram) -> dict[str, float | None]:
    return {"p50": h.quantile(0.5), "p99": h.quantile(0.99), "max": h.max if h.n else None}


def how_it_ended(s: Summary) -> str:
    last = s.transitions[-1] if s.transitions else None
    cause = last.get("event") if last is not None and last["kind"] == "state" else None
    fault = s.faults[-1] if s.faults else None
    return ending(s.end, fault, cause, s.t_last, s.report.end)


def flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def config_diff(ran: RigConfig, other: RigConfig) -> list[dict[str, Any]]:
    a, b = flatten(ran.model_dump(mode="json")), flatten(other.model_dump(mode="json"))
    return [
        {"key": k, "as_run": a.get(k), "other": b.get(k)}
        for k in sorted(set(a) | set(b))
        if a.get(k) != b.get(k)
    ]


def to_dict(s: Summary, against: RigConfig | None = None) -> dict[str, Any]:
    st: Mapping[str, Any] = s.stats or {}
    duration = 0.0 if s.t_first is None or s.t_last is None else s.t_last - s.t_first
    return {
        "file": _file(s),
        "header": _header(s, duration),
        "config": None if s.config is None else s.config.model_dump(mode="json"),
        "config_diff": None
        if against is None or s.config is None
        else config_diff(s.config, against),
        "states": [{"state": n, "t_start": a, "duration_s": b - a} for n, a, b in s.states],
        "faults": s.faults,
        "frames": _frames(s, st, duration),
        "loop": {
            "cycles": s.cycles,
            "lateness_s": _q(s.late),
            "missed_deadlines": s.missed,
            "over_budget_share": (s.over_budget / s.cycles) if s.cycles else None,
            "log_dropped": st.get("log_dropped"),
            "lock": st.get("lock"),  # the frames' DLL at the end (logs before 17: none)
        },
        "control": {
            "steps": s.steps,
            "disturbances": s.disturbances,
            "saturated_s": s.saturated_s,
            "i_clamped_s": s.i_clamped_s,
            "max_tilt_deg": s.max_tilt_deg,
            "max_angle_deg": s.max_angle_deg,
        },
        "sanity": {
            "non_finite": s.non_finite,
            "non_monotonic_time": s.non_monotonic,
            "empty_channels": sorted(
                set(s.report.topics.values()) - {k for k, n in s.counts.items() if n}
            ),
        },
    }


def _file(s: Summary) -> dict[str, Any]:
    rep = s.report
    return {
        "end": rep.end,
        "clean": rep.clean,
        "files": rep.files,  # more than one: a run split into parts ([log] split_s)
        "chunks": rep.chunks,
        "bad_chunks": rep.bad_chunks,
        "messages": rep.messages,
        "last_t": s.t_last,
    }


def _header(s: Summary, duration: float) -> dict[str, Any]:
    rigd = s.rigd
    return {
        "rigd_version": rigd.get("version"),
        "start_utc": rigd.get("start_utc"),
        "duration_s": duration,
        "port": rigd.get("port"),
        "frame_type": rigd.get("frame_type"),
        "rate_hz": rigd.get("rate_hz"),
        "ended": how_it_ended(s),
    }


def _frames(s: Summary, st: Mapping[str, Any], duration: float) -> dict[str, Any]:
    dec = st.get("decoder", {})
    return {
        "rate_hz": (st.get("valid_frames", 0) / duration) if duration else None,
        "valid": st.get("valid_frames"),
        "invalid_matrices": st.get("invalid_frames"),
        "seq_gaps": dec.get("seq_gaps"),
        "crc_errors": dec.get("crc_errors"),
        "unknown_type": dec.get("unknown_type"),
        "skipped_bytes": dec.get("skipped_bytes"),
        "by_type": dec.get("by_type"),
        "age_s": _q(s.age),
    }


def _ms(x: float | None) -> str:
    return "—" if x is None else f"{x * 1e3:.3f} ms"


def _num(x: float | None, fmt: str = ".3f", unit: str = "") -> str:
    return (
        "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:{fmt}}{unit}"
    )


def render_text(d: dict[str, Any]) -> str:
    lines = _head_lines(d)
    for fault in d["faults"]:
        lines += _fault_lines(fault)
    lines += _timing_lines(d["frames"], d["loop"])
    lines += _control_lines(d["control"])
    sanity = d["sanity"]
    lines += [
        "",
        f"sanity: {sanity['non_finite']} non-finite angles while flying, "
        f"{sanity['non_monotonic_time']} non-monotonic times, empty channels: "
        f"{', '.join(sanity['empty_channels']) or 'none'}",
    ]
    if d.get("config_diff") is not None:
        lines += ["", "config differences (as run → other):"]
        lines += [f"  {x['key']}: {x['as_run']} → {x['other']}" for x in d["config_diff"]] or [
            "  none"
        ]
    return "\n".join(lines)


def _head_lines(d: dict[str, Any]) -> list[str]:
    """Who wrote the log, how long it ran, how it ended, the states it went through."""
    h, f, lp = d["header"], d["file"], d["loop"]
    cut = "" if f["clean"] else f" (intact up to t = {_num(f['last_t'])} s)"
    return [
        f"rigd {h['rigd_version']}  started {h['start_utc']}  port {h['port']}  "
        f"{h['frame_type']}  {h['rate_hz']} Hz",
        f"duration {h['duration_s']:.3f} s, {lp['cycles']} cycles; "
        + (f"{f['files']} files, the last " if f.get("files", 1) > 1 else "")
        + f"file {f['end']}{cut}",
        f"ended: {h['ended']}",
        _config_line(d.get("config")),
        "",
        "states:",
    ] + [
        f"  {s['state']:<10} from {s['t_start']:9.3f} s  for {s['duration_s']:9.3f} s"
        for s in d["states"]
    ]


def _fault_lines(fault: dict[str, Any]) -> list[str]:
    return [
        "",
        f"FAULT {fault['code']} at t = {fault['t']:.4f} s: {fault['message']}",
        f"  values: {fault['values']}",
        "  last cycles:",
    ] + [
        f"    t={x['t']:.4f} {x['state']:<8} θ={_deg(x['theta'])} "
        f"tilt={_deg(x['tilt'])} u={x['u']:.4f} arm={x['arm']}"
        for x in fault["last_cycles"][-5:]
    ]


def _timing_lines(fr: dict[str, Any], lp: dict[str, Any]) -> list[str]:
    """The frames (rate, damage, age) and the loop (lateness, missed deadlines)."""
    age, late = fr["age_s"], lp["lateness_s"]
    return [
        "",
        f"frames: {_num(fr['rate_hz'], '.1f')} Hz valid, "
        f"{fr['invalid_matrices']} invalid matrices, {fr['seq_gaps']} sequence gaps, "
        f"{fr['crc_errors']} CRC errors, {fr['unknown_type']} unknown types, "
        f"{fr['skipped_bytes']} bytes skipped",
        f"  age p50 {_ms(age['p50'])}  p99 {_ms(age['p99'])}  max {_ms(age['max'])}",
        f"loop: lateness p50 {_ms(late['p50'])}  p99 {_ms(late['p99'])}  "
        f"max {_ms(late['max'])}; {lp['missed_deadlines']} missed deadlines; "
        f"{_num(100 * (lp['over_budget_share'] or 0), '.2f')} % of cycles over budget "
        "(> half a period late)",
        *_lock_lines(lp.get("lock")),
    ]


def _lock_lines(lock: dict[str, Any] | None) -> list[str]:
    if lock is None:
        return []
    state = "locked" if lock["locked"] else "not locked"
    return [
        f"  frames' clock: {state}, device {lock['ppm']:+.1f} ppm against the host "
        f"(period {lock['period_us']:.3f} µs), slot margin {lock['margin_us']:.0f} µs, "
        f"{lock['coasted']} lost frames coasted"
    ]


def _control_lines(c: dict[str, Any]) -> list[str]:
    lines = [
        "",
        f"control: saturated {c['saturated_s']:.3f} s, integrator clamped "
        f"{c['i_clamped_s']:.3f} s, max tilt {c['max_tilt_deg']:.2f}°, "
        f"max angle {c['max_angle_deg']:.2f}°",
    ]
    for k, st in enumerate(c["steps"], 1):
        lines.append(
            f"  {'landing' if st['landing'] else 'step'} {k}: {st['from_deg']:.1f}° → "
            f"{st['target_deg']:.1f}° at "
            f"{st['t_start']:.3f} s: rise {_num(st['rise_time_s'])} s, settle "
            f"{_num(st['settling_time_s'])} s, overshoot {st['overshoot_pct']:.2f} %, "
            f"steady-state error {_num(st['steady_state_error_deg'])}°, peak "
            f"{st['peak_deg']:.2f}° (offset-corrected)"
        )
    for k, d in enumerate(c.get("disturbances", []), 1):
        back = d["recovery_s"]
        lines.append(
            f"  disturbance {k} holding {d['target_deg']:.1f}° at {d['t_start']:.3f} s: peak "
            f"{d['peak_deviation_deg']:+.2f}° after {d['peak_time_s']:.3f} s, "
            + (
                f"back within ±{d['band_deg']:.2f}° after {back:.3f} s"
                if back is not None
                else "not back within the band before the hold ended"
            )
        )
    return lines


def _config_line(cfg: dict[str, Any] | None) -> str:
    if cfg is None:
        return "config: not recorded"
    c = cfg["control"]
    steps = len(c["profile"])
    target = f"profile of {steps} steps" if steps else f"{c['setpoint_deg']}°"
    return (
        f"config as run: setpoint {target}; kp {c['kp']} ki {c['ki']} kd {c['kd']} "
        f"ks {c['ks']}, D filter {c['d_filter_hz']} Hz, i_limit {c['i_limit']}"
        f"{'; model feed-forward' if cfg.get('model') else ''} (--json for all of it)"
    )


def _deg(x: float | None) -> str:
    return "—" if x is None else f"{math.degrees(x):7.2f}°"
