#!/usr/bin/env python3
"""Benchmarks of several checkouts, alternated on one machine: before/after rows of a change (an
older commit's data path, a refactor), or of one checkout with other options.

    python bench/compare_trees.py --tree old=/tmp/old/main --tree now=. --configs wall:process:25,wall:shared:100
    python bench/compare_trees.py --tree old=/tmp/old/main --tree now=. --configs lockstep:process:25,lockstep:shared:500
    python bench/compare_trees.py --tree events=. --tree single=. --tree-args "single=--executor single_threaded"

Each ``--tree NAME=PATH`` is a set-up checkout of this repository (``./formation setup`` there). A
configuration ``BENCH:HOSTING:N`` is one run of that tree's own benchmark: ``wall`` is
``bench/scale.py --hosting HOSTING --sizes N --repeats 1`` (rate, latency, CPU per robot tick on
wall time), ``lockstep`` is ``bench/lockstep_scale.py`` with N robots of that hosting, one repeat
(real-time factor, robot-ticks/s, CPU per tick by node). In every round, for every configuration,
each tree runs once, one after the other, so that every tree sees the same machine, and a load
that comes and goes falls on all of them. The runs of a tree are summarised by their medians, and
each tree gets its ratios to the first one. Nothing else may run on the machine meanwhile
(bench/README.md). Output: a table and one JSON with every run.

``--summarize DIR`` redoes the table from the per-run JSONs of an earlier comparison in DIR.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import pathlib
import shlex
import statistics
import subprocess
import sys

FIELDS = {
    'wall': (('cpu_ms_per_robot_tick', 'CPU ms/tick', '{:.2f}'), ('rate_median_hz', 'rate med Hz', '{:.2f}'),
             ('rate_min_hz', 'rate min Hz', '{:.2f}'), ('latency_p50_ms', 'lat p50 ms', '{:.1f}'),
             ('latency_p99_ms', 'lat p99 ms', '{:.1f}'), ('transport_all_p99_ms', 'trans p99 ms', '{:.1f}'),
             ('recorded_fraction', 'recorded', '{:.2f}'), ('cpu_shared_total_pct', 'shared CPU %', '{:.0f}'),
             ('cpu_steal_pct', 'steal %', '{:.1f}')),
    'lockstep': (('real_time_factor', 'RTF', '{:.2f}'), ('robot_ticks_per_s', 'robot-ticks/s', '{:.0f}'),
                 ('cpu_robots_ms_per_tick', 'robots ms/tick', '{:.2f}'),
                 ('cpu_shared_ms_per_tick', 'shared ms/tick', '{:.2f}'),
                 ('not_lockstep_ticks', 'not lock-step', '{:.0f}')),
}
#: The figure of each benchmark that the ratio to the first tree is given for (higher is better?).
RATIO_FIELD = {'wall': ('cpu_ms_per_robot_tick', False), 'lockstep': ('real_time_factor', True)}


def _tree_args(text: str) -> tuple[str, str]:
    name, sep, value = text.partition('=')
    if not sep or not name or not value:
        raise argparse.ArgumentTypeError(f'--tree-args must be NAME=ARGS, got {text!r}')
    return name, value


def _tree(text: str) -> tuple[str, pathlib.Path]:
    name, sep, path = text.partition('=')
    if not sep or not name or not path:
        raise argparse.ArgumentTypeError(f'--tree must be NAME=PATH, got {text!r}')
    root = pathlib.Path(path).resolve()
    if not (root / 'bench' / 'scale.py').is_file() or not (root / 'formation').is_file():
        raise argparse.ArgumentTypeError(f'--tree {name}: {root} is not a checkout of this repository '
                                         '(no bench/scale.py or formation)')
    return name, root


#: What a checkout's ``formation shell-env`` sets: a tree runs without the caller's values, so that
#: it never loads another tree's libraries (an older shell-env appended to what it inherited). The
#: ROS wheels' bootstrapper (a .pth of the venv) sets LD_LIBRARY_PATH and re-executes Python once,
#: marking it done: a caller started from a venv's python would pass the mark on without the path.
TREE_VARIABLES = ('VIRTUAL_ENV', 'AMENT_PREFIX_PATH', 'PYTHONPATH', 'LD_LIBRARY_PATH', 'CMAKE_PREFIX_PATH',
                  'COLCON_PREFIX_PATH', 'ROS_PACKAGE_PATH', '_ROS_WHEELS_BOOTSTRAP_COMPLETE')


def tree_environment(environ: dict[str, str]) -> dict[str, str]:
    """``environ`` without :data:`TREE_VARIABLES` and without virtual environments on ``PATH``."""
    env = {k: v for k, v in environ.items() if k not in TREE_VARIABLES}
    env['PATH'] = os.pathsep.join(p for p in environ.get('PATH', '').split(os.pathsep)
                                  if p and not p.endswith(os.path.join('.venv', 'bin')))
    return env


def _config(text: str) -> tuple[str, str, int]:
    bench, hosting, n = (text.split(':') + ['', '', ''])[:3]
    if bench not in FIELDS or hosting not in ('process', 'shared') or not n.isdigit():
        raise argparse.ArgumentTypeError(f'a configuration is BENCH:HOSTING:N with BENCH wall or lockstep and '
                                         f'HOSTING process or shared, got {text!r}')
    return bench, hosting, int(n)


def _name(config: tuple[str, str, int]) -> str:
    return '{}-{}-n{}'.format(*config)


def _run(root: pathlib.Path, config: tuple[str, str, int], duration: float, out: pathlib.Path,
         extra: str | None = None) -> dict | None:
    """One benchmark run of the tree at ``root`` in ``config`` (and the further arguments ``extra``,
    if given); its result row, or None if it failed."""
    bench, hosting, n = config
    log = out.with_suffix('.log')
    if bench == 'wall':
        command = (f'python bench/scale.py --hosting {hosting} --sizes {n} --no-extend --repeats 1 '
                   f'--duration {duration:g} --output {out}')
    else:
        sizes = f'--process-sizes {n} --shared-sizes ""' if hosting == 'process' else f'--process-sizes "" --shared-sizes {n}'
        command = (f'python bench/lockstep_scale.py {sizes} --repeats 1 --duration {duration:g} '
                   f'--work-dir {out.with_suffix("")}-work && cp "$(ls -t bench/results/lockstep-*.json | head -1)" {out}')
    command = ('eval "$(./formation shell-env 2>/dev/null)" && ' + command
               + ('' if extra is None else ' ' + ' '.join(shlex.quote(a) for a in shlex.split(extra))))
    with open(log, 'w') as f:
        code = subprocess.run(['bash', '-c', command], cwd=root, stdout=f, stderr=subprocess.STDOUT,
                              env=tree_environment(dict(os.environ))).returncode
    if code != 0 or not out.is_file():
        print(f'  run failed (exit {code}), see {log}', file=sys.stderr)
        return None
    return _row(bench, json.loads(out.read_text()))


def _row(bench: str, result: dict) -> dict:
    """The figures of one run's JSON."""
    if bench == 'wall':
        return result['results'][0]['median']
    row = result['results'][0]
    cpu = row['cpu_ms_per_tick']
    return {'real_time_factor': row['real_time_factor'], 'robot_ticks_per_s': row['robot_ticks_per_s'],
            'cpu_robots_ms_per_tick': cpu.get('robots'),
            'cpu_shared_ms_per_tick': sum(v for k, v in cpu.items() if k not in ('robots', 'runner') and v is not None),
            'not_lockstep_ticks': row['not_lockstep_ticks'], 'cpu_ms_per_tick': cpu}


