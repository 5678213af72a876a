"""The PID core: terms, derivative on measurement, anti-windup, bumpless start."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from rigd.core.pid import Pid, PidGains

G = PidGains(kp=0.3, ki=0.5, kd=0.05, d_filter_hz=1e6, i_limit=0.5)


def test_terms_add_up_and_are_exposed() -> None:
    """u = P + I + D + FF with each term as defined, inside the clamp."""
    pid = Pid(G)
    t = pid.update(setpoint=1.0, measurement=0.5, rate=0.2, ff=0.1, dt_s=0.01)
    assert t.p == pytest.approx(0.3 * 0.5)
    assert t.i == pytest.approx(0.5 * 0.5 * 0.01)
    assert t.d == pytest.approx(-0.05 * 0.2, rel=1e-4)
    assert t.ff == 0.1
    assert t.u == pytest.approx(t.p + t.i + t.d + t.ff)
    assert not t.saturated


def test_setpoint_step_does_not_kick_the_derivative() -> None:
    """D acts on the measured rate only: a setpoint jump leaves D unchanged."""
    pid = Pid(G)
    a = pid.update(0.0, 0.0, 0.0, 0.0, 0.005)
    b = pid.update(1.5, 0.0, 0.0, 0.0, 0.005)
    assert a.d == b.d == 0.0


def test_rate_filter_is_a_first_order_low_pass() -> None:
    """With a 10 Hz filter, a rate step reaches 1 − 1/e of its value after ≈ 16 ms."""
    pid = Pid(PidGains(0.0, 0.0, 1.0, d_filter_hz=10.0, i_limit=1.0, u_min=-10, u_max=10))
    tau = 1 / (2 * math.pi * 10.0)
    t = None
    for _ in range(round(tau / 1e-5)):
        t = pid.update(0.0, 0.0, 1.0, 0.0, 1e-5)
    assert t is not None and -t.d == pytest.approx(1 - math.exp(-1), abs=0.01)


def test_conditional_integration_stops_windup_at_saturation() -> None:
    """While the output is pinned at u_max by a positive error, I does not grow."""
    pid = Pid(G)
    for _ in range(5):
        pid.update(10.0, 0.0, 0.0, 0.0, 0.01)  # P alone saturates
    i_before = pid.i_term
    t = pid.update(10.0, 0.0, 0.0, 0.0, 0.01)
    assert t.saturated and t.u == 1.0
    assert pid.i_term == i_before


def test_integrator_limit() -> None:
    """|I| never exceeds i_limit, and the record says when it sits there."""
    pid = Pid(PidGains(0.0, 100.0, 0.0, 10.0, i_limit=0.2))
    t = None
    for _ in range(100):
        t = pid.update(1.0, 0.0, 0.0, 0.0, 0.01)
    assert t is not None and t.i == 0.2 and t.i_clamped


def test_output_clamped_to_zero_one() -> None:
    """Thrust is never negative and never above full."""
    pid = Pid(G)
    assert pid.update(-5.0, 0.0, 0.0, 0.0, 0.01).u == 0.0
    assert pid.update(5.0, 0.0, 0.0, 0.0, 0.01).u == 1.0


@given(
    st.lists(
        st.tuples(st.floats(-0.5, 2.0), st.floats(-0.5, 2.0), st.floats(-20, 20), st.floats(0, 1)),
        min_size=1,
        max_size=60,
    )
)
def test_integrator_never_asks_beyond_the_output_range(
    steps: list[tuple[float, float, float, float]],
) -> None:
    """After every update u_min ≤ I + FF ≤ u_max: at rest (FF = 0) D-term noise
    cannot drive I below zero while the clamped thrust cannot act."""
    pid = Pid(PidGains(kp=0.3, ki=50.0, kd=0.05, d_filter_hz=1e6, i_limit=0.5))
    for setpoint, theta, rate, ff in steps:
        t = pid.update(setpoint, theta, rate, ff, 0.005)
        assert -1e-12 <= t.i + ff <= 1.0 + 1e-12


def test_integrator_holds_no_deficit_at_rest() -> None:
    """Holding 0° (FF = 0) with the beam swinging slightly about the bottom and a
    noisy rate, I stays ≥ 0 (it used to creep negative and weaken the next step)."""
    pid = Pid(PidGains(kp=0.38, ki=0.21, kd=0.063, d_filter_hz=45.0, i_limit=0.5))
    for k in range(2000):
        theta = 0.01 * math.sin(k * 0.05)
        rate = 0.5 * math.cos(k * 0.05) + 0.8 * math.sin(k * 1.7)
        pid.update(0.0, theta, rate, 0.0, 0.005)
        assert pid.i_term >= 0.0


@given(st.floats(0.0, 1.0), st.floats(-3, 3), st.floats(-3, 3), st.floats(-5, 5), st.floats(0, 0.2))
def test_bumpless_seed(u: float, setpoint: float, theta: float, rate: float, ff: float) -> None:
    """After seeding, the first output equals the lift throttle (when reachable
    within the integrator limit and with I + FF inside the output range)."""
    pid = Pid(G)
    pid.seed(u, setpoint, theta, rate, ff)
    t = pid.update(setpoint, theta, rate, ff, 1e-9)
    need = u - G.kp * (setpoint - theta) + G.kd * rate - ff
    if abs(need) < G.i_limit - 1e-6 and 1e-6 < need + ff < 1 - 1e-6:
        assert t.u == pytest.approx(u, abs=1e-6)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_never_reaches_the_integrator(bad: float) -> None:
    """A NaN or infinite measurement holds the last output; I and the filter stay."""
    pid = Pid(G)
    good = pid.update(1.0, 0.5, 0.0, 0.1, 0.01)
    i, f = pid.i_term, pid.rate_filtered
    for args in ((bad, 0.5, 0.0), (1.0, bad, 0.0), (1.0, 0.5, bad)):
        held = pid.update(*args, ff=0.1, dt_s=0.01)
        assert held == good
    assert (pid.i_term, pid.rate_filtered) == (i, f)


# The trap of issue 14: the tuned gains (i_band 1.69°) at a 0° target, the beam 2.3°
# up, an integrator of +0.0138 left from the lift. Frozen outside the band, I held
# there for a minute: P (−0.011) + I gave just the throttle that holds the beam 2.3° up.
TRAP = PidGains(kp=0.27, ki=0.35, kd=0.05, d_filter_hz=50.0, i_limit=0.5, i_band=math.radians(1.69))


def test_outside_the_band_the_integrator_bleeds_toward_zero() -> None:
    """At the trap's error, I falls toward 0 at ki·band per second and stops there,
    never crossing; inside the band it integrates the error as before."""
    pid = Pid(TRAP)
    pid.i_term = 0.0138
    rate = TRAP.ki * TRAP.i_band
    t = pid.update(0.0, math.radians(2.3), 0.0, 0.0, 0.005)
    assert t.i == pytest.approx(0.0138 - rate * 0.005)
    for _ in range(round(0.0138 / rate / 0.005) + 10):
        t = pid.update(0.0, math.radians(2.3), 0.0, 0.0, 0.005)
    assert t.i == 0.0 and t.u == 0.0
    inside = pid.update(0.0, math.radians(1.0), 0.0, 0.0, 0.005)
    assert inside.i == 0.0  # would go negative, but I + FF stays ≥ u_min
    pid.i_term = 0.01
    inside = pid.update(0.5, 0.5 - math.radians(1.0), 0.0, 0.3, 0.005)
    assert inside.i == pytest.approx(0.01 + TRAP.ki * math.radians(1.0) * 0.005)


def test_no_equilibrium_held_away_from_the_target_outside_the_band() -> None:
    """The trap in closed loop, on the simulated rig's beam (rigd.sim.plant): start
    2.3° up, held, with the lift's integrator. The beam must come down to the target
    instead of staying there (with the integrator frozen it stays above 2°)."""
    from rigd.config import PlantConfig
    from rigd.sim.plant import BeamPlant, PlantState

    plant = BeamPlant(PlantConfig(), PlantState(theta=math.radians(2.3), u_motor=0.0051))
    pid = Pid(TRAP)
    pid.i_term = 0.0138
    theta_deg = []
    for _ in range(round(20.0 / 0.005)):
        s = plant.s
        u = pid.update(0.0, s.theta, s.omega, 0.0, 0.005).u
        for _ in range(5):
            plant.step(u, 0.001)
        theta_deg.append(math.degrees(plant.s.theta))
    assert abs(pid.i_term) < 1e-6
    assert max(abs(x) for x in theta_deg[-1000:]) < 1.69  # inside the band, swinging down


def test_a_lowered_ceiling_holds_the_integrator_to_it() -> None:
    """``u_max`` for one step clamps the output and I + FF to it: a ceiling of 0 at a
    0° setpoint (no feed-forward) leaves the integrator cleared."""
    pid = Pid(G)
    pid.i_term = 0.05
    t = pid.update(0.0, -0.01, 0.0, 0.0, 0.005, u_max=0.0)
    assert t.u == 0.0 and t.i == 0.0
    pid.i_term = 0.2
    t = pid.update(1.0, 0.9, 0.0, 0.1, 0.005, u_max=0.15)
    assert t.u == 0.15 and t.saturated and t.i + t.ff <= 0.15 + 1e-12
