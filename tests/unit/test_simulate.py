"""Unit tests of formation_core.simulate (Theorem 2.1, Corollary 2.1) and formation_core.plants.

Scenarios are built directly from the dataclasses of formation_core.scenario, not from YAML.
"""

import numpy as np
import pytest

from formation_core.formation import Formation, pair_distances, regular_polygon, regular_polygon_positions
from formation_core.paths import Circle, Sinusoid, StraightLine, leader_rate
from formation_core.plants import PerfectTracking, SingleIntegrator
from formation_core.scenario import LeaderSpec, Rates, RobotModel, RobotSpec, Scenario
from formation_core.sensing import GraphClass
from formation_core.simulate import simulate


def make_scenario(
    formation: Formation,
    positions: np.ndarray,
    path,
    c: float,
    *,
    model: str = 'perfect',
    ranges=100.0,
    control_hz: float = 20.0,
    c0: float = 0.2,
    alpha0: float = 0.5,
    alpha=1.0,
    duration: float = 30.0,
    tracking_gain: float = 2.0,
    max_speed: float = 1.0,
) -> Scenario:
    """A Scenario from its dataclasses: robot k has id k, start ``positions[k]`` [m; world]."""
    positions = np.asarray(positions, dtype=float)
    m, n = positions.shape
    ranges = np.broadcast_to(np.asarray(ranges, dtype=float), (m,))
    alpha = np.broadcast_to(np.asarray(alpha, dtype=float), (m,))
    robots = tuple(RobotSpec(id=k, initial_position=positions[k].copy(), sensing_range=float(ranges[k]),
                             alpha=float(alpha[k])) for k in range(m))
    return Scenario(
        name='unit', dimension=n, robots=robots, formation=formation,
        leader=LeaderSpec(path=path, s0_initial=0.0, c0=c0, alpha0=alpha0), c=c,
        robot_model=RobotModel(type=model, tracking_gain=tracking_gain, max_speed=max_speed),
        rates=Rates(control_hz=control_hz, leader_hz=control_hz, sensor_hz=control_hz, monitor_hz=1.0),
        duration=duration, stale_timeout=1.0)


def perturbed_start(path, m: int, side: float, noise: float, rng: np.random.Generator) -> np.ndarray:
    """The target polygon around x0(0), randomly rotated, plus Gaussian noise [m; world]."""
    shape = regular_polygon_positions(m, side, rotation=rng.uniform(0.0, 2.0 * np.pi))
    return path.position(0.0) + shape + rng.normal(scale=noise, size=(m, 2))


SINUSOID = Sinusoid(origin=np.zeros(2), amplitude=1.0, period=10.0)
TRIANGLE = regular_polygon(3, 1.0, 'all', 1.0, leader_weight=1.0)  # Example 2.1
HEXAGON = regular_polygon(6, 1.0, 'all')                             # Figure 2, side 1
CASES = {
    # name: (formation, c [1/s], duration [s], start noise [m])
    'triangle': (TRIANGLE, 0.5, 30.0, 0.3),
    'hexagon': (HEXAGON, 0.1, 40.0, 0.3),
}


def check_converges(result, f_ratio: float = 1e-6):
    f = result.formation_value_reference
    assert f[0] > 0.0
    assert f[-1] < f_ratio * f[0], f[-1] / f[0]
    return f[-1] / f[0]


# --- Theorem 2.1: perfect tracking, full sensing ------------------------------------------------

