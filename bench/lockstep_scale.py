"""Lock-step benchmark: real-time factor and robot-ticks per second against the number of robots.

For each hosting (one process per robot, or all robots in one ``robot_host``) and robot count N,
runs bench/scale.py's ring scenario (regular N-gon, ring pairs, side 1 m, ranges 3 m so that
neighbour sets stay bounded, every rate 20 Hz) as a lock-step graph run as fast as the machine
allows (``--real-time-factor 0``) and reports, from the run's summary and a /proc sampler:

- the achieved real-time factor (sim time / wall time between the start and the last tick) and
  robot-ticks per second (N x ticks / that wall time);
- where the time per tick goes: CPU time per tick [ms] of the robots (all robot processes
  together), the sensor, the leader, the monitor, the recorder and the runner's watcher. DDS work
  is inside each of them (serialisation, transport); the machine's idle share is the waiting
  between the stages of a tick;
- whether the bag holds every tick (``not_lockstep_ticks`` empty and the recorder drained).

Medians over ``--repeats``. Prints a table, writes JSON and a PNG plot (RTF vs N) to
bench/results/. Asserts nothing about timing. Run with nothing else on the machine::

    eval "$(./formation shell-env)" && python bench/lockstep_scale.py
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import pathlib
import platform
import sys

import numpy as np
import yaml

BENCH_DIR = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(BENCH_DIR))
from scale import ProcSampler, ring_scenario, startup_timeout_s  # noqa: E402  (bench/ is not a package)

PROCESS_SIZES = (3, 10, 25)
SHARED_SIZES = (10, 100, 500)
ROLES = ('robot_agent', 'robot_host', 'range_sensor_sim', 'leader', 'monitor', 'recorder', 'physics_world')


def run_once(hosting: str, n: int, rate_hz: float, duration_s: float, work_dir: pathlib.Path) -> dict:
    run_dir = work_dir / f'{hosting}-{n}-{datetime.datetime.now().strftime("%H%M%S%f")}'
    run_dir.mkdir(parents=True)
    scenario_path = run_dir / 'scenario.yaml'
    scenario_path.write_text(yaml.safe_dump(ring_scenario(n, rate_hz, duration_s), sort_keys=False))
    return measure_run(scenario_path, n, hosting, duration_s, run_dir)


def measure_run(scenario_path: pathlib.Path, n: int, hosting: str, duration_s: float, run_dir: pathlib.Path) -> dict:
    """One lock-step run of the scenario (``n`` robots) as fast as the machine allows, into ``run_dir``:
    its real-time factor, CPU per tick by role (``cpu_ms_per_tick``) and whether every tick was recorded."""
    from formation_coordinator.runner import RunFailed, RunOptions, run_scenario
    options = RunOptions(out_dir=run_dir / 'run', duration=duration_s, hosting=hosting, quiet=True,
                         startup_timeout=startup_timeout_s(n), clock='lockstep', real_time_factor=0.0,
                         step_timeout=30.0)
    sampler = ProcSampler(period_s=0.25, pss_period_s=5.0)
    sampler.start()
    try:
        summary = run_scenario(scenario_path, options)
    except (RunFailed, ValueError) as exc:
        sampler.stop()
        return {'error': str(exc).splitlines()[0][:300]}
    sampler.stop()
    ticks = summary['ticks']
    t0, t1 = summary['ticks_wall_window']

    def cpu_in_window(samples):
        inside = [s for s in samples if t0 <= s.t <= t1]
        if len(inside) < 2:
            return 0.0, 0.0
        return inside[-1].cpu_s - inside[0].cpu_s, inside[-1].t - inside[0].t

    cpu, window = {}, 0.0
    for role in ROLES:
        spans = [cpu_in_window(t.samples) for t in sampler.traces.values() if t.role == role]
        if spans:
            cpu[role] = sum(c for c, _ in spans)
            window = max(window, max(w for _, w in spans))
    cpu['runner'] = cpu_in_window(sampler.me.samples)[0]
    ticks_in_window = ticks * window / max(t1 - t0, 1e-9)      # the CPU is measured between samples
    robots_cpu = cpu.pop('robot_agent', 0.0) + cpu.pop('robot_host', 0.0)
    per_tick_ms = {'robots': 1e3 * robots_cpu / ticks_in_window,
                   **{k: 1e3 * v / ticks_in_window for k, v in cpu.items()}}
    counts = summary.get('message_counts', {})
    status_counts = [counts.get(f'/robot_{i}/status', 0) for i in range(n)]
    return {
        'real_time_factor': summary['real_time_factor'],
        'robot_ticks_per_s': summary['robot_ticks_per_s'],
        'wall_time_s': summary['wall_time_s'],
        'cpu_ms_per_tick': per_tick_ms,
        'not_lockstep_ticks': len(summary['not_lockstep_ticks']),
        'every_tick_recorded': min(status_counts) >= ticks + 1,
    }


def median_of(runs: list[dict]) -> dict:
    ok = [r for r in runs if 'error' not in r]
    if not ok:
        return runs[0]
    out = {k: float(np.median([r[k] for r in ok])) for k in ('real_time_factor', 'robot_ticks_per_s', 'wall_time_s')}
    roles = sorted({k for r in ok for k in r['cpu_ms_per_tick']})
    out['cpu_ms_per_tick'] = {k: float(np.median([r['cpu_ms_per_tick'].get(k, 0.0) for r in ok])) for k in roles}
    out['not_lockstep_ticks'] = max(r['not_lockstep_ticks'] for r in ok)
    out['every_tick_recorded'] = all(r['every_tick_recorded'] for r in ok)
    out['repeats'] = len(ok)
    return out


def plot(results: list[dict], path: pathlib.Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4))
    for hosting, marker in (('process', 'o'), ('shared', 's')):
        rows = [r for r in results if r['hosting'] == hosting and 'real_time_factor' in r]
        if rows:
            ax.plot([r['robots'] for r in rows], [r['real_time_factor'] for r in rows], marker=marker,
                    label={'process': 'one process per robot', 'shared': 'all robots in one process'}[hosting])
    ax.axhline(1.0, color='grey', lw=0.8, ls='--')
    ax.set_xscale('log')
    ax.set_yscale('log')
    ax.set_xlabel('robots N')
    ax.set_ylabel('real-time factor (sim / wall)')
    ax.set_title('Lock-step graph runs at 20 Hz, as fast as possible')
    ax.legend()
    ax.grid(True, which='both', alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--process-sizes', default=','.join(map(str, PROCESS_SIZES)))
    p.add_argument('--shared-sizes', default=','.join(map(str, SHARED_SIZES)))
    p.add_argument('--rate', type=float, default=20.0)
    p.add_argument('--duration', type=float, default=10.0, help='sim time per run [s]')
    p.add_argument('--repeats', type=int, default=1)
    p.add_argument('--work-dir', default='/tmp/formation-bench-lockstep')
    args = p.parse_args(argv)
    work = pathlib.Path(args.work_dir)
    plan = [('process', int(n)) for n in args.process_sizes.split(',') if n] + \
           [('shared', int(n)) for n in args.shared_sizes.split(',') if n]
    load_before = os.getloadavg()
    results = []
    for hosting, n in plan:
        runs = [run_once(hosting, n, args.rate, args.duration, work) for _ in range(args.repeats)]
        row = {'hosting': hosting, 'robots': n, **median_of(runs)}
        results.append(row)
        if 'error' in row:
            print(f'{hosting:8s} N={n:4d}  error: {row["error"]}', flush=True)
            continue
        split = '  '.join(f'{k} {v:.2f}' for k, v in row['cpu_ms_per_tick'].items())
        print(f'{hosting:8s} N={n:4d}  RTF {row["real_time_factor"]:6.2f}  {row["robot_ticks_per_s"]:8.0f} robot-ticks/s  '
              f'every tick recorded {row["every_tick_recorded"]}  CPU ms/tick: {split}', flush=True)
    stamp = datetime.datetime.now().strftime('%Y-%m-%d')
    out = BENCH_DIR / 'results' / f'lockstep-{stamp}.json'
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps({
        'date': datetime.datetime.now().isoformat(timespec='seconds'), 'machine': platform.node(),
        'cpus': os.cpu_count(), 'load_average_before': load_before, 'load_average_after': os.getloadavg(),
        'rate_hz': args.rate, 'duration_s': args.duration, 'results': results}, indent=2) + '\n')
    plot(results, out.with_suffix('.png'))
    print(f'wrote {out} and {out.with_suffix(".png")}; load average before {load_before}, after {os.getloadavg()}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
