"""``formation batch SCENARIO``: the ROS-free batch simulator on a scenario, the run summary as JSON."""

from __future__ import annotations

import argparse
import json

from formation_core.scenario import load_scenario
from formation_core.simulate import simulate
from formation_core.world import world_summary
from formation_ros.codes import class_label

from ..scenario_files import resolve_scenario


def add_batch_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``batch SCENARIO [--duration S] [--perfect-tracking]``."""
    p = subparsers.add_parser('batch', help='run a scenario on the ROS-free batch simulator')
    p.add_argument('scenario')
    p.add_argument('--duration', type=float)
    p.add_argument('--perfect-tracking', action='store_true', help='robots sit on their references')
    p.add_argument('--record-every', type=int, default=1, metavar='K',
                   help='keep every K-th tick (and the last) of the recorded arrays (default 1: every tick)')
    p.set_defaults(handler=run_batch)
    return p


def run_batch(args: argparse.Namespace) -> int:
    """``formation batch``: print F at start and end, the class timeline, s0 and the final positions."""
    scenario = load_scenario(resolve_scenario(args.scenario))
    # Record only what the summary prints: of the per-robot arrays the tracking error (F, the
    # classes, s0 and the final state are always kept).
    plant = None
    if scenario.world is not None and not args.perfect_tracking:   # the robots are bodies in its physics world
        from physics_world.plant import WorldPlant
        plant = WorldPlant(scenario)
    result = simulate(scenario, duration=args.duration, perfect_tracking=args.perfect_tracking,
                      record_every=args.record_every, record=('tracking_error',), world_plant=plant)
    f = result.formation_value_reference
    changes = [(0.0, result.graph_class[0])] + [
        (float(result.time[k]), result.graph_class[k]) for k in range(1, len(f))
        if result.graph_class[k] != result.graph_class[k - 1]]
    out = {
        'scenario': scenario.name, 'robots': scenario.size, 'duration_s': float(result.time[-1]),
        'formation_value_start': float(f[0]), 'formation_value_end': float(f[-1]),
        'final_graph_class': result.final_class.label,
        'class_timeline': [(t, class_label(c)) for t, c in changes],
        's0_start': float(result.s0[0]), 's0_end': float(result.s0[-1]),
        'max_tracking_error_m': float(result.tracking_error.max()),
        'final_positions_m': result.final_positions.round(6).tolist(),
        'min_inter_robot_distance_m': result.min_distance,
    }
    if scenario.safety is not None:
        # Each record stands for record_every ticks (the last may stand for fewer; counted in full).
        dt = float(result.time[1] - result.time[0]) if len(result.time) > 1 else 0.0
        out['safety'] = {
            'radius_m': scenario.safety.radius, 'gain_per_s': scenario.safety.gain,
            'held_s': {str(i): float(result.barrier_held[1:, k].sum() * dt) for k, i in enumerate(scenario.ids)},
            'infeasible_records': int(result.barrier_infeasible.any(axis=1).sum()),
        }
    if plant is not None:
        out['world'] = world_summary([r.contacts for r in plant.reports], [r.saturated for r in plant.reports],
                                     scenario.ids, 1.0 / scenario.rates.control_hz)
    print(json.dumps(out, indent=2))
    return 0
