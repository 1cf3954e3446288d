#!/usr/bin/env python3
"""What the collision barrier costs: batch robot-steps/s with ``safety`` on and off, and one robot's filter per tick.

    eval "$(./formation shell-env)" && python bench/barrier_cost.py --rounds 3

1. **Batch engine**: :func:`formation_core.simulate.simulate` of two scenarios with the scenario's
   ``safety`` and without it, alternated run by run (``--rounds``), one core: the benchmark ring
   (:mod:`formation_core.ring`, ranges 3 m, robots 1 m apart, so the barrier's constraints are
   present but seldom binding) at ``--sizes`` robots, with ``safety: {radius: 0.3, gain: 5}``;
   and ``config/swarm_30.yaml`` (30 robots crossing a packed block, the barrier often binding).
   Robot-steps/s = robots x ticks / wall time; the ratio off / on is what the barrier costs.
2. **One robot's tick** (the robot node's work per tick, without ROS): the thread CPU time of
   :func:`formation_core.agent.agent_step` for one robot with 2 partners among 6 sensed robots,
   and of :func:`formation_core.safety.barrier_filter` for that robot, nominal command binding
   (every candidate set enumerated) and not binding (the early exit); medians over 2,000 calls.
3. **Robot processes** (``--graph-rounds``, 0: skip): lock-step graph runs of
   ``config/hexagon_swap.yaml`` (six robot processes, the barrier holding the crossing pair for
   part of the run) with ``safety`` and without it, alternated, as fast as the machine allows:
   the robot processes' CPU per robot tick [ms] (bench/lockstep_scale.py's sampler) and the
   real-time factor.

Prints a table and writes ``bench/results/barrier-<date>.json``. Asserts nothing about timing.
Run it with nothing else on the machine (bench/README.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import pathlib
import statistics
import time

import numpy as np

from formation_core.agent import agent_step, make_team
from formation_core.ring import ring_scenario_data
from formation_core.safety import Motion, SafetyBarrier, barrier_filter
from formation_core.scenario import load_scenario, scenario_from_dict
from formation_core.simulate import simulate

BENCH = pathlib.Path(__file__).resolve().parent
BARRIER = {'radius': 0.3, 'gain': 5.0}


def steps_per_s(scenario, duration: float) -> float:
    start = time.perf_counter()
    result = simulate(scenario, duration=duration, record=('tracking_error',))
    wall = time.perf_counter() - start
    return scenario.size * (len(result.time) - 1) / wall


def batch_rows(sizes: list[int], rounds: int, duration: float) -> list[dict]:
    cases = []
    for m in sizes:
        data = ring_scenario_data(m, duration)
        data['safety'] = dict(BARRIER)
        cases.append((f'ring {m}', scenario_from_dict(data, f'ring_{m}')))
    cases.append(('swarm_30', load_scenario(BENCH.parent / 'config' / 'swarm_30.yaml')))
    rows = []
    for name, on in cases:
        off = dataclasses.replace(on, safety=None)
        figures = {'on': [], 'off': []}
        for _ in range(rounds):
            for label, sc in (('off', off), ('on', on)):
                figures[label].append(steps_per_s(sc, duration))
        row = {'case': name, 'robots': on.size, 'duration_s': duration,
               'steps_per_s_off': statistics.median(figures['off']), 'steps_per_s_on': statistics.median(figures['on']),
               'runs': figures}
        row['cost_ratio'] = row['steps_per_s_off'] / row['steps_per_s_on']
        rows.append(row)
        print(f"{name:>10}  m={on.size:5d}  off {row['steps_per_s_off']:10.0f}  on {row['steps_per_s_on']:10.0f} "
              f"robot-steps/s  off/on {row['cost_ratio']:.2f}", flush=True)
    return rows


def thread_us(call, n: int = 2000) -> float:
    times = []
    for _ in range(n):
        start = time.thread_time()
        call()
        times.append(time.thread_time() - start)
    return 1e6 * statistics.median(times)


def tick_rows() -> dict:
    """One robot's agent_step and barrier_filter, thread CPU [us] per call."""
    partners = (np.array([2, 3]), np.array([1.0, 1.0]), np.array([1.0, 1.0]))
    team = make_team([1], 0.5, [1.0], [partners], [0.0], [0.0], ['gradient'], [None], [3.0], [False])
    ids = np.array([[2, 3, 4, 5, 6, 7]])
    sensed = np.array([[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.35, 0.1, 0.0], [-0.4, 0.2, 0.0], [0.2, -0.5, 0.0],
                        [-0.3, -0.3, 0.0]]])
    args = (np.zeros((1, 3)), np.zeros((1, 3)), ids, sensed, np.zeros(3), np.array([0.005, 0.0, 0.0]), 0.05)
    barrier = SafetyBarrier(**BARRIER)
    valid = np.ones((1, 6), dtype=bool)
    x = np.zeros((1, 3))
    binding, free = np.array([[0.9, 0.1, 0.0]]), np.array([[0.0, 0.0, 0.0]])
    out = {'agent_step_us': thread_us(lambda: agent_step(team, *args)),
           'barrier_binding_us': thread_us(lambda: barrier_filter(barrier, x, Motion(binding, np.ones(1)), sensed, valid)),
           'barrier_free_us': thread_us(lambda: barrier_filter(barrier, x, Motion(free, np.ones(1)), sensed, valid))}
    out['tick_ratio_binding'] = (out['agent_step_us'] + out['barrier_binding_us']) / out['agent_step_us']
    print(f"one robot: agent_step {out['agent_step_us']:.0f} us, barrier {out['barrier_binding_us']:.0f} us binding / "
          f"{out['barrier_free_us']:.0f} us not binding: step + barrier = {out['tick_ratio_binding']:.2f} x the step",
          flush=True)
    return out


