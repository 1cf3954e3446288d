"""Batch simulator at swarm scale: robot-steps/s and peak memory against m, before and after.

What it runs, each measurement in a fresh child process (one core: OpenBLAS/OMP threads 1):

1. **Ring**: a regular m-gon, ring pairs (:func:`formation_core.formation.ring_pairs`), side 1 m,
   sensing ranges 3 m, single integrators (gain 2/s, 1 m/s), 20 Hz, a straight-line leader
   (c0 = 0.1 m/s, c = 0.1/s), robots started on the vertices moved by up to 5 cm (seeded): the
   ring of bench/scale.py. Built from the scenario dataclasses (the YAML loader caps a file at
   1,000 robots and its pure-Python parse is a cost of reading, measured in step 3). For each m
   in ``--sizes`` (10 ... 10,000): ``simulate()`` of the tree under test, with the split of its
   wall time into sensing, descent (leader, law, plants, headings), classification and
   recording; the child's whole life (interpreter, imports, scenario, run) from the parent's
   clock; the peak RSS (``ru_maxrss``) of the child and of a child that only imports (baseline).
2. **Sweep**: ``config/sweep_hexagon.yaml`` (6-robot hexagon, 30 s, perfect tracking), every
   ``--sweep-every``-th case, one process, through ``run_case`` of the a646e1c sweep module (the
   same case code for both trees; only the simulator differs): cases per second.
3. **CLI**: the 1,000-robot ring for 50 s written as YAML and run through ``formation_coordinator.cli
   batch`` with the working tree's core (the command ``./formation batch`` executes), whole process;
   and the same work with a leaner CLI (no analysis/bag imports for ``batch``, the loader on
   libyaml, only ``tracking_error`` recorded): :func:`child_lean_cli`.

Trees: **before** = ``git archive a646e1c src/formation_core`` (the dense simulator, m x m
per tick, that the sparse one replaced); **after** = a snapshot of the working tree's
``src/formation_core/formation_core`` taken at start (plus a646e1c's ``sweep.py``, which moved).
The *before* split is taken by wrapping its ``SensingStage.sense`` (sensing), ``classify_all``
(classification) and everything after its last tick (recording: arrays, F, closest approach);
descent is the rest of the loop (the per-tick list appends included). *Before* runs shorter at
large m (``--before-durations``; robot-steps/s is per step) and under an address-space cap
(``--before-memory-cap-gib``): a run that hits it is reported as failed with its error.

Writes ``bench/results/batch-<date>.json`` (every figure, options, load averages, versions) and
``bench/results/batch-<date>.png`` (robot-steps/s, peak memory, cost per tick). Prints a table.
Asserts nothing about timing. Run it alone (2 cores; see bench/README.md)::

    eval "$(./formation shell-env)" && flock /tmp/formation-graph.lock python bench/batch_scale.py
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import pathlib
import platform
import resource
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time

BENCH_DIR = pathlib.Path(__file__).resolve().parent
ROOT = BENCH_DIR.parent
BEFORE_COMMIT = 'a646e1c'
SIZES = (10, 30, 100, 300, 1000, 3000, 10000)
# Before: seconds simulated per size (m^2 per tick and a (T, m, m) result make long runs infeasible).
BEFORE_DURATIONS = {10: 50.0, 30: 50.0, 100: 50.0, 300: 20.0, 1000: 5.0, 3000: 0.5, 10000: 0.1}
RATE_HZ = 20.0
STAGES = ('sensing', 'descent', 'classification', 'recording')


# --- the child: one measurement ------------------------------------------------------------------

def ring_scenario(m: int, duration: float, seed: int = 0):
    """The ring of the module docstring as a :class:`formation_core.scenario.Scenario` (dataclasses)."""
    import numpy as np
    from formation_core.formation import regular_polygon
    from formation_core.paths import StraightLine
    from formation_core.ring import ring_start
    from formation_core.scenario import LeaderSpec, Rates, RobotModel, RobotSpec, Scenario
    start = ring_start(m, seed=seed)
    robots = tuple(RobotSpec(id=k, initial_position=start[k], sensing_range=3.0, alpha=1.0) for k in range(m))
    return Scenario(
        name=f'ring_{m}', dimension=2, robots=robots, formation=regular_polygon(m, 1.0, 'ring', 1.0, 0.0),
        leader=LeaderSpec(path=StraightLine(start=np.zeros(2), direction=np.array([1.0, 0.0])), s0_initial=0.0,
                          c0=0.1, alpha0=1.0),
        c=0.1, robot_model=RobotModel('single_integrator', 2.0, 1.0),
        rates=Rates(control_hz=RATE_HZ, leader_hz=RATE_HZ, sensor_hz=RATE_HZ, monitor_hz=RATE_HZ),
        duration=duration, stale_timeout=1.0)


def ring_dict(m: int, duration: float, seed: int = 0) -> dict:
    """The same ring as a scenario file's dict (for the CLI)."""
    from formation_core.ring import ring_scenario_data
    return ring_scenario_data(m, duration, RATE_HZ, seed=seed)


