"""``formation check SCENARIO [--tracking-bound RHO]``: validate a scenario; Section 3.1's pre-run certificate."""

from __future__ import annotations

import argparse

import numpy as np

from formation_core.certificate import global_keeping_certificate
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
    return 0
