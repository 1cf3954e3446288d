"""Unit tests of formation_core.paths: p0(s), p0'(s), eq. (9) and the leader's advance."""

import numpy as np
import pytest

from formation_core.paths import (
    Circle,
    Polyline,
    Sinusoid,
    StraightLine,
    advance_leader,
    leader_rate,
    leader_velocity,
)

PATHS = {
    'line_2d': StraightLine(start=[1.0, -2.0], direction=[0.6, 0.3]),
    'line_3d': StraightLine(start=[0.0, 1.0, 2.0], direction=[1.0, -2.0, 0.5]),
    'circle_2d': Circle(center=[1.0, 2.0], radius=3.0),
    'circle_3d': Circle(center=[0.0, 0.0, 1.5], radius=0.7),
    'sinusoid_2d': Sinusoid(origin=[0.0, 0.0], amplitude=1.0, period=10.0),
    'sinusoid_3d': Sinusoid(origin=[1.0, 0.0, 0.5], amplitude=2.0, period=4.0),
    'polyline_2d': Polyline(waypoints=[[0.0, 0.0], [3.0, 0.0], [3.0, 4.0], [-1.0, 1.0]]),
    'polyline_3d': Polyline(waypoints=[[0.0, 0.0, 0.0], [1.0, 2.0, 2.0], [1.0, 2.0, 5.0]]),
}


def arc_length(path, s_start: float, s_end: float, samples: int = 200001) -> float:
    """Arc length of p0 between two parameters, by a dense polygonal approximation (oracle)."""
    pts = path.position(np.linspace(s_start, s_end, samples))
    return float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))


@pytest.mark.parametrize('name', sorted(PATHS))
def test_derivative_matches_finite_differences(name):
    path = PATHS[name]
    rng = np.random.default_rng(201)
    s = rng.uniform(-5.0, 15.0, size=200)
    if isinstance(path, Polyline):
        # Stay away from the corners, where p0 is not differentiable.
        corners = path._cumulative
        s = s[np.min(np.abs(s[:, None] - corners[None, :]), axis=1) > 1e-3]
    h = 1e-6
    fd = (path.position(s + h) - path.position(s - h)) / (2.0 * h)
    d = path.derivative(s)
    assert d.shape == (len(s), path.dimension)
    assert path.position(s).shape == (len(s), path.dimension)
    np.testing.assert_allclose(d, fd, rtol=1e-6, atol=1e-8)
    assert np.all(np.linalg.norm(d, axis=-1) > 0.0)
    # Scalar s gives one point.
    assert path.position(0.3).shape == (path.dimension,)
    assert path.derivative(0.3).shape == (path.dimension,)


def test_path_shapes_by_hand():
    circle = PATHS['circle_3d']
    np.testing.assert_allclose(circle.position(np.pi / 2), [0.0, 0.7, 1.5], atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(circle.derivative(np.linspace(0, 6, 7)), axis=1), 0.7, rtol=1e-14)
    sinus = PATHS['sinusoid_2d']
    np.testing.assert_allclose(sinus.position(2.5), [2.5, 1.0], rtol=1e-14)
    np.testing.assert_allclose(sinus.derivative(0.0), [1.0, 2.0 * np.pi / 10.0], rtol=1e-14)
    line = PATHS['line_2d']
    np.testing.assert_allclose(line.position(2.0), [2.2, -1.4], rtol=1e-14)
    poly = PATHS['polyline_2d']
    assert poly.length == pytest.approx(3.0 + 4.0 + 5.0, rel=1e-14)
    np.testing.assert_allclose(poly.position(5.0), [3.0, 2.0], rtol=1e-14)
    np.testing.assert_allclose(poly.position(7.0), [3.0, 4.0], rtol=1e-14)
    np.testing.assert_allclose(poly.position(12.0), [-1.0, 1.0], rtol=1e-14, atol=1e-14)