def _wrap_before(sim_module, spent: dict) -> None:
    """Time the a646e1c simulator's stages by wrapping what its loop calls (see the module docstring)."""
    clock = time.perf_counter
    stage_class = sim_module.SensingStage

    class TimedStage(stage_class):
        def sense(self, *args, **kwargs):
            t0 = clock()
            out = super().sense(*args, **kwargs)
            spent['sensing'] += clock() - t0
            spent['last_sense_end'] = clock()
            return out

    classify_all = sim_module.classify_all

    def timed_classify_all(*args, **kwargs):
        t0 = clock()
        out = classify_all(*args, **kwargs)
        spent['classification'] += clock() - t0
        return out

    sim_module.SensingStage = TimedStage
    sim_module.classify_all = timed_classify_all


def child_ring(job: dict) -> dict:
    t_import = time.perf_counter()
    import numpy as np
    import formation_core
    import formation_core.simulate as sim
    import_s = time.perf_counter() - t_import
    if not str(formation_core.__file__).startswith(job['tree']):
        raise RuntimeError(f'formation_core came from {formation_core.__file__}, not {job["tree"]}')
    t0 = time.perf_counter()
    scenario = ring_scenario(job['m'], job['duration'])
    scenario_s = time.perf_counter() - t0
    spent = dict.fromkeys(STAGES, 0.0)
    kwargs = {}
    if job['label'] == 'before':
        _wrap_before(sim, spent)
    else:
        kwargs = {'profile': spent}
        if job.get('record') is not None:
            kwargs['record'] = tuple(job['record'])
    t0 = time.perf_counter()
    result = sim.simulate(scenario, **kwargs)
    end = time.perf_counter()
    simulate_s = end - t0
    if job['label'] == 'before':
        spent['recording'] = end - spent.pop('last_sense_end') - spent['classification']
        spent['descent'] = simulate_s - spent['sensing'] - spent['classification'] - spent['recording']
    steps = int(round(job['duration'] * RATE_HZ))
    f = np.asarray(result.formation_value_reference)
    return {
        'import_s': import_s, 'scenario_s': scenario_s, 'simulate_s': simulate_s, 'steps': steps,
        'stages_s': {k: float(spent.get(k, 0.0)) for k in STAGES + ('setup',) if k in spent},
        'maxrss_kb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
        'formation_value_start': float(f[0]), 'formation_value_end': float(f[-1]),
        'final_class': int(result.graph_class[-1]),
    }