@pytest.mark.parametrize('seed', range(3))
@pytest.mark.parametrize('case', sorted(CASES))
def test_theorem_2_1_value_non_increasing_and_to_zero(case, seed):
    form, c, duration, noise = CASES[case]
    rng = np.random.default_rng(400 + seed)
    start = perturbed_start(SINUSOID, form.size, 1.0, noise, rng)
    result = simulate(make_scenario(form, start, SINUSOID, c), duration=duration, full_sensing=True)
    f = result.formation_value_reference
    steps = int(round(duration * 20.0))
    assert f.shape == (steps + 1,)
    assert np.all(np.diff(f) <= 1e-12 * f[0]), np.max(np.diff(f)) / f[0]
    check_converges(result)
    # Perfect tracking: robots on their references, rho = 0, F of the true positions is F(x~_d).
    np.testing.assert_allclose(result.positions, result.references, rtol=0, atol=1e-12)
    np.testing.assert_allclose(result.tracking_error, 0.0, atol=1e-12)
    np.testing.assert_allclose(result.formation_value_true, f, rtol=1e-6, atol=1e-12 * f[0])
    assert np.all(result.graph_class == int(GraphClass.GLOBAL))
    # The robots end in the target shape around the leader.
    x_tilde = result.positions[-1] - result.leader[-1]
    np.testing.assert_allclose(pair_distances(x_tilde, form), form.distances, rtol=1e-3)


def test_theorem_2_1_on_3d_positions():
    form = regular_polygon(4, 1.0, 'all', 1.0, leader_weight=0.5, dimension=3)
    path = StraightLine(start=np.zeros(3), direction=np.array([1.0, 0.0, 0.2]))
    rng = np.random.default_rng(410)
    start = regular_polygon_positions(4, 1.0, dimension=3) + rng.normal(scale=0.3, size=(4, 3))
    result = simulate(make_scenario(form, start, path, 0.3), duration=30.0, full_sensing=True)
    f = result.formation_value_reference
    assert result.positions.shape == (601, 4, 3)
    assert np.all(np.diff(f) <= 1e-12 * f[0])
    check_converges(result)


# --- Corollary 2.1: bounded tracking error -----------------------------------------------------

@pytest.mark.parametrize('seed', range(3))
@pytest.mark.parametrize('case', sorted(CASES))
def test_corollary_2_1_single_integrator(case, seed):
    form, c, duration, noise = CASES[case]
    rng = np.random.default_rng(420 + seed)
    start = perturbed_start(SINUSOID, form.size, 1.0, noise, rng)
    scenario = make_scenario(form, start, SINUSOID, c, model='single_integrator')
    result = simulate(scenario, duration=duration, full_sensing=True)
    rho = result.tracking_error
    assert np.all(np.isfinite(rho))
    assert rho.max() < 0.5, rho.max()  # bounded (Corollary 2.1's assumption holds)
    check_converges(result)
    assert result.formation_value_true[-1] < 1e-6 * result.formation_value_reference[0]
    assert rho[-1].max() < 1e-6  # the error dies out once the references settle
    # The plant respects its speed limit in the world frame.
    speeds = np.linalg.norm(np.diff(result.positions, axis=0), axis=-1) * 20.0
    assert speeds.max() <= 1.0 + 1e-9
    if case == 'hexagon':
        assert rho.max() > 1e-3  # saturation makes the plant lag: this is not perfect tracking


# --- simulator bookkeeping ------------------------------------------------------------------

def test_result_shapes_and_leader_motion():
    rng = np.random.default_rng(430)
    start = perturbed_start(SINUSOID, 3, 1.0, 0.2, rng)
    result = simulate(make_scenario(TRIANGLE, start, SINUSOID, 0.5, c0=0.3), duration=5.0, full_sensing=True)
    t = 101
    assert result.time.shape == (t,)
    np.testing.assert_allclose(result.time, np.arange(t) * 0.05, rtol=1e-12, atol=1e-12)
    assert result.positions.shape == result.references.shape == (t, 3, 2)
    assert result.leader.shape == (t, 2) and result.s0.shape == (t,)
    assert result.tracking_error.shape == result.limited.shape == (t, 3)
    assert result.adjacency.shape == (t, 3, 3) and result.adjacency.dtype == bool
    assert result.graph_class.shape == (t,)
    np.testing.assert_array_equal(result.positions[0], start)
    np.testing.assert_allclose(result.leader, SINUSOID.position(result.s0), rtol=1e-12, atol=1e-12)
    # rho = 0 under perfect tracking, so ds0/dt = c0 / |p0'|: the leader moves 0.3 m/s along the path.
    ds = np.diff(result.s0)
    rates = np.array([leader_rate(SINUSOID, s, 0.0, 0.3, 0.5) for s in result.s0[:-1] + 0.5 * ds])
    np.testing.assert_allclose(ds / 0.05, rates, rtol=1e-3)
    assert result.final_class is GraphClass.GLOBAL


