"""``formation check SCENARIO [--tracking-bound RHO]``: validate a scenario; Section 3.1's pre-run certificate."""

from __future__ import annotations

import argparse
import math

import numpy as np

from formation_core.certificate import global_keeping_certificate
from formation_core.safety import ACCELERATION_LIMITED, noise_margin, reaction_range
from formation_core.scenario import load_scenario

from ..scenario_files import resolve_scenario


def add_check_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``check SCENARIO [--tracking-bound RHO]``."""
    p = subparsers.add_parser('check', help="validate a scenario and check Section 3.1's condition")
    p.add_argument('scenario')
    p.add_argument('--tracking-bound', type=float, default=0.0, help='rho, bound on tracking errors [m]')
    p.set_defaults(handler=run_check)
    return p


def run_check(args: argparse.Namespace) -> int:
    """``formation check``: one line per formation pair with its margin, and the verdict."""
    scenario = load_scenario(resolve_scenario(args.scenario))
    x_tilde0 = scenario.initial_positions - scenario.initial_leader_position()
    cert = global_keeping_certificate(x_tilde0, scenario.formation, scenario.sensing_ranges, args.tracking_bound)
    ids = scenario.ids
    print(f'scenario {scenario.name}: valid; {scenario.size} robots, {len(cert.pairs)} formation pairs, '
          f'F(x~(0)) = {cert.initial_value:.4g} m^4')
    print('pair      eps_ij [m]  min(delta_i, delta_j) - 2 rho [m]  margin [m]')
    for (i, j), b, a, mgn in zip(cert.pairs, cert.bound, cert.allowed, cert.margin):
        print(f'{ids[i]:>3}-{ids[j]:<3}  {b:10.4f}  {a:33.4f}  {mgn:+10.4f}')
    verdict = 'HOLDS: global formation keeping is guaranteed' if cert.holds else \
        f'does not hold (worst margin {np.min(cert.margin):+.4f} m): global keeping is not guaranteed'
    print(f'Section 3.1 condition {verdict}')
    if scenario.safety is not None:
        _check_safety(scenario)
    if scenario.world is not None:
        _check_world(scenario)
    return 0


def _check_world(scenario) -> None:
    """The physics world in one line, and whether the barrier's D keeps the bodies apart: two
    bodies' footprints touch when their centres are ``2 body_radius`` apart."""
    world = scenario.world
    kinds = [world.base_of(int(i)) for i in scenario.ids]
    touch = 2.0 * world.body_radius
    print(f'physics world ({world.engine}): {kinds.count("diff_drive")} diff-drive and {kinds.count("holonomic")} '
          f'holonomic bodies, {world.steps_per_tick(scenario.rates.control_hz)} steps of {world.timestep:g} s per '
          f'control period; two bodies touch at {touch:.3f} m between centres')
    if scenario.safety is not None:
        print(f'D = {scenario.safety.radius:g} m ' + ('keeps the bodies apart, by the margin a body lags its command'
                                                     if scenario.safety.radius > touch else
                                                     '<= that: the barrier does not keep the bodies out of contact'))


def _check_safety(scenario) -> None:
    """Whether each robot's range leaves room to react: ``delta_i >= D + 2 s_i``, with s_i the
    robot's stopping distance at its speed limit, ``v_max dt`` plus ``v_max^2 / (2 a_max)`` for a
    plant with an acceleration limit (formation_core.safety.reaction_range), and how much D must
    grow for the scenario's sensing noise."""
    safety, dt = scenario.safety, 1.0 / scenario.rates.control_hz
    print(f'collision barrier: D = {safety.radius:g} m, gamma = {safety.gain:g} 1/s; each robot needs '
          'delta_i >= D + 2 (v_max dt [+ v_max^2 / (2 a_max) with an acceleration limit])')
    print('robot  delta_i [m]  needed [m]  margin [m]')
    ok = True
    for robot, model in zip(scenario.robots, scenario.robot_models):
        accel = model.max_accel if model.type in ACCELERATION_LIMITED else math.inf
        need = reaction_range(safety.radius, model.max_speed, dt, accel)
        ok &= robot.sensing_range >= need
        print(f'{robot.id:>5}  {robot.sensing_range:11.4f}  {need:10.4f}  {robot.sensing_range - need:+10.4f}')
    print('every robot can react: the barrier keeps every pair >= D apart' if ok else
          'some robot cannot react in time: the barrier does not guarantee D for its pairs')
    sensing = scenario.sensing
    grow = noise_margin(sensing.model.noise_std, sensing.model.noise_std_per_m, safety.radius, scenario.dimension)
    if grow > 0:
        print(f'sensing noise: D must grow by 3 sigma sqrt(n) = {grow:.4f} m (to {safety.radius + grow:.4f} m) for '
              'the true distance to stay >= D in 99 % of the draws')
