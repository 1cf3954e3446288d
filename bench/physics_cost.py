"""Physics world benchmark: the MuJoCo world's cost per robot tick, and lock-step graph runs with it.

1. **Physics per robot tick.** For N diff-drive bodies (the benchmark ring of
   :mod:`formation_core.ring`, 1 m apart, every body driving a circle), the wall time of one control
   period of the world (``World.advance``: 25 steps of 2 ms) divided by N, and of the batch
   simulator's world plant (each robot's odometry and command, then the period), median of
   ``--rounds`` rounds of 40 periods, one core.
2. **Lock-step with the world.** hexagon_mujoco (6 bodies, one process per robot) and the ring of 25
   (one process per robot, and all in one robot_host) and 100 (in one robot_host) on diff-drive bodies, run as fast as the
   machine allows: the real-time factor and CPU per tick by node (bench/lockstep_scale.py's
   measurement), median of ``--graph-rounds``.

Prints a table and writes JSON to bench/results/. Asserts nothing about timing. Run with nothing
else on the machine::

    eval "$(./formation shell-env)" && python bench/physics_cost.py
"""

from __future__ import annotations

import argparse
import datetime
import json
import pathlib
import platform
import statistics
import sys
import tempfile
import time

import yaml

BENCH = pathlib.Path(__file__).resolve().parent
CONFIG = BENCH.parent / 'config'

#: The world section of the benchmark rings (hexagon_mujoco.yaml's bodies).
WORLD = {'engine': 'mujoco', 'timestep': 0.002, 'base': 'diff_drive'}
UNICYCLE = {'type': 'unicycle', 'tracking_gain': 1.0, 'max_speed': 0.5, 'max_accel': 1.0, 'look_ahead': 0.2,
            'max_turn_rate': 2.0}


def ring_world_data(m: int, duration_s: float) -> dict:
    """The benchmark ring of ``m`` robots on diff-drive bodies."""
    from formation_core.ring import ring_scenario_data
    data = ring_scenario_data(m, duration_s, name=f'ring_{m}_mujoco')
    data['robot_model'] = dict(UNICYCLE)
    data['world'] = dict(WORLD)
    return data


def physics_rows(sizes: list[int], rounds: int, periods: int = 40) -> list[dict]:
    from formation_core.scenario import scenario_from_dict
    from formation_core.simulate import simulate
    from physics_world.plant import WorldPlant, world_of
    rows = []
    for m in sizes:
        scenario = scenario_from_dict(ring_world_data(m, periods / 20.0), f'ring_{m}')
        advance, plant = [], []
        for _ in range(rounds):
            world = world_of(scenario)
            for i in scenario.ids:
                world.command(int(i), 0.2, 0.0, 0.3)
            start = time.perf_counter()
            for _ in range(periods):
                world.advance()
            advance.append((time.perf_counter() - start) / (periods * m))
            start = time.perf_counter()
            simulate(scenario, world_plant=WorldPlant(scenario), record=())
            plant.append((time.perf_counter() - start) / (periods * m))
        row = {'robots': m, 'physics_us_per_robot_tick': 1e6 * statistics.median(advance),
               'batch_us_per_robot_tick': 1e6 * statistics.median(plant),
               'physics_steps_per_tick': scenario.world.steps_per_tick(scenario.rates.control_hz)}
        rows.append(row)
        print(f"physics, {m:4d} bodies: world {row['physics_us_per_robot_tick']:7.1f} us per robot tick, batch with "
              f"the world {row['batch_us_per_robot_tick']:7.1f} us per robot tick (real-time factor of the batch "
              f"{1.0 / (20.0 * m * row['batch_us_per_robot_tick'] * 1e-6):.1f})", flush=True)
    return rows


def graph_rows(rounds: int, duration: float) -> list[dict]:
    sys.path.insert(0, str(BENCH))
    from lockstep_scale import measure_run  # noqa: E402  (bench/ is not a package)
    cases = [('hexagon_mujoco', 6, 'process', yaml.safe_load((CONFIG / 'hexagon_mujoco.yaml').read_text())),
             ('ring_25_mujoco', 25, 'process', ring_world_data(25, duration)),
             ('ring_25_mujoco', 25, 'shared', ring_world_data(25, duration)),
             ('ring_100_mujoco', 100, 'shared', ring_world_data(100, duration))]
    rows = []
    with tempfile.TemporaryDirectory(prefix='physics-graph-') as tmp:
        for name, n, hosting, data in cases:
            data = {**data, 'duration': duration}
            path = pathlib.Path(tmp) / f'{name}.yaml'
            path.write_text(yaml.safe_dump(data, sort_keys=False))
            runs = []
            for r in range(rounds):
                run_dir = pathlib.Path(tmp) / f'{name}-{hosting}-{r}'
                run_dir.mkdir()
                runs.append(measure_run(path, n, hosting, duration, run_dir))
            ok = [run for run in runs if 'error' not in run]
            row = {'scenario': name, 'robots': n, 'hosting': hosting, 'runs': runs}
            if ok:
                row['real_time_factor'] = statistics.median(run['real_time_factor'] for run in ok)
                roles = sorted({k for run in ok for k in run['cpu_ms_per_tick']})
                row['cpu_ms_per_tick'] = {k: statistics.median(run['cpu_ms_per_tick'].get(k, 0.0) for run in ok)
                                          for k in roles}
                row['every_tick_recorded'] = all(run['every_tick_recorded'] for run in ok)
                cpu = ', '.join(f'{k} {v:.2f}' for k, v in row['cpu_ms_per_tick'].items())
                print(f"lock-step, {name} ({n} robots, {hosting}): real-time factor {row['real_time_factor']:.2f}; "
                      f"CPU per tick [ms]: {cpu}", flush=True)
            else:
                print(f'lock-step, {name}: {runs[0]["error"]}', flush=True)
            rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--sizes', default='6,25,100', help='body counts of the physics measurement')
    p.add_argument('--rounds', type=int, default=5)
    p.add_argument('--graph-rounds', type=int, default=1, help='lock-step runs per case (0: none)')
    p.add_argument('--duration', type=float, default=10.0, help='sim time of each lock-step run [s]')
    args = p.parse_args(argv)
    with open('/proc/loadavg') as f:
        load = f.read().split()[:3]
    print(f'load average before: {" ".join(load)}', flush=True)
    out = {'date': datetime.datetime.now().isoformat(timespec='seconds'), 'host': platform.node(),
           'load_before': load, 'physics': physics_rows([int(s) for s in args.sizes.split(',')], args.rounds)}
    if args.graph_rounds > 0:
        out['lockstep'] = graph_rows(args.graph_rounds, args.duration)
    results = BENCH / 'results'
    results.mkdir(exist_ok=True)
    path = results / f'physics_cost-{datetime.datetime.now().strftime("%Y%m%d-%H%M%S")}.json'
    path.write_text(json.dumps(out, indent=2, default=float) + '\n')
    print(f'wrote {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