def test_leader_slows_down_with_tracking_error():
    # A start far from the shape with a slow plant: rho_a > 0 and the leader covers less path.
    path = StraightLine(start=np.zeros(2), direction=np.array([1.0, 0.0]))
    rng = np.random.default_rng(431)
    start = regular_polygon_positions(6, 1.0) + rng.normal(scale=1.0, size=(6, 2))
    fast = simulate(make_scenario(HEXAGON, start, path, 0.1, c0=0.2), duration=5.0, full_sensing=True)
    slow = simulate(make_scenario(HEXAGON, start, path, 0.1, c0=0.2, model='single_integrator',
                                  max_speed=0.3), duration=5.0, full_sensing=True)
    assert slow.tracking_error.max() > 0.05
    np.testing.assert_allclose(fast.s0[-1], 0.2 * 5.0, rtol=1e-12)
    assert slow.s0[-1] < fast.s0[-1] - 1e-3


def test_simulate_does_not_mutate_scenario_positions():
    rng = np.random.default_rng(432)
    start = perturbed_start(SINUSOID, 3, 1.0, 0.2, rng)
    scenario = make_scenario(TRIANGLE, start, SINUSOID, 0.5)
    before = scenario.initial_positions.copy()
    simulate(scenario, duration=1.0)
    np.testing.assert_array_equal(scenario.initial_positions, before)


def test_initial_positions_override():
    rng = np.random.default_rng(433)
    scenario = make_scenario(TRIANGLE, perturbed_start(SINUSOID, 3, 1.0, 0.2, rng), SINUSOID, 0.5)
    other = perturbed_start(SINUSOID, 3, 1.0, 0.2, rng)
    result = simulate(scenario, duration=1.0, initial_positions=other)
    np.testing.assert_array_equal(result.positions[0], other)


def test_disconnected_start_stays_disconnected():
    # Two triangles 20 m apart with 3 m ranges: nobody senses across, each half settles on its own.
    form = regular_polygon(6, 1.0, 'all')
    x = regular_polygon_positions(6, 1.0)
    start = np.concatenate([x[:3], x[3:] + np.array([20.0, 0.0])])
    path = Circle(center=np.zeros(2), radius=5.0)
    result = simulate(make_scenario(form, start, path, 0.1, ranges=3.0), duration=10.0)
    assert np.all(result.graph_class == int(GraphClass.DISCONNECTED))
    assert result.final_class is GraphClass.DISCONNECTED
    f = result.formation_value_reference
    assert f[-1] > 0.5 * f[0]  # the global formation cannot be reached


def test_weakly_connected_start():
    # Robot 1 senses robot 0 (range 2) but not the reverse (range 0.5): Sec. 3.2's weak case.
    form = regular_polygon(2, 1.5, 'all')
    start = np.array([[0.0, 0.0], [1.2, 0.0]])
    path = StraightLine(start=np.zeros(2), direction=np.array([1.0, 0.0]))
    result = simulate(make_scenario(form, start, path, 0.5, ranges=[0.5, 2.0]), duration=2.0)
    assert GraphClass(int(result.graph_class[0])) is GraphClass.WEAKLY_CONNECTED
    np.testing.assert_array_equal(result.adjacency[0], [[False, False], [True, False]])
    # Only robot 1 moves (in the leader frame): robot 0 has nobody to descend against.
    x_tilde = result.references - result.leader[:, None, :]
    np.testing.assert_allclose(x_tilde[:, 0], np.broadcast_to(x_tilde[0, 0], (41, 2)), atol=1e-12)
    assert abs(x_tilde[-1, 1, 0] - x_tilde[0, 1, 0]) > 0.1


