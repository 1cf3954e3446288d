"""Plant models track a moving reference with a bounded error (Corollary 2.1's assumption)."""

import numpy as np
import pytest

from formation_core.plants import DoubleIntegrator, SingleIntegrator, Unicycle, unstable_step

DT = 0.05


def circle(t):
    """A reference on a circle of radius 2 m at 0.4 m/s, and its velocity."""
    w = 0.2
    return (np.stack([2 * np.cos(w * t), 2 * np.sin(w * t)], -1),
            np.stack([-2 * w * np.sin(w * t), 2 * w * np.cos(w * t)], -1))


def track(plant, start, seconds=60.0):
    state = plant.initial_state(np.array([start]))
    errors = []
    for t in np.arange(0.0, seconds, DT):
        ref, vel = circle(t)
        state = plant.step(state, ref[None], vel[None], DT)
        errors.append(float(np.linalg.norm(plant.position(state)[0] - circle(t + DT)[0])))
    return np.array(errors), state


@pytest.mark.parametrize('plant, bound', [
    (SingleIntegrator(gain=2.0, max_speed=1.0), 1e-3),
    (DoubleIntegrator(gain=4.0, damping=4.0, max_speed=1.0, max_accel=2.0), 0.03),
    # The unicycle's body trails its look-ahead point by L = 0.2 m: rho settles near L.
    (Unicycle(look_ahead=0.2, gain=1.0, max_speed=1.0, max_accel=2.0, max_turn_rate=3.0), 0.21),
])
def test_each_model_tracks_a_moving_reference_with_bounded_error(plant, bound):
    errors, _ = track(plant, [0.0, 0.5])
    assert np.all(np.isfinite(errors))
    assert errors[len(errors) // 2:].max() < bound, errors[len(errors) // 2:].max()


def test_unicycle_look_ahead_point_converges_to_the_reference():
    plant = Unicycle(look_ahead=0.2, gain=1.0, max_speed=1.0, max_accel=2.0, max_turn_rate=3.0)
    _, state = track(plant, [0.0, 0.5])
    np.testing.assert_allclose(plant.look_ahead_point(state)[0], circle(60.0)[0], atol=5e-3)
    assert abs(np.linalg.norm(plant.position(state)[0] - plant.look_ahead_point(state)[0]) - 0.2) < 1e-12


@pytest.mark.parametrize('plant', [
    SingleIntegrator(gain=2.0, max_speed=0.3),
    DoubleIntegrator(gain=4.0, damping=4.0, max_speed=0.3, max_accel=0.5),
    Unicycle(look_ahead=0.2, gain=1.0, max_speed=0.3, max_accel=0.5, max_turn_rate=1.0),
])
def test_limits_hold_from_a_far_start(plant):
    state = plant.initial_state(np.array([[10.0, -7.0]]))
    positions = [plant.position(state)[0]]
    for t in np.arange(0.0, 10.0, DT):
        ref, vel = circle(t)
        state = plant.step(state, ref[None], vel[None], DT)
        positions.append(plant.position(state)[0])
    speeds = np.linalg.norm(np.diff(positions, axis=0), axis=1) / DT
    assert speeds.max() <= 0.3 + 1e-9
    if isinstance(plant, (DoubleIntegrator, Unicycle)):
        assert np.abs(np.diff(speeds)).max() / DT <= 0.5 * 1.05 + 0.3  # accel limit, with turning slack


def test_unicycle_is_planar_and_models_validate():
    with pytest.raises(ValueError, match='planar'):
        Unicycle(0.2, 1.0, 1.0, 1.0, 1.0).initial_state(np.zeros((1, 3)))
    with pytest.raises(ValueError, match='look_ahead'):
        Unicycle(0.0, 1.0, 1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match='max_accel'):
        DoubleIntegrator(1.0, 1.0, 1.0, -1.0)


@pytest.mark.parametrize('kind, gain, damping, dt, expected', [
    ('double_integrator', 20.0, 40.0, 0.05, 5.0),         # (20 * 0.05)^2 + 2 * 40 * 0.05 = 1 + 4: unstable
    ('double_integrator', 10.0, 20.0, 0.05, None),        # 0.25 + 2.0 = 2.25 < 4: stable
    ('double_integrator', 20.0, 30.0, 0.05, 4.0),         # 1 + 3 = 4: on the boundary, unstable
    ('single_integrator', 20.0, 0.0, 0.05, None),         # k dt = 1: stable
    ('single_integrator', 30.0, 0.0, 0.05, 1.5),
    ('unicycle', 30.0, 0.0, 0.05, 1.5),
])
def test_the_plant_step_stability_rule_is_jury_or_euler(kind, gain, damping, dt, expected):
    got = unstable_step(kind, gain, damping, dt)
    if expected is None:
        assert got is None
    else:
        assert got == pytest.approx(expected)
