"""Unit tests of formation_core.potentials (Section 3.3's cut-off social potential), its law
selection in scenarios, the local law in the batch simulator, and the robot agent's parameters."""

import dataclasses

import numpy as np
import pytest

from formation_core.formation import regular_polygon
from formation_core.paths import StraightLine
from formation_core.potentials import (
    NeighbourTerms,
    SocialPotential,
    advance_social,
    min_pairwise_distance,
    neighbour_terms,
    pair_energy,
    pair_hessian_bound,
    social_curvature_bound,
    social_terms_for_robot,
    social_value_and_gradient,
    total_potential,
)
from formation_core.scenario import (
    GRADIENT_LAW,
    CoordinationLaw,
    LeaderSpec,
    Rates,
    RobotModel,
    RobotSpec,
    Scenario,
    ScenarioError,
    parse_law,
    scenario_from_dict,
)
from formation_core.sensing import GraphClass
from formation_core.simulate import simulate

POTENTIALS = {
    'default': SocialPotential(spacing=1.0),
    'wide_core_tether': SocialPotential(spacing=0.8, repulsion_width=0.9, gain=2.5, taper=0.5, leader_gain=0.3),
    'narrow_core': SocialPotential(spacing=1.5, repulsion_width=0.4, gain=0.7, taper=0.1),
}


def random_terms(rng, m, k, n, potential, ranges=None, p_sensed=0.8, scale=1.5) -> NeighbourTerms:
    others = rng.normal(scale=scale, size=(m, k, n))
    ranges = rng.uniform(0.5, 3.5, size=m) if ranges is None else ranges
    return neighbour_terms(others, rng.random((m, k)) < p_sensed, ranges, potential)


def numerical_gradient(y, terms, h=1e-6):
    m, n = y.shape
    g = np.zeros_like(y)
    for a in range(n):
        e = np.zeros(n)
        e[a] = h
        g[:, a] = (social_value_and_gradient(y + e, terms)[0] - social_value_and_gradient(y - e, terms)[0]) / (2 * h)
    return g


# --- the energy and its force -------------------------------------------------------------------