# --- plants ---------------------------------------------------------------------------------

def test_single_integrator_respects_max_speed():
    plant = SingleIntegrator(gain=2.0, max_speed=1.0)
    rng = np.random.default_rng(440)
    for _ in range(50):
        x = rng.normal(scale=5.0, size=(6, 3))
        ref = rng.normal(scale=5.0, size=(6, 3))
        vel = rng.normal(scale=2.0, size=(6, 3))
        u = plant.command(x, ref, vel)
        assert np.all(np.linalg.norm(u, axis=1) <= 1.0 + 1e-12)
        raw = vel + 2.0 * (ref - x)
        raw_speed = np.linalg.norm(raw, axis=1)
        # Saturation keeps the direction and clips the speed to max_speed exactly.
        np.testing.assert_allclose(np.linalg.norm(u, axis=1), np.minimum(raw_speed, 1.0), rtol=1e-12)
        np.testing.assert_allclose(u * raw_speed[:, None], raw * np.linalg.norm(u, axis=1)[:, None],
                                   rtol=1e-10, atol=1e-12)
        x1 = plant.step(x, ref, vel, 0.05)
        assert np.all(np.linalg.norm(x1 - x, axis=1) <= 0.05 * (1.0 + 1e-12))


def test_single_integrator_tracks_moving_reference():
    plant = SingleIntegrator(gain=2.0, max_speed=10.0)
    dt = 0.05
    vel = np.array([[0.3, -0.1]])
    ref = np.array([[1.0, 1.0]])
    x = plant.initial_state(np.array([[0.0, 0.0]]))
    err0 = np.linalg.norm(ref - x)
    for k in range(1, 61):
        x = plant.step(x, ref, vel, dt)
        ref = ref + dt * vel
        # Unsaturated with feed-forward: the error contracts by (1 - k dt) each tick.
        np.testing.assert_allclose(np.linalg.norm(ref - plant.position(x)), err0 * (1.0 - 2.0 * dt) ** k,
                                   rtol=1e-9)
    # On the reference it stays on it.
    x = ref.copy()
    np.testing.assert_allclose(plant.step(x, ref, vel, dt), ref + dt * vel, rtol=1e-14)


def test_perfect_tracking_follows():
    plant = PerfectTracking()
    rng = np.random.default_rng(441)
    state = plant.initial_state(rng.normal(size=(4, 2)))
    ref = rng.normal(size=(4, 2))
    vel = rng.normal(size=(4, 2))
    nxt = plant.step(state, ref, vel, 0.1)
    np.testing.assert_allclose(plant.position(nxt), ref + 0.1 * vel, rtol=1e-15)
    # Whatever the state was.
    np.testing.assert_allclose(plant.step(state + 100.0, ref, vel, 0.1), nxt, rtol=1e-15)


@pytest.mark.parametrize('kwargs, field', [
    (dict(gain=0.0, max_speed=1.0), 'gain'),
    (dict(gain=np.inf, max_speed=1.0), 'gain'),
    (dict(gain=1.0, max_speed=-1.0), 'max_speed'),
    (dict(gain=1.0, max_speed=np.nan), 'max_speed'),
])
def test_single_integrator_rejects_bad_fields(kwargs, field):
    with pytest.raises(ValueError, match=field):
        SingleIntegrator(**kwargs)


def test_robot_model_plant():
    assert isinstance(RobotModel('perfect', 2.0, 1.0).plant(), PerfectTracking)
    plant = RobotModel('single_integrator', 2.0, 1.5).plant()
    assert isinstance(plant, SingleIntegrator)
    assert plant.gain == 2.0 and plant.max_speed == 1.5
