#!/usr/bin/env python3
"""The wall-time scale benchmark of several checkouts, alternated on one machine: before/after rows
of a change (an older commit's data path, a refactor), or of one checkout with other options.

    python bench/compare_trees.py --tree old=/tmp/old/main --tree now=. --sizes 10,25 --rounds 3
    python bench/compare_trees.py --tree events=. --tree single=. --tree-args "single=--executor single_threaded"

Each ``--tree NAME=PATH`` is a set-up checkout of this repository (``./formation setup`` there). In
every round, for every size, each tree runs its own ``bench/scale.py --hosting process --repeats 1``
once, one after the other, so that every tree sees the same machine, and a load that comes and goes
falls on all of them. The runs of a tree are then summarised by their medians (CPU per robot-tick,
rate, latency, recorded fraction), and each tree gets its ratio to the first one. Nothing else may
run on the machine meanwhile (bench/README.md). Output: a table and one JSON with every run.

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

FIELDS = (('cpu_ms_per_robot_tick', 'CPU ms/tick', '{:.2f}'), ('rate_median_hz', 'rate med Hz', '{:.2f}'),
          ('rate_min_hz', 'rate min Hz', '{:.2f}'), ('latency_p50_ms', 'lat p50 ms', '{:.1f}'),
          ('latency_p99_ms', 'lat p99 ms', '{:.1f}'), ('transport_all_p99_ms', 'trans p99 ms', '{:.1f}'),
          ('recorded_fraction', 'recorded', '{:.2f}'), ('cpu_steal_pct', 'steal %', '{:.1f}'))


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


def _run(root: pathlib.Path, n: int, duration: float, out: pathlib.Path, extra: str | None = None) -> dict | None:
    """One ``bench/scale.py`` run of the tree at ``root`` with N = ``n`` (and the further scale.py
    arguments ``extra``, if given); its result row, or None if it failed."""
    log = out.with_suffix('.log')
    command = (f'eval "$(./formation shell-env 2>/dev/null)" && python bench/scale.py --hosting process '
               f'--sizes {n} --no-extend --repeats 1 --duration {duration:g} --output {out}'
               + ('' if extra is None else ' ' + ' '.join(shlex.quote(a) for a in shlex.split(extra))))
    with open(log, 'w') as f:
        code = subprocess.run(['bash', '-c', command], cwd=root, stdout=f, stderr=subprocess.STDOUT,
                              env=tree_environment(dict(os.environ))).returncode
    if code != 0 or not out.is_file():
        print(f'  run failed (exit {code}), see {log}', file=sys.stderr)
        return None
    return json.loads(out.read_text())['results'][0]['median']


def _summary(runs: dict[str, dict[int, list[dict]]]) -> list[dict]:
    rows = []
    first = next(iter(runs))
    for name, by_n in runs.items():
        for n, results in sorted(by_n.items()):
            row = {'tree': name, 'n': n, 'runs': len(results)}
            for key, _, _ in FIELDS:
                values = [r[key] for r in results if r.get(key) is not None]
                row[key] = statistics.median(values) if values else None
            base = [r['cpu_ms_per_robot_tick'] for r in runs[first].get(n, []) if r.get('cpu_ms_per_robot_tick')]
            row['cpu_ratio_to_' + first] = (row['cpu_ms_per_robot_tick'] / statistics.median(base)
                                           if base and row['cpu_ms_per_robot_tick'] else None)
            rows.append(row)
    return rows


def _print(rows: list[dict]) -> None:
    ratio = next(k for k in rows[0] if k.startswith('cpu_ratio_to_'))
    print(f'{"tree":>8} {"N":>3} {"runs":>4} ' + ' '.join(f'{title:>12}' for _, title, _ in FIELDS)
          + f' {ratio.replace("cpu_ratio_to_", "CPU / "):>12}')
    for row in rows:
        cells = [('-' if row[k] is None else fmt.format(row[k])) for k, _, fmt in FIELDS]
        print(f'{row["tree"]:>8} {row["n"]:>3} {row["runs"]:>4} ' + ' '.join(f'{c:>12}' for c in cells)
              + f' {"-" if row[ratio] is None else format(row[ratio], ".2f"):>12}')
    print('medians over the runs; CPU ms/tick = robot-process CPU per robot tick (bench/scale.py); '
          'the ratio is to the first tree at the same N')


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--tree', type=_tree, action='append', default=[], help='NAME=PATH of a set-up checkout')
    p.add_argument('--tree-args', type=_tree_args, action='append', default=[],
                   help='NAME=ARGS: tree NAME runs scale.py with these further arguments (e.g. "--executor '
                        'single_threaded"); the same checkout may be given twice under two names')
    p.add_argument('--sizes', default='10,25', help='robot counts, one process each (default 10,25)')
    p.add_argument('--rounds', type=int, default=3, help='runs per tree and size, alternated (default 3)')
    p.add_argument('--duration', type=float, default=20.0, help='run length after every robot tracks [s]')
    p.add_argument('--output', type=pathlib.Path, default=None,
                   help='folder of the per-run JSONs and the summary (default bench/results/trees-<date>)')
    p.add_argument('--summarize', type=pathlib.Path, default=None, help='only summarise the runs in this folder')
    args = p.parse_args(argv)
    if args.summarize is not None:
        meta = json.loads((args.summarize / 'trees.json').read_text())
        runs = {name: {} for name in meta['trees']}
        for path in sorted(args.summarize.glob('*-n*-r*.json')):
            name, n, _ = path.stem.rsplit('-', 2)
            runs.setdefault(name, {}).setdefault(int(n[1:]), []).append(json.loads(path.read_text())['results'][0]['median'])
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
    sizes = [int(s) for s in args.sizes.split(',') if s]
    # Absolute: each tree's scale.py runs in its own checkout.
    out = (args.output or pathlib.Path(__file__).resolve().parent / 'results' / f'trees-{datetime.date.today()}').resolve()
    out.mkdir(parents=True, exist_ok=True)
    meta = {'benchmark': 'bench/compare_trees.py', 'date': datetime.datetime.now().isoformat(timespec='seconds'),
            'trees': {name: {'path': str(root), 'commit': subprocess.run(
                ['git', 'rev-parse', '--short', 'HEAD'], cwd=root, capture_output=True, text=True).stdout.strip()}
                | ({'args': tree_args[name]} if name in tree_args else {})
                for name, root in trees.items()},
            'sizes': sizes, 'rounds': args.rounds, 'duration_s': args.duration}
    runs: dict[str, dict[int, list[dict]]] = {name: {} for name in trees}
    for r in range(1, args.rounds + 1):
        for n in sizes:
            for name, root in trees.items():
                result = _run(root, n, args.duration, out / f'{name}-n{n}-r{r}.json', tree_args.get(name))
                if result is not None:
                    runs[name].setdefault(n, []).append(result)
                    print(f'round {r} N={n} {name}: CPU {result["cpu_ms_per_robot_tick"]:.2f} ms/tick, rate '
                          f'{result["rate_median_hz"]:.2f} Hz, latency p99 {result["latency_p99_ms"]:.1f} ms',
                          flush=True)
    rows = _summary(runs)
    _print(rows)
    (out / 'trees.json').write_text(json.dumps({**meta, 'summary': rows}, indent=1))
    print(f'wrote {out}/trees.json')
    return 0


if __name__ == '__main__':
    sys.exit(main())