def child_import(job: dict) -> dict:
    import importlib
    t0 = time.perf_counter()
    importlib.import_module('formation_core.simulate')          # the import is what is measured
    return {'import_s': time.perf_counter() - t0, 'maxrss_kb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}


def child_sweep(job: dict) -> dict:
    t_import = time.perf_counter()
    from formation_core.sweep import load_sweep_spec, run_case, sweep_cases
    import_s = time.perf_counter() - t_import
    spec = load_sweep_spec(job['spec'])
    cases = sweep_cases(spec)[::job['every']]
    t0 = time.perf_counter()
    c0 = time.process_time()
    rows = [run_case(spec, case) for case in cases]
    wall = time.perf_counter() - t0
    return {'import_s': import_s, 'cases': len(rows), 'wall_s': wall, 'cpu_s': time.process_time() - c0,
            'cases_per_s': len(rows) / wall, 'maxrss_kb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
            'final_classes': sorted({r['final_class'] for r in rows})}


def child_lean_cli(job: dict) -> dict:
    """What ``formation batch`` costs with the edits of the report: no analysis/bag imports, libyaml, tracking_error only.

    The same work as ``cli/batch.py``: read the YAML (the scenario loader's duplicate-key check on
    ``yaml.CSafeLoader``), ``scenario_from_dict``, ``simulate``, the summary JSON.
    """
    import yaml
    from formation_core.scenario import scenario_from_dict
    from formation_core.sensing import GraphClass
    from formation_core.simulate import simulate

    class Loader(getattr(yaml, 'CSafeLoader', yaml.SafeLoader)):
        def construct_mapping(self, node, deep=False):
            seen = set()
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=True)
                if key in seen:
                    raise yaml.constructor.ConstructorError('while constructing a mapping', node.start_mark,
                                                            f'found duplicate key {key!r}', key_node.start_mark)
                seen.add(key)
            return super().construct_mapping(node, deep=deep)

    with open(job['yaml'], encoding='utf-8') as stream:
        scenario = scenario_from_dict(yaml.load(stream, Loader=Loader), job['yaml'])  # noqa: S506 (SafeLoader)
    result = simulate(scenario, record=('tracking_error',))
    f = result.formation_value_reference
    changes = [(0.0, result.graph_class[0])] + [(float(result.time[k]), result.graph_class[k])
                                                 for k in range(1, len(f)) if result.graph_class[k] != result.graph_class[k - 1]]
    summary = {'scenario': scenario.name, 'robots': scenario.size, 'duration_s': float(result.time[-1]),
               'formation_value_start': float(f[0]), 'formation_value_end': float(f[-1]),
               'final_graph_class': result.final_class.label,
               'class_timeline': [(t, GraphClass(int(c)).label) for t, c in changes],
               's0_start': float(result.s0[0]), 's0_end': float(result.s0[-1]),
               'max_tracking_error_m': float(result.tracking_error.max()),
               'final_positions_m': result.final_positions.round(6).tolist()}
    text = json.dumps(summary, indent=2)
    return {'summary_chars': len(text), 'final_graph_class': summary['final_graph_class'],
            'formation_value_end': summary['formation_value_end'],
            'maxrss_kb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}


def child_main(job: dict) -> None:
    sys.path.insert(0, job['tree'])
    if job.get('memory_cap_bytes'):
        resource.setrlimit(resource.RLIMIT_AS, (job['memory_cap_bytes'], job['memory_cap_bytes']))
    try:
        out = {'ring': child_ring, 'import': child_import, 'sweep': child_sweep,
               'lean_cli': child_lean_cli}[job['mode']](job)
        out['ok'] = True
    except MemoryError as exc:
        out = {'ok': False, 'error': f'MemoryError {exc}', 'maxrss_kb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}
    print('RESULT ' + json.dumps(out))


# --- the parent ------------------------------------------------------------------------------------

def _env() -> dict:
    env = dict(os.environ)
    env.update(OPENBLAS_NUM_THREADS='1', OMP_NUM_THREADS='1', MKL_NUM_THREADS='1')
    return env


def run_child(job: dict, timeout: float) -> dict:
    """Run one job in a fresh interpreter; its RESULT line, the wall time of the whole process."""
    t0 = time.perf_counter()
    try:
        proc = subprocess.run([sys.executable, str(pathlib.Path(__file__).resolve()), '--child', json.dumps(job)],
                              capture_output=True, text=True, env=_env(), timeout=timeout)
    except subprocess.TimeoutExpired:
        return {'ok': False, 'error': f'timeout after {timeout:.0f} s', 'process_s': time.perf_counter() - t0}
    process_s = time.perf_counter() - t0
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith('RESULT ')]
    if proc.returncode != 0 or not lines:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
        return {'ok': False, 'error': f'exit {proc.returncode}: ' + ' | '.join(tail), 'process_s': process_s}
    out = json.loads(lines[-1][len('RESULT '):])
    out['process_s'] = process_s
    return out


def make_trees(work: pathlib.Path) -> dict[str, pathlib.Path]:
    """before: a646e1c's formation_core; after: a snapshot of the working tree's (+ a646e1c's sweep.py)."""
    before = work / 'before'
    archive = subprocess.run(['git', '-C', str(ROOT), 'archive', BEFORE_COMMIT, 'src/formation_core/formation_core'],
                             capture_output=True, check=True).stdout
    archive_path = work / 'before.tar'
    archive_path.write_bytes(archive)
    with tarfile.open(archive_path) as tar:
        tar.extractall(before, filter='data')
    before = before / 'src' / 'formation_core'
    after = work / 'after'
    shutil.copytree(ROOT / 'src' / 'formation_core' / 'formation_core', after / 'formation_core',
                    ignore=shutil.ignore_patterns('__pycache__'))
    if not (after / 'formation_core' / 'sweep.py').exists():
        shutil.copy(before / 'formation_core' / 'sweep.py', after / 'formation_core' / 'sweep.py')
    return {'before': before, 'after': after}


def _git_head() -> str:
    out = subprocess.run(['git', '-C', str(ROOT), 'rev-parse', '--short', 'HEAD'], capture_output=True, text=True)
    return out.stdout.strip()


def run_cli(m: int, duration: float, tree: pathlib.Path, work: pathlib.Path, timeout: float) -> dict:
    """``formation_coordinator.cli batch`` on the ring as YAML, with ``tree``'s core first on the path."""
    import yaml
    path = work / f'ring_{m}.yaml'
    path.write_text(yaml.safe_dump(ring_dict(m, duration), default_flow_style=None, sort_keys=False))
    env = _env()
    env['PYTHONPATH'] = str(tree) + os.pathsep + env.get('PYTHONPATH', '')
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, '-c', 'import resource, sys, formation_coordinator.cli as c\n'
                           'try:\n    c.main(sys.argv[1:])\nexcept SystemExit as e:\n    code = e.code\n'
                           'else:\n    code = 0\n'
                           'print("MAXRSS", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr)\n'
                           'sys.exit(code)', 'batch', str(path)],
                          capture_output=True, text=True, env=env, timeout=timeout)
    wall = time.perf_counter() - t0
    rss = [ln.split()[1] for ln in proc.stderr.splitlines() if ln.startswith('MAXRSS')]
    out = {'ok': proc.returncode == 0, 'process_s': wall, 'm': m, 'duration': duration,
           'steps': int(round(duration * RATE_HZ)), 'maxrss_kb': int(rss[0]) if rss else None}
    if proc.returncode == 0:
        summary = json.loads(proc.stdout)
        out.update(final_graph_class=summary.get('final_graph_class'),
                   formation_value_end=summary.get('formation_value_end'))
    else:
        out['error'] = proc.stderr.strip().splitlines()[-3:]
    out['robot_steps_per_s'] = m * out['steps'] / wall if out['ok'] else None
    return out