def test_polyline_is_arc_length_parameterised():
    for name in ('polyline_2d', 'polyline_3d'):
        path = PATHS[name]
        s = np.linspace(-3.0, path.length + 3.0, 1001)
        np.testing.assert_allclose(np.linalg.norm(path.derivative(s), axis=-1), 1.0, rtol=1e-14)
        corners = path._cumulative
        for a, b in zip(corners[:-1], corners[1:]):
            seg = arc_length(path, a + 1e-9, b - 1e-9, 1001) + 2e-9
            np.testing.assert_allclose(seg, b - a, rtol=1e-9)
        np.testing.assert_allclose(np.diff(corners), np.linalg.norm(np.diff(path.waypoints, axis=0), axis=1),
                                   rtol=1e-14)


def test_polyline_extrapolates_beyond_ends():
    path = PATHS['polyline_2d']
    # Before the start: continue back along the first segment (+x direction).
    np.testing.assert_allclose(path.position(-2.0), [-2.0, 0.0], atol=1e-14)
    np.testing.assert_allclose(path.derivative(-2.0), [1.0, 0.0], atol=1e-14)
    # After the end: continue along the last segment (3,4) -> (-1,1), direction (-0.8, -0.6).
    beyond = path.length + 5.0
    np.testing.assert_allclose(path.position(beyond), [-1.0 - 4.0, 1.0 - 3.0], rtol=1e-13)
    np.testing.assert_allclose(path.derivative(beyond), [-0.8, -0.6], rtol=1e-14)
    path3 = PATHS['polyline_3d']
    np.testing.assert_allclose(path3.position(path3.length + 2.0), [1.0, 2.0, 7.0], rtol=1e-13)
    np.testing.assert_allclose(path3.position(-3.0), [-1.0, -2.0, -2.0], rtol=1e-13)


@pytest.mark.parametrize('name', sorted(PATHS))
def test_leader_rate_is_eq_9(name):
    path = PATHS[name]
    rng = np.random.default_rng(211)
    for _ in range(20):
        s0 = rng.uniform(-2.0, 12.0)
        rho_a = rng.uniform(0.0, 3.0)
        c0, alpha0 = rng.uniform(0.1, 2.0), rng.uniform(0.1, 2.0)
        expected = c0 / np.linalg.norm(path.derivative(s0)) * np.exp(-alpha0 * rho_a)
        np.testing.assert_allclose(leader_rate(path, s0, rho_a, c0, alpha0), expected, rtol=1e-14)
        # With rho_a = 0 the leader moves at c0 m/s in the world.
        v = leader_velocity(path, s0, leader_rate(path, s0, 0.0, c0, alpha0))
        np.testing.assert_allclose(np.linalg.norm(v), c0, rtol=1e-13)


@pytest.mark.parametrize('name', sorted(PATHS))
def test_rate_ratio_is_exp_of_aggregate_error(name):
    path = PATHS[name]
    for rho_a in (0.1, 0.5, 2.0):
        ratio = leader_rate(path, 1.3, rho_a, 0.7, 0.9) / leader_rate(path, 1.3, 0.0, 0.7, 0.9)
        np.testing.assert_allclose(ratio, np.exp(-0.9 * rho_a), rtol=1e-14)
        # The same ratio holds for the distance travelled over a short advance.
        ds = advance_leader(path, 1.3, rho_a, 0.7, 0.9, 1e-3) - 1.3
        ds0 = advance_leader(path, 1.3, 0.0, 0.7, 0.9, 1e-3) - 1.3
        np.testing.assert_allclose(ds / ds0, np.exp(-0.9 * rho_a), rtol=1e-3)


@pytest.mark.parametrize('name', ['circle_2d', 'circle_3d', 'sinusoid_2d', 'sinusoid_3d', 'line_3d', 'polyline_2d'])
def test_leader_moves_c0_metres_per_second_with_zero_error(name):
    path = PATHS[name]
    c0, duration, dt = 0.8, 10.0, 0.05
    s0 = 0.5
    for _ in range(int(round(duration / dt))):
        s0 = advance_leader(path, s0, 0.0, c0, 1.0, dt)
    np.testing.assert_allclose(arc_length(path, 0.5, s0), c0 * duration, rtol=5e-4)