@pytest.mark.parametrize('n', [2, 3])
@pytest.mark.parametrize('name', sorted(POTENTIALS))
def test_force_is_the_negative_gradient_of_the_energy(name, n):
    rng = np.random.default_rng(11 + n)
    for _ in range(20):
        terms = random_terms(rng, 4, 6, n, POTENTIALS[name])
        y = rng.normal(scale=1.5, size=(4, n))
        _, grad = social_value_and_gradient(y, terms)
        np.testing.assert_allclose(grad, numerical_gradient(y, terms), rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize('name', sorted(POTENTIALS))
def test_radial_slope_is_the_derivative_of_the_pair_energy(name):
    p = POTENTIALS[name]
    for delta in (0.6 * p.spacing, 1.1 * p.spacing, 3.0 * p.spacing):
        r = np.linspace(0.01, 1.2 * delta, 400)
        h = 1e-6
        up, _ = pair_energy(r + h, delta, p.spacing, p.repulsion_width, p.gain, p.taper)
        um, _ = pair_energy(r - h, delta, p.spacing, p.repulsion_width, p.gain, p.taper)
        _, slope = pair_energy(r, delta, p.spacing, p.repulsion_width, p.gain, p.taper)
        np.testing.assert_allclose(slope * r, (up - um) / (2 * h), rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize('name', sorted(POTENTIALS))
def test_energy_and_force_are_exactly_zero_at_and_beyond_the_cut_off(name):
    p = POTENTIALS[name]
    delta = 2.0
    r = np.concatenate([[delta], delta + np.logspace(-12, 2, 50)])
    u, slope = pair_energy(r, delta, p.spacing, p.repulsion_width, p.gain, p.taper)
    assert np.all(u == 0.0) and np.all(slope == 0.0)
    # A robot whose every sensed neighbour is beyond its cut-off feels nothing (no leader gain).
    p0 = dataclasses.replace(p, leader_gain=0.0)
    directions = np.random.default_rng(3).normal(size=(5, 3))
    others = np.zeros(3) + directions / np.linalg.norm(directions, axis=1, keepdims=True) * (delta + 1e-9)
    value, grad = social_value_and_gradient(np.zeros((1, 3)), social_terms_for_robot(others, delta, p0))
    assert value[0] == 0.0 and np.all(grad == 0.0)


@pytest.mark.parametrize('name', sorted(POTENTIALS))
def test_cut_off_is_smooth_energy_and_slope_vanish_continuously(name):
    p = POTENTIALS[name]
    delta = 2.5 * p.spacing
    eps = np.array([1e-2, 1e-3, 1e-4])
    u, slope = pair_energy(delta - eps, delta, p.spacing, p.repulsion_width, p.gain, p.taper)
    # C^2 cut-off: U = O(eps^3) and U' = O(eps^2) as r -> delta.
    assert np.all(np.abs(u) <= 1e3 * p.gain * eps**3)
    assert np.all(np.abs(slope * (delta - eps)) <= 1e3 * p.gain * eps**2)


@pytest.mark.parametrize('name', sorted(POTENTIALS))
@pytest.mark.parametrize('delta_over_d', [0.5, 0.95, 1.05, 1.2, 2.0, 5.0])
def test_repulsive_below_r_min_attractive_between_d_and_the_cut_off(name, delta_over_d):
    p = POTENTIALS[name]
    delta = delta_over_d * p.spacing
    r_min = p.repulsive_below(delta)
    assert r_min == min(p.spacing, (1 - p.taper) * delta)
    y = np.zeros((1, 2))
    for r in np.linspace(1e-3, 0.999 * r_min, 25):
        # Neighbour at (r, 0): the force -grad on the observer at the origin must point to -x (away).
        _, grad = social_value_and_gradient(y, social_terms_for_robot([[r, 0.0]], delta, p))
        assert -grad[0, 0] < 0.0, r
    for r in np.linspace(p.spacing, delta, 27)[1:-1] if delta > p.spacing else []:
        _, grad = social_value_and_gradient(y, social_terms_for_robot([[r, 0.0]], delta, p))
        assert -grad[0, 0] > 0.0, r
    if delta <= p.spacing:   # sees no farther than the spacing: repulsive on all of (0, delta)
        r = np.linspace(1e-3, delta, 50)[:-1]
        assert np.all(pair_energy(r, delta, p.spacing, p.repulsion_width, p.gain, p.taper)[1] < 0)


@pytest.mark.parametrize('name', sorted(POTENTIALS))
def test_pair_equilibrium_is_the_spacing_when_the_taper_starts_beyond_it(name):
    p = POTENTIALS[name]
    delta = 1.01 * p.spacing / (1 - p.taper)
    _, slope = pair_energy(p.spacing, delta, p.spacing, p.repulsion_width, p.gain, p.taper)
    assert abs(slope) < 1e-12
    u = pair_energy(np.linspace(0.05, delta, 2001), delta, p.spacing, p.repulsion_width, p.gain, p.taper)[0]
    u_d = pair_energy(p.spacing, delta, p.spacing, p.repulsion_width, p.gain, p.taper)[0]
    assert u_d <= u.min() + 1e-12      # the minimum of the pair energy


def test_parameter_validation_names_the_field():
    for kwargs, field in [({'spacing': 0.0}, 'spacing'), ({'spacing': 1.0, 'repulsion_width': 0.2}, 'repulsion_width'),
                          ({'spacing': 1.0, 'gain': -1.0}, 'gain'), ({'spacing': 1.0, 'taper': 1.0}, 'taper'),
                          ({'spacing': 1.0, 'taper': 0.0}, 'taper'), ({'spacing': 1.0, 'leader_gain': -0.1}, 'leader_gain'),
                          ({'spacing': float('nan')}, 'spacing')]:
        with pytest.raises(ValueError, match=field):
            SocialPotential(**kwargs)
    assert SocialPotential(spacing=2.0).repulsion_width == 1.0
    with pytest.raises(ValueError, match='ranges'):
        neighbour_terms(np.zeros((1, 1, 2)), [[True]], [0.0], SocialPotential(1.0))


# --- the bounded step -------------------------------------------------------------------------------

@pytest.mark.parametrize('name', sorted(POTENTIALS))
def test_hessian_bound_covers_the_hessian_over_its_interval(name):
    p = POTENTIALS[name]
    rng = np.random.default_rng(5)
    h = 1e-5
    for _ in range(300):
        delta = rng.uniform(0.4, 4.0) * p.spacing
        lo = rng.uniform(0.0, 1.2 * delta)
        hi = lo + rng.uniform(0.0, 0.5)
        bound = pair_hessian_bound(lo, hi, delta, p.spacing, p.repulsion_width, p.gain, p.taper)
        r = rng.uniform(lo, hi)
        x = r * np.array([np.cos(1.0), np.sin(1.0)])
        terms = social_terms_for_robot(np.zeros((1, 2)), delta, dataclasses.replace(p, leader_gain=0.0))
        hess = np.zeros((2, 2))
        for a in range(2):
            e = np.zeros(2)
            e[a] = h
            hess[:, a] = (social_value_and_gradient((x + e)[None], terms)[1][0]
                          - social_value_and_gradient((x - e)[None], terms)[1][0]) / (2 * h)
        assert np.linalg.norm(hess, 2) <= bound * (1 + 1e-6) + 1e-6, (lo, hi, delta, r)


def test_curvature_bound_grows_with_reach_and_ignores_unsensed():
    rng = np.random.default_rng(8)
    terms = random_terms(rng, 5, 4, 2, POTENTIALS['default'])
    y = rng.normal(size=(5, 2))
    r0 = social_curvature_bound(y, terms)
    assert np.all(social_curvature_bound(y, terms, 0.3) >= r0)
    none = dataclasses.replace(terms, sensed=np.zeros_like(terms.sensed))
    np.testing.assert_array_equal(social_curvature_bound(y, none, 1.0), terms.leader_gain)


@pytest.mark.parametrize('n', [2, 3])
@pytest.mark.parametrize('name', sorted(POTENTIALS))
def test_one_step_never_increases_the_local_energy(name, n):
    rng = np.random.default_rng(21 + n)
    for trial in range(60):
        terms = random_terms(rng, 6, 5, n, POTENTIALS[name], scale=rng.uniform(0.3, 3.0))
        y = rng.normal(scale=rng.uniform(0.1, 3.0), size=(6, n))
        advance = rng.choice([1e-3, 0.05, 1.0, 100.0], size=6)     # large advances: the bound binds
        step = advance_social(y, terms, advance)
        before, _ = social_value_and_gradient(y, terms)
        after, _ = social_value_and_gradient(step.references, terms)
        np.testing.assert_array_equal(step.value, before)
        assert np.all(after <= before + 1e-12 * (1 + np.abs(before))), (trial, after - before)
        assert np.all(step.advanced <= advance) and np.all(step.limited == (step.advanced < advance))


def test_step_of_a_robot_that_senses_nothing_stays_put():
    terms = social_terms_for_robot(np.zeros((0, 2)), 2.0, SocialPotential(1.0))
    step = advance_social(np.array([[0.3, -0.2]]), terms, [0.05])
    np.testing.assert_array_equal(step.references, [[0.3, -0.2]])


def test_simultaneous_steps_with_a_uniform_range_descend_the_total_potential():
    # Uniform range: the law is gradient descent of Phi; the bounded simultaneous step lowers it.
    p = SocialPotential(spacing=1.0, leader_gain=0.05)
    delta = 2.2
    rng = np.random.default_rng(31)
    for _ in range(10):
        y = rng.uniform(-1.5, 1.5, size=(7, 2))
        phi = [total_potential(y, delta, p)]
        for _ in range(200):
            adj = np.linalg.norm(y[:, None] - y[None], axis=2) <= delta
            np.fill_diagonal(adj, False)
            y = advance_social(y, neighbour_terms(np.broadcast_to(y, (7, 7, 2)), adj, [delta] * 7, p),
                               np.full(7, 0.5)).references
            phi.append(total_potential(y, delta, p))
        assert np.all(np.diff(phi) <= 1e-12 * np.abs(phi[:-1])), np.diff(phi).max()


def test_min_pairwise_distance_matches_a_loop():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(7, 5, 3))
    oracle = [min(np.linalg.norm(x[t, i] - x[t, j]) for i in range(5) for j in range(i + 1, 5)) for t in range(7)]
    np.testing.assert_allclose(min_pairwise_distance(x), oracle, rtol=1e-15)
    assert min_pairwise_distance(np.zeros((4, 1, 2))).tolist() == [np.inf] * 4


# --- the law in the batch simulator --------------------------------------------------------------------

LINE = StraightLine(start=np.zeros(2), direction=np.array([1.0, 0.0]))


def local_scenario(positions, ranges=2.5, potential=SocialPotential(1.0), model='perfect') -> Scenario:
    """A hexagon-free little scenario from the dataclasses: robot k has id k and starts at
    ``positions[k]`` [m; world]; every robot runs ``potential``; F is a regular polygon of side 1."""
    positions = np.asarray(positions, dtype=float)
    m = len(positions)
    robots = tuple(RobotSpec(id=k, initial_position=positions[k].copy(), sensing_range=float(ranges), alpha=1.0)
                   for k in range(m))
    return Scenario(
        name='unit', dimension=2, robots=robots, formation=regular_polygon(m, 1.0),
        leader=LeaderSpec(path=LINE, s0_initial=0.0, c0=0.1, alpha0=0.5), c=0.5,
        robot_model=RobotModel(type=model, tracking_gain=2.0, max_speed=1.0),
        rates=Rates(control_hz=20.0, leader_hz=20.0, sensor_hz=20.0, monitor_hz=1.0),
        duration=10.0, stale_timeout=1.0, law=CoordinationLaw('social_potential', potential))


@pytest.mark.parametrize('model', ['perfect', 'single_integrator'])
def test_local_law_runs_collision_free_and_keeps_the_group_together(model):
    rng = np.random.default_rng(4)
    start = rng.uniform(-1.6, 1.6, size=(5, 2))
    while min_pairwise_distance(start[None])[0] < 0.6:
        start = rng.uniform(-1.6, 1.6, size=(5, 2))
    result = simulate(local_scenario(start, ranges=4.0, model=model), duration=20.0)
    assert result.pair_distance_min.shape == result.time.shape
    assert result.min_distance == result.pair_distance_min.min()
    assert result.min_distance > 0.5, result.min_distance       # no collision (spacing 1 m)
    assert result.final_class == GraphClass.GLOBAL
    final = min_pairwise_distance(result.positions[-1:])[0]
    assert 0.7 < final < 1.0                                      # packed at about the spacing


def test_local_law_three_robots_settle_in_an_equilateral_triangle_of_side_spacing():
    start = np.array([[0.4, -0.3], [0.1, 0.8], [-0.7, -0.2]])
    result = simulate(local_scenario(start, ranges=2.5, potential=SocialPotential(1.0, gain=2.0)), duration=30.0)
    d = np.linalg.norm(result.positions[-1][:, None] - result.positions[-1][None], axis=2)[np.triu_indices(3, 1)]
    np.testing.assert_allclose(d, 1.0, atol=1e-6)


def test_local_law_cannot_see_far_enough_so_the_group_falls_apart():
    start = 1.5 * np.array([[1.0, 0.0], [-0.5, 0.87], [-0.5, -0.87]])   # 2.6 m apart
    result = simulate(local_scenario(start, ranges=1.0), duration=5.0)
    np.testing.assert_allclose(result.positions[-1] - result.leader[-1], start, atol=1e-12)
    assert result.final_class == GraphClass.DISCONNECTED


def test_each_robot_runs_its_own_law():
    start = np.array([[0.0, 0.0], [1.3, 0.1], [0.4, 1.1]])
    pot = SocialPotential(1.0, gain=1.5)
    sc = local_scenario(start, ranges=3.0, potential=pot)
    robots = list(sc.robots)
    robots[1] = dataclasses.replace(robots[1], law=GRADIENT_LAW)
    mixed = dataclasses.replace(sc, robots=tuple(robots))
    assert [law.type for law in mixed.robot_laws] == ['social_potential', 'gradient', 'social_potential']
    one = simulate(mixed, duration=1.0 / sc.rates.control_hz)
    all_social = simulate(sc, duration=1.0 / sc.rates.control_hz)
    all_gradient = simulate(dataclasses.replace(sc, law=GRADIENT_LAW), duration=1.0 / sc.rates.control_hz)
    np.testing.assert_array_equal(one.references[1][[0, 2]], all_social.references[1][[0, 2]])
    np.testing.assert_array_equal(one.references[1][1], all_gradient.references[1][1])


# --- law selection in scenarios -------------------------------------------------------------------------

def scenario_data(**top):
    data = {
        'name': 'pot', 'dimension': 2, 'duration': 5.0,
        'robots': [{'id': i, 'initial_position': [float(i), 0.0], 'sensing_range': 2.0} for i in range(3)],
        'formation': {'shape': 'regular_polygon', 'side': 1.0},
        'leader': {'path': {'type': 'straight_line', 'start': [0.0, 0.0], 'direction': [1.0, 0.0]}, 'c0': 0.1},
        'reference': {'c': 0.5},
        'robot_model': {'type': 'perfect'},
        'rates': {'control_hz': 20.0, 'leader_hz': 20.0, 'sensor_hz': 20.0, 'monitor_hz': 10.0},
    }
    data.update(top)
    return data


def test_law_defaults_to_gradient_and_is_overridable_per_robot():
    assert scenario_from_dict(scenario_data()).robot_laws == (GRADIENT_LAW,) * 3
    data = scenario_data(law={'type': 'social_potential', 'spacing': 1.0, 'gain': 2.0})
    data['robots'][2]['law'] = {'type': 'gradient'}
    sc = scenario_from_dict(data)
    pot = SocialPotential(spacing=1.0, repulsion_width=0.5, gain=2.0, taper=0.2, leader_gain=0.0)
    assert sc.law == CoordinationLaw('social_potential', pot)
    assert sc.robot_laws == (sc.law, sc.law, GRADIENT_LAW)


@pytest.mark.parametrize('where, law, message', [
    ('top', {'type': 'potential'}, 'law.type: must be one of gradient, social_potential'),
    ('top', {'spacing': 1.0}, 'law.type: required field missing'),
    ('top', {'type': 'social_potential'}, 'law.spacing: required field missing'),
    ('top', {'type': 'social_potential', 'spacing': -1.0}, 'law.spacing: must be a finite number > 0, got -1.0'),
    ('top', {'type': 'social_potential', 'spacing': 1.0, 'taper': 1.5}, 'law.taper: must be a number in (0, 1)'),
    ('top', {'type': 'social_potential', 'spacing': 1.0, 'repulsion_width': 0.1}, 'law.repulsion_width: must be >= spacing / 4'),
    ('top', {'type': 'social_potential', 'spacing': 1.0, 'gain': 0}, 'law.gain: must be a finite number > 0'),
    ('top', {'type': 'social_potential', 'spacing': 1.0, 'leader_gain': -1.0}, 'law.leader_gain: must be a finite number >= 0'),
    ('top', {'type': 'social_potential', 'spacing': 1.0, 'range': 2.0}, 'law.range: unknown key'),
    ('top', {'type': 'gradient', 'spacing': 1.0}, 'law.spacing: unknown key'),
    ('top', 'gradient', 'law: must be a mapping'),
    ('robot', {'type': 'social_potential', 'spacing': 'one'}, "robots[1].law.spacing: must be a finite number > 0, got 'one'"),
])
def test_bad_law_fields_are_named(where, law, message):
    data = scenario_data()
    if where == 'top':
        data['law'] = law
    else:
        data['robots'][1]['law'] = law
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(data, 'x.yaml')
    assert str(info.value).startswith('x.yaml: ') and message in str(info.value), str(info.value)


def test_parse_law_is_the_scenario_parser():
    assert parse_law({'type': 'gradient'}) is GRADIENT_LAW
    with pytest.raises(ScenarioError, match='laws.local.spacing'):
        parse_law({'type': 'social_potential', 'spacing': 0.0}, 'laws.local', 'spec.yaml')
    with pytest.raises(ValueError, match='potential'):
        CoordinationLaw('social_potential')


# --- the robot agent's parameters ----------------------------------------------------------------------------

def test_robot_parameters_carry_the_law_and_the_config_validates_them():
    # robot_agent is this workspace's package (colcon-built; no skip: a missing one is an error). Imported
    # here, not at the top, so the pure formation_core tests above still run in a bare checkout.
    from robot_agent import config as agent_config
    data = scenario_data(law={'type': 'social_potential', 'spacing': 1.2, 'leader_gain': 0.1})
    data['robots'][0]['law'] = {'type': 'gradient'}
    sc = scenario_from_dict(data)
    params = agent_config.robot_parameters(sc, 1)
    assert params['coordination_law'] == 'social_potential' and params['sensing_range_m'] == 2.0
    assert params['potential_spacing_m'] == 1.2 and params['potential_repulsion_width_m'] == 0.6
    assert params['potential_leader_gain'] == 0.1 and params['potential_taper'] == 0.2
    assert all(isinstance(v, float) for k, v in params.items() if k.startswith('potential_'))
    gradient = agent_config.robot_parameters(sc, 0)
    assert gradient['coordination_law'] == 'gradient' and not any(k.startswith('potential_') for k in gradient)

    def build(**override):
        p = dict(params)
        p.update(override)
        return agent_config.RobotAgentConfig(
            robot_id=p['robot_id'], initial_position=p['initial_position_m'], control_rate_hz=p['control_rate_hz'],
            path_rate_c=p['path_rate_c_per_s'], alpha=p['alpha_per_m'], partner_ids=p['partner_ids'],
            partner_weights=p['partner_weights'], partner_distances=p['partner_distances_m'],
            leader_weight=p['leader_weight'], leader_distance=p['leader_distance_m'], plant_model=p['plant_model'],
            tracking_gain=p['tracking_gain_per_s'], max_speed=p['max_speed_mps'], stale_timeout=p['stale_timeout_s'],
            coordination_law=p['coordination_law'], sensing_range=p['sensing_range_m'],
            potential_spacing=p['potential_spacing_m'], potential_repulsion_width=p['potential_repulsion_width_m'],
            potential_gain=p['potential_gain'], potential_taper=p['potential_taper'],
            potential_leader_gain=p['potential_leader_gain'])

    assert build().potential() == sc.robot_laws[1].potential
    for override, name in [({'coordination_law': 'potential'}, 'coordination_law'),
                           ({'sensing_range_m': 0.0}, 'sensing_range_m'),
                           ({'sensing_range_m': float('inf')}, 'sensing_range_m'),
                           ({'potential_spacing_m': -1.0}, 'potential_spacing_m'),
                           ({'potential_repulsion_width_m': 0.1}, 'potential_repulsion_width_m'),
                           ({'potential_gain': 0.0}, 'potential_gain'),
                           ({'potential_taper': 1.0}, 'potential_taper'),
                           ({'potential_leader_gain': -0.5}, 'potential_leader_gain')]:
        with pytest.raises(ValueError, match=name):
            build(**override)
    build(coordination_law='gradient', sensing_range_m=0.0, potential_taper=5.0)   # unused by the gradient law