def _rate(row: dict, key: str) -> float | None:
    if not row.get('ok'):
        return None
    seconds = row['simulate_s'] if key == 'sim' else row['process_s']
    return row['m'] * row['steps'] / seconds


def plot(results: dict, path: pathlib.Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 3, figsize=(17, 5.0))
    colours = {'before': 'tab:red', 'after': 'tab:blue'}
    for label in ('before', 'after'):
        rows = [r for r in results['ring'] if r['label'] == label and r.get('ok')]
        m = [r['m'] for r in rows]
        axes[0].plot(m, [_rate(r, 'sim') for r in rows], 'o-', color=colours[label], label=f'{label}: simulate()')
        axes[0].plot(m, [_rate(r, 'total') for r in rows], 's--', color=colours[label], alpha=0.6,
                     label=f'{label}: whole process (start-up included)')
        axes[1].plot(m, [r['maxrss_kb'] / 1024 for r in rows], 'o-', color=colours[label],
                     label=f'{label} (' + ', '.join(f"{r['m']}: {r['duration']:g} s" for r in rows
                                                     if r['duration'] != rows[0]['duration'] or r is rows[0]) + ')')
        for r in results['ring']:
            if r['label'] == label and not r.get('ok'):
                axes[1].annotate(f"{label} m = {r['m']}: failed\n({r.get('error', '')[:40]})", (r['m'], 2048),
                                 xytext=(-150, 15), textcoords='offset points', fontsize=7, color=colours[label],
                                 arrowprops={'arrowstyle': '->', 'color': colours[label]})
    axes[0].axhline(1e6, color='grey', lw=0.8, ls=':')
    axes[0].set(xscale='log', yscale='log', xlabel='robots m', ylabel='robot-steps / s',
                title='Ring (side 1 m, ranges 3 m), 20 Hz, single integrators, one core')
    axes[0].legend(fontsize=7)
    axes[1].axhline(2048, color='grey', lw=0.8, ls=':')
    axes[1].set(xscale='log', yscale='log', xlabel='robots m', ylabel='peak RSS [MiB]',
                title='Peak memory (ru_maxrss; simulated seconds in the legend)')
    axes[1].legend(fontsize=7)
    rows = [r for r in results['ring'] if r.get('ok')]
    rows.sort(key=lambda r: (r['m'], r['label'] != 'before'))
    labels = [f"{'B' if r['label'] == 'before' else 'A'} {r['m']}" for r in rows]
    totals = [sum(r['stages_s'].get(s, 0.0) for s in STAGES) for r in rows]
    bottom = [0.0] * len(rows)
    for stage, colour in zip(STAGES, ('tab:green', 'tab:orange', 'tab:purple', 'tab:grey')):
        share = [100.0 * r['stages_s'].get(stage, 0.0) / t if t else 0.0 for r, t in zip(rows, totals)]
        axes[2].bar(range(len(rows)), share, bottom=bottom, color=colour, label=stage)
        bottom = [b + v for b, v in zip(bottom, share)]
    for k, (r, t) in enumerate(zip(rows, totals)):
        axes[2].text(k, 101, f"{t / (r['m'] * r['steps']) * 1e6:.2g}", ha='center', va='bottom', fontsize=6.5)
    axes[2].set_xticks(range(len(rows)), labels, rotation=60, fontsize=7)
    axes[2].set(ylim=(0, 112), ylabel='share of simulate() [%]',
                title='Split by stage (B before, A after; on top: us per robot-step)')
    axes[2].legend(fontsize=7, loc='lower left')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--child', help=argparse.SUPPRESS)
    parser.add_argument('--sizes', default=','.join(map(str, SIZES)), help='robot counts, comma separated')
    parser.add_argument('--duration', type=float, default=50.0, help='simulated seconds, after (m < --large-from)')
    parser.add_argument('--large-from', type=int, default=10000, help='from this m on, --large-duration')
    parser.add_argument('--large-duration', type=float, default=10.0, help='simulated seconds, after, large m')
    parser.add_argument('--before-durations', default=','.join(f'{k}:{v:g}' for k, v in BEFORE_DURATIONS.items()),
                        help='m:seconds for the before tree')
    parser.add_argument('--before-memory-cap-gib', type=float, default=6.0, help='RLIMIT_AS of a before child')
    parser.add_argument('--skip-before', action='store_true')
    parser.add_argument('--skip-sweep', action='store_true')
    parser.add_argument('--skip-cli', action='store_true')
    parser.add_argument('--sweep-every', type=int, default=4, help='run every k-th case of sweep_hexagon.yaml')
    parser.add_argument('--repeats', type=int, default=1, help='runs per configuration (the table shows the best)')
    parser.add_argument('--timeout', type=float, default=900.0, help='per child [s]')
    parser.add_argument('--output', help='JSON path (default bench/results/batch-<date>.json)')
    parser.add_argument('--replot', help='only redraw the PNG of this JSON')
    args = parser.parse_args()
    if args.child:
        child_main(json.loads(args.child))
        return 0
    if args.replot:
        path = pathlib.Path(args.replot)
        plot(json.loads(path.read_text()), path.with_suffix('.png'))
        return 0

    date = datetime.date.today().isoformat()
    output = pathlib.Path(args.output) if args.output else BENCH_DIR / 'results' / f'batch-{date}.json'
    output.parent.mkdir(parents=True, exist_ok=True)
    sizes = [int(s) for s in args.sizes.split(',') if s]
    before_durations = {int(k): float(v) for k, v in (item.split(':') for item in args.before_durations.split(','))}
    results: dict = {
        'benchmark': 'bench/batch_scale.py', 'date': datetime.datetime.now().isoformat(timespec='seconds'),
        'commit': _git_head(), 'before_commit': BEFORE_COMMIT,
        'machine': {'cpus': os.cpu_count(), 'python': platform.python_version(), 'kernel': platform.release(),
                    'load_avg_at_start': list(os.getloadavg())},
        'options': vars(args) | {'child': None},
        'ring': [], 'baseline': {}, 'sweep': {}, 'cli': None,
    }
    with tempfile.TemporaryDirectory(prefix='batch_scale_') as tmp:
        work = pathlib.Path(tmp)
        trees = make_trees(work)
        labels = ['after'] if args.skip_before else ['before', 'after']
        for label in labels:
            results['baseline'][label] = run_child({'mode': 'import', 'tree': str(trees[label]), 'label': label},
                                                   args.timeout)
        print(f'{"tree":>6} {"m":>6} {"steps":>6} {"sim s":>8} {"proc s":>7} {"steps/s sim":>12} {"steps/s all":>12} '
              f'{"RSS MiB":>8}  ' + '  '.join(f'{s[:8]:>8}' for s in STAGES) + '   (us/tick)   load')
        for m in sizes:
            for label in labels:
                if label == 'before':
                    duration = before_durations.get(m)
                    if duration is None:
                        continue
                else:
                    duration = args.large_duration if m >= args.large_from else args.duration
                job = {'mode': 'ring', 'tree': str(trees[label]), 'label': label, 'm': m, 'duration': duration}
                if label == 'before':
                    job['memory_cap_bytes'] = int(args.before_memory_cap_gib * 2**30)
                best = None
                for _ in range(max(1, args.repeats)):
                    row = run_child(job, args.timeout)
                    row.update(label=label, m=m, duration=duration, load_avg=list(os.getloadavg()))
                    row.setdefault('steps', int(round(duration * RATE_HZ)))
                    if best is None or (row.get('ok') and (not best.get('ok') or row['simulate_s'] < best['simulate_s'])):
                        best = row
                results['ring'].append(best)
                if best.get('ok'):
                    per_tick = '  '.join(f'{best["stages_s"].get(s, 0.0) / best["steps"] * 1e6:8.0f}' for s in STAGES)
                    print(f'{label:>6} {m:6d} {best["steps"]:6d} {best["simulate_s"]:8.3f} {best["process_s"]:7.2f} '
                          f'{_rate(best, "sim"):12.0f} {_rate(best, "total"):12.0f} {best["maxrss_kb"] / 1024:8.0f}  '
                          f'{per_tick}   {best["load_avg"][0]:.2f}', flush=True)
                else:
                    print(f'{label:>6} {m:6d}  FAILED: {best.get("error")}', flush=True)
                output.write_text(json.dumps(results, indent=2))
        if not args.skip_sweep:
            for label in labels:
                row = run_child({'mode': 'sweep', 'tree': str(trees[label]), 'label': label,
                                 'spec': str(ROOT / 'config' / 'sweep_hexagon.yaml'), 'every': args.sweep_every},
                                args.timeout)
                row['load_avg'] = list(os.getloadavg())
                results['sweep'][label] = row
                print(f'sweep_hexagon {label}: {row.get("cases")} cases, {row.get("cases_per_s", float("nan")):.2f} '
                      f'cases/s (one process), load {row["load_avg"][0]:.2f}', flush=True)
        if not args.skip_cli:
            results['cli'] = run_cli(1000, 50.0, trees['after'], work, args.timeout)
            results['cli']['load_avg'] = list(os.getloadavg())
            cli = results['cli']
            print(f'cli batch ring_1000 50 s (after): {cli["process_s"]:.2f} s whole process, '
                  f'{cli.get("robot_steps_per_s") or 0:.0f} robot-steps/s, RSS {(cli["maxrss_kb"] or 0) / 1024:.0f} MiB, '
                  f'load {cli["load_avg"][0]:.2f}', flush=True)
            lean = run_child({'mode': 'lean_cli', 'tree': str(trees['after']), 'label': 'after',
                              'yaml': str(work / 'ring_1000.yaml')}, args.timeout)
            lean.update(m=1000, steps=1000, load_avg=list(os.getloadavg()))
            lean['robot_steps_per_s'] = 1000 * 1000 / lean['process_s'] if lean.get('ok') else None
            results['cli_lean'] = lean
            print(f'batch with the report\'s CLI edits (lean imports, libyaml, record tracking_error): '
                  f'{lean["process_s"]:.2f} s whole process, {lean.get("robot_steps_per_s") or 0:.0f} robot-steps/s, '
                  f'load {lean["load_avg"][0]:.2f}', flush=True)
    results['machine']['load_avg_at_end'] = list(os.getloadavg())
    output.write_text(json.dumps(results, indent=2))
    plot(results, output.with_suffix('.png'))
    print(f'wrote {output} and {output.with_suffix(".png")}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
