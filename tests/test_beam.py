"""One model of the stand (rigd/core/beam.py): the simulated rig, the tune's batch
and the trajectory reference step the same beam, and give the same trajectory
for the same throttle."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rigd.config import PlantConfig
from rigd.core.beam import Beam, thrust_of
from rigd.core.trajectory import Dynamics
from rigd.sim.plant import BeamPlant, PlantState, beam_of
from rigd.tune.batch import BeamModel, per_inertia, step_plant

DT_S = 0.005


def throttle(k: int, hold: float) -> float:
    """A hold and a cut: a swing up past the held angle, the motor's lag, the drag
    and the fall."""
    return hold if k < 300 else 0.0


def model_of(p: PlantConfig) -> BeamModel:
    j, mgl, thrust, k_v, k_a, tau = (np.array([x, x]) for x in p.torques())
    return BeamModel(j, mgl, thrust, k_v, k_a, tau, np.full(2, p.thrust_k) if p.thrust_k else None)


@pytest.mark.parametrize(("thrust_k", "hold"), [(0.0, 0.06), (0.65, 0.1)])
def test_the_simulator_the_batch_and_the_reference_fly_the_same_beam(
    thrust_k: float, hold: float
) -> None:
    """400 periods of one throttle sequence, from rest, on the seed's beam: the
    simulated rig, the tune's batch (two loops) and the trajectory's Dynamics agree
    within 1e-12 rad (float and numpy sine may differ in their last bit)."""
    p = PlantConfig(thrust_k=thrust_k)
    plant = BeamPlant(p, PlantState())
    batch = per_inertia(model_of(p))
    dyn = Dynamics(**_fields(beam_of(p)))
    decay_half = np.full(2, math.exp(-0.5 * DT_S / p.motor_tau_s))
    th, om, um = np.zeros(2), np.zeros(2), np.zeros(2)
    ref, highest = (0.0, 0.0, 0.0), 0.0
    for k in range(400):
        u = throttle(k, hold)
        s = plant.step(u, DT_S)
        th, om, um = step_plant(batch, th, om, um, np.full(2, u), decay_half, DT_S)
        ref = dyn.step(*ref, u, DT_S)
        assert abs(s.theta - th[0]) <= 1e-12 and abs(s.theta - ref[0]) <= 1e-12, k
        assert abs(s.omega - om[1]) <= 1e-9 and abs(s.u_motor - ref[2]) <= 1e-15, k
        highest = max(highest, s.theta)
    assert math.radians(10) < highest < math.radians(175)  # it flew, and not into a stop


def _fields(b: Beam) -> dict[str, object]:  # type: ignore[type-arg]
    return {f: getattr(b, f) for f in Beam.__dataclass_fields__}


def test_the_thrust_curve_is_px4s_and_k_0_is_the_linear_beam_bit_for_bit() -> None:
    """f(u) = (1 − k)·u + k·u²: 0 and 1 at the ends for any k, 0.3375 at half
    throttle for k = 0.65; with k = 0 the same numbers as a beam without a curve."""
    curved = Beam(1.0, 1.0, 0.0, 0.0, 0.0, thrust_k=0.65)
    assert thrust_of(curved, 0.0) == 0.0 and thrust_of(curved, 1.0) == 1.0
    assert thrust_of(curved, 0.5) == pytest.approx(0.35 * 0.5 + 0.65 * 0.25)
    u = np.linspace(0.0, 1.0, 1001)
    zero = Beam(1.0, 1.0, 0.0, 0.0, 0.0, thrust_k=0.0)
    assert np.array_equal(thrust_of(zero, u), u)