def test_advance_leader_is_second_order_on_a_curved_path():
    # The midpoint rule: halving dt divides the arc-length error by about four.
    path = PATHS['sinusoid_3d']
    c0, duration = 0.8, 10.0
    errors = []
    for dt in (0.05, 0.025):
        s0 = 0.5
        for _ in range(int(round(duration / dt))):
            s0 = advance_leader(path, s0, 0.0, c0, 1.0, dt)
        errors.append(abs(arc_length(path, 0.5, s0, 400001) - c0 * duration))
    assert errors[0] < 2e-3 * c0 * duration
    assert 3.0 < errors[0] / errors[1] < 5.0, errors


def test_leader_slows_down_by_exp_factor_over_a_run():
    path = PATHS['sinusoid_2d']
    c0, alpha0, rho_a, duration, dt = 0.8, 0.7, 1.5, 10.0, 0.05
    s0 = 0.0
    for _ in range(int(round(duration / dt))):
        s0 = advance_leader(path, s0, rho_a, c0, alpha0, dt)
    np.testing.assert_allclose(arc_length(path, 0.0, s0), c0 * np.exp(-alpha0 * rho_a) * duration, rtol=1e-4)


def test_advance_leader_exact_on_constant_speed_paths():
    for name in ('line_2d', 'circle_2d', 'polyline_3d'):
        path = PATHS[name]
        speed = np.linalg.norm(path.derivative(0.2))
        s1 = advance_leader(path, 0.2, 0.4, 1.1, 0.5, 0.1)
        np.testing.assert_allclose(s1 - 0.2, 0.1 * 1.1 * np.exp(-0.5 * 0.4) / speed, rtol=1e-13)


@pytest.mark.parametrize('make, field', [
    (lambda: StraightLine(start=[0.0, 0.0], direction=[0.0, 0.0]), 'direction'),
    (lambda: StraightLine(start=[0.0, 0.0], direction=[1.0, 0.0, 0.0]), 'direction'),
    (lambda: StraightLine(start=[0.0], direction=[1.0]), 'start'),
    (lambda: Circle(center=[0.0, 0.0], radius=0.0), 'radius'),
    (lambda: Circle(center=[0.0, np.nan], radius=1.0), 'center'),
    (lambda: Sinusoid(origin=[0.0, 0.0], amplitude=1.0, period=-1.0), 'period'),
    (lambda: Sinusoid(origin=[0.0, 0.0], amplitude=np.inf, period=1.0), 'amplitude'),
    (lambda: Polyline(waypoints=[[0.0, 0.0]]), 'waypoints'),
    (lambda: Polyline(waypoints=[[0.0, 0.0], [0.0, 0.0], [1.0, 0.0]]), 'waypoints'),
])
def test_bad_path_fields_raise(make, field):
    with pytest.raises(ValueError, match=field):
        make()


def test_paths_do_not_freeze_caller_arrays():
    """Paths must not mutate their inputs (STYLE: inputs not mutated).

    Found: ``paths._vector`` and ``Polyline.__post_init__`` convert with ``np.asarray`` (no copy
    for float64 arrays) and then call ``setflags(write=False)``: the caller's own arrays become
    read-only as a side effect of building a path.
    """
    start, direction, center = np.zeros(2), np.array([1.0, 0.0]), np.zeros(3)
    origin, waypoints = np.zeros(2), np.array([[0.0, 0.0], [1.0, 0.0]])
    line = StraightLine(start=start, direction=direction)
    Circle(center=center, radius=1.0)
    Sinusoid(origin=origin, amplitude=1.0, period=2.0)
    Polyline(waypoints=waypoints)
    flags = {name: arr.flags.writeable for name, arr in (
        ('start', start), ('direction', direction), ('center', center), ('origin', origin),
        ('waypoints', waypoints))}
    assert all(flags.values()), f'caller arrays made read-only: {[k for k, v in flags.items() if not v]}'
    start[0] = 7.0  # the caller may reuse its array; the path keeps its own start
    np.testing.assert_array_equal(line.position(0.0), [0.0, 0.0])