def _summary(runs: dict[str, dict[str, list[dict]]]) -> list[dict]:
    rows = []
    first = next(iter(runs))
    for name, by_config in runs.items():
        for config, results in sorted(by_config.items()):
            bench = config.split('-')[0]
            row = {'tree': name, 'config': config, 'runs': len(results)}
            for key, _, _ in FIELDS[bench]:
                values = [r[key] for r in results if r.get(key) is not None]
                row[key] = statistics.median(values) if values else None
            key, _ = RATIO_FIELD[bench]
            base = [r[key] for r in runs[first].get(config, []) if r.get(key)]
            row['ratio_to_' + first] = row[key] / statistics.median(base) if base and row[key] else None
            rows.append(row)
    return rows


def _print(rows: list[dict]) -> None:
    ratio = next(k for k in rows[0] if k.startswith('ratio_to_'))
    for bench in FIELDS:
        these = [row for row in rows if row['config'].startswith(bench + '-')]
        if not these:
            continue
        key, _ = RATIO_FIELD[bench]
        print(f'{"tree":>8} {"configuration":>22} {"runs":>4} ' + ' '.join(f'{t:>14}' for _, t, _ in FIELDS[bench])
              + f' {key + " / " + ratio.replace("ratio_to_", ""):>28}')
        for row in these:
            cells = [('-' if row[k] is None else fmt.format(row[k])) for k, _, fmt in FIELDS[bench]]
            print(f'{row["tree"]:>8} {row["config"]:>22} {row["runs"]:>4} ' + ' '.join(f'{c:>14}' for c in cells)
                  + f' {"-" if row[ratio] is None else format(row[ratio], ".2f"):>28}')
    print('medians over the runs; wall: CPU ms/tick = robot-process CPU per robot tick and shared CPU % = '
          'recorder, leader, monitor and sensor (bench/scale.py); lockstep: CPU per tick of the robot '
          'processes and of the shared nodes (bench/lockstep_scale.py); each ratio is to the first tree '
          'in the same configuration')


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--tree', type=_tree, action='append', default=[], help='NAME=PATH of a set-up checkout')
    p.add_argument('--tree-args', type=_tree_args, action='append', default=[],
                   help='NAME=ARGS: tree NAME runs scale.py with these further arguments (e.g. "--executor '
                        'single_threaded"); the same checkout may be given twice under two names')
    p.add_argument('--configs', type=lambda t: [_config(c) for c in t.split(',') if c],
                   default=[('wall', 'process', 10), ('wall', 'process', 25)],
                   help='BENCH:HOSTING:N,... (BENCH wall or lockstep, HOSTING process or shared; '
                        'default wall:process:10,wall:process:25)')
    p.add_argument('--rounds', type=int, default=3, help='runs per tree and configuration, alternated (default 3)')
    p.add_argument('--duration', type=float, default=20.0,
                   help='run length [s]: wall, after every robot tracks; lockstep, of sim time')
    p.add_argument('--output', type=pathlib.Path, default=None,
                   help='folder of the per-run JSONs and the summary (default bench/results/trees-<date>)')
    p.add_argument('--summarize', type=pathlib.Path, default=None, help='only summarise the runs in this folder')
    args = p.parse_args(argv)
    if args.summarize is not None:
        meta = json.loads((args.summarize / 'trees.json').read_text())
        runs = {name: {} for name in meta['trees']}
        for path in sorted(args.summarize.glob('*.r*.json')):
            name, config, _ = path.stem.split('.', 2)
            runs.setdefault(name, {}).setdefault(config, []).append(_row(config.split('-')[0],
                                                                         json.loads(path.read_text())))
        rows = _summary(runs)
        _print(rows)
        (args.summarize / 'trees.json').write_text(json.dumps({**meta, 'summary': rows}, indent=1))
        return 0
    if len(args.tree) < 2:
        p.error('give at least two --tree NAME=PATH')
    trees = dict(args.tree)
    tree_args = dict(args.tree_args)
    unknown = sorted(set(tree_args) - set(trees))
    if unknown:
        p.error(f'--tree-args names no --tree: {", ".join(unknown)}')
    # Absolute: each tree's benchmark runs in its own checkout.
    out = (args.output or pathlib.Path(__file__).resolve().parent / 'results' / f'trees-{datetime.date.today()}').resolve()
    out.mkdir(parents=True, exist_ok=True)
    meta = {'benchmark': 'bench/compare_trees.py', 'date': datetime.datetime.now().isoformat(timespec='seconds'),
            'trees': {name: {'path': str(root), 'commit': subprocess.run(
                ['git', 'rev-parse', '--short', 'HEAD'], cwd=root, capture_output=True, text=True).stdout.strip()}
                | ({'args': tree_args[name]} if name in tree_args else {})
                for name, root in trees.items()},
            'configs': [_name(c) for c in args.configs], 'rounds': args.rounds, 'duration_s': args.duration}
    (out / 'trees.json').write_text(json.dumps(meta, indent=1))   # so that an interrupted comparison can be summarised
    runs: dict[str, dict[str, list[dict]]] = {name: {} for name in trees}
    for r in range(1, args.rounds + 1):
        for config in args.configs:
            for name, root in trees.items():
                result = _run(root, config, args.duration, out / f'{name}.{_name(config)}.r{r}.json', tree_args.get(name))
                if result is not None:
                    runs[name].setdefault(_name(config), []).append(result)
                    shown = ', '.join(f'{title} {"-" if result.get(k) is None else fmt.format(result[k])}'
                                      for k, title, fmt in FIELDS[config[0]])
                    print(f'round {r} {_name(config)} {name}: {shown}', flush=True)
    rows = _summary(runs)
    _print(rows)
    (out / 'trees.json').write_text(json.dumps({**meta, 'summary': rows}, indent=1))
    print(f'wrote {out}/trees.json')
    return 0


if __name__ == '__main__':
    sys.exit(main())