def graph_rows(rounds: int, duration: float) -> dict:
    """Robot-process CPU per robot tick of hexagon_swap in lock-step, barrier on and off (alternated)."""
    import sys
    import tempfile

    import yaml

    sys.path.insert(0, str(BENCH))
    from lockstep_scale import measure_run  # noqa: E402  (bench/ is not a package)

    data = yaml.safe_load((BENCH.parent / 'config' / 'hexagon_swap.yaml').read_text())
    n = len(data['robots'])
    runs = {'on': [], 'off': []}
    with tempfile.TemporaryDirectory(prefix='barrier-graph-') as tmp:
        for label, scenario in (('on', data), ('off', {k: v for k, v in data.items() if k != 'safety'})):
            path = pathlib.Path(tmp) / f'{label}.yaml'
            path.write_text(yaml.safe_dump(scenario))
        for r in range(rounds):
            for label in ('off', 'on'):
                run_dir = pathlib.Path(tmp) / f'{label}-{r}'
                run_dir.mkdir()
                runs[label].append(measure_run(pathlib.Path(tmp) / f'{label}.yaml', n, 'process', duration, run_dir))
    out = {'scenario': 'hexagon_swap', 'robots': n, 'duration_s': duration, 'runs': runs}
    for label in ('off', 'on'):
        ok = [run for run in runs[label] if 'error' not in run]
        out[f'robot_cpu_ms_per_robot_tick_{label}'] = (statistics.median(run['cpu_ms_per_tick']['robots'] / n for run in ok)
                                                       if ok else None)
        out[f'real_time_factor_{label}'] = statistics.median(run['real_time_factor'] for run in ok) if ok else None
    if out['robot_cpu_ms_per_robot_tick_off'] and out['robot_cpu_ms_per_robot_tick_on']:
        out['cost_ratio'] = out['robot_cpu_ms_per_robot_tick_on'] / out['robot_cpu_ms_per_robot_tick_off']
        print(f"robot processes, hexagon_swap lock-step: CPU per robot tick off {out['robot_cpu_ms_per_robot_tick_off']:.2f} ms"
              f", on {out['robot_cpu_ms_per_robot_tick_on']:.2f} ms: on/off {out['cost_ratio']:.2f} (RTF off "
              f"{out['real_time_factor_off']:.2f}, on {out['real_time_factor_on']:.2f})", flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--sizes', default='100,1000', help='ring sizes (default 100,1000)')
    p.add_argument('--rounds', type=int, default=3, help='runs of each case, alternated on/off (default 3)')
    p.add_argument('--duration', type=float, default=10.0, help='simulated time per run [s] (default 10)')
    p.add_argument('--graph-rounds', type=int, default=3,
                   help='lock-step graph runs of hexagon_swap per case, alternated (default 3; 0: skip)')
    p.add_argument('--graph-duration', type=float, default=10.0, help='simulated time per graph run [s] (default 10)')
    p.add_argument('--output', type=pathlib.Path, default=None)
    args = p.parse_args(argv)
    load = os.getloadavg()
    result = {'benchmark': 'bench/barrier_cost.py', 'date': datetime.datetime.now().isoformat(timespec='seconds'),
              'load_average_before': load, 'barrier': BARRIER,
              'batch': batch_rows([int(s) for s in args.sizes.split(',') if s], args.rounds, args.duration),
              'one_robot': tick_rows()}
    if args.graph_rounds > 0:
        result['robot_processes'] = graph_rows(args.graph_rounds, args.graph_duration)
    result['load_average_after'] = os.getloadavg()
    out = args.output or BENCH / 'results' / f'barrier-{datetime.date.today()}.json'
    out.write_text(json.dumps(result, indent=1) + '\n')
    print(f'wrote {out}; load average before {load}, after {result["load_average_after"]}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
