"""bench/compare_trees.py without graphs: its argument rule, the environment a tree runs in, and the
medians and ratios of --summarize."""

from __future__ import annotations

import argparse
import importlib.util
import json
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location('compare_trees', ROOT / 'bench' / 'compare_trees.py')
compare_trees = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(compare_trees)


def _run_json(cpu: float, latency_p99: float) -> dict:
    return {'results': [{'median': {'cpu_ms_per_robot_tick': cpu, 'rate_median_hz': 20.0, 'rate_min_hz': 19.9,
                                    'latency_p50_ms': 24.0, 'latency_p99_ms': latency_p99,
                                    'recorded_fraction': 1.0}}]}


def test_a_tree_must_be_name_equals_a_checkout(tmp_path):
    with pytest.raises(argparse.ArgumentTypeError, match='NAME=PATH'):
        compare_trees._tree('just-a-path')
    with pytest.raises(argparse.ArgumentTypeError, match='not a checkout'):
        compare_trees._tree(f'old={tmp_path}')
    name, root = compare_trees._tree(f'now={ROOT}')
    assert (name, root) == ('now', ROOT)


def test_tree_args_must_be_name_equals_args_and_name_a_tree(capsys):
    with pytest.raises(argparse.ArgumentTypeError, match='NAME=ARGS'):
        compare_trees._tree_args('--executor single_threaded')
    assert compare_trees._tree_args('st=--executor single_threaded') == ('st', '--executor single_threaded')
    with pytest.raises(SystemExit):
        compare_trees.main(['--tree', f'a={ROOT}', '--tree', f'b={ROOT}', '--tree-args', 'c=--executor events'])
    assert '--tree-args names no --tree: c' in capsys.readouterr().err


def _lockstep_json(rtf: float) -> dict:
    return {'results': [{'hosting': 'shared', 'robots': 100, 'real_time_factor': rtf, 'robot_ticks_per_s': 2000.0 * rtf,
                         'cpu_ms_per_tick': {'robots': 40.0, 'leader': 2.0, 'monitor': 5.0, 'range_sensor_sim': 4.0,
                                             'recorder': 20.0, 'runner': 3.0}, 'not_lockstep_ticks': 0}]}


def test_summarize_gives_each_trees_medians_and_its_ratio_to_the_first(tmp_path, capsys):
    (tmp_path / 'trees.json').write_text(json.dumps({'trees': {'old': {}, 'now': {}}}))
    for r, (old, now) in enumerate([(3.0, 1.0), (2.0, 2.0), (4.0, 1.5)], start=1):
        (tmp_path / f'old.wall-process-n10.r{r}.json').write_text(json.dumps(_run_json(old, 100.0 + r)))
        (tmp_path / f'now.wall-process-n10.r{r}.json').write_text(json.dumps(_run_json(now, 40.0 + r)))
        (tmp_path / f'old.lockstep-shared-n100.r{r}.json').write_text(json.dumps(_lockstep_json(1.0 + r)))
        (tmp_path / f'now.lockstep-shared-n100.r{r}.json').write_text(json.dumps(_lockstep_json(0.5 + r)))
    assert compare_trees.main(['--summarize', str(tmp_path)]) == 0
    rows = {(row['tree'], row['config']): row for row in json.loads((tmp_path / 'trees.json').read_text())['summary']}
    old, now = rows['old', 'wall-process-n10'], rows['now', 'wall-process-n10']
    assert old['cpu_ms_per_robot_tick'] == 3.0 and old['ratio_to_old'] == 1.0
    assert now['cpu_ms_per_robot_tick'] == 1.5 and now['ratio_to_old'] == 0.5
    assert now['latency_p99_ms'] == 42.0 and now['runs'] == 3
    lock_old, lock_now = rows['old', 'lockstep-shared-n100'], rows['now', 'lockstep-shared-n100']
    assert lock_old['real_time_factor'] == 3.0 and lock_now['real_time_factor'] == 2.5
    assert lock_now['ratio_to_old'] == pytest.approx(2.5 / 3.0)
    assert lock_now['cpu_shared_ms_per_tick'] == 31.0          # leader, monitor, sensor, recorder; not the runner
    out = capsys.readouterr().out
    assert 'cpu_ms_per_robot_tick / old' in out and '0.50' in out and 'real_time_factor / old' in out and '0.83' in out


def test_a_configuration_is_bench_hosting_n():
    assert compare_trees._config('lockstep:shared:500') == ('lockstep', 'shared', 500)
    with pytest.raises(argparse.ArgumentTypeError, match='BENCH:HOSTING:N'):
        compare_trees._config('wall:hosted:25')


def test_a_tree_runs_without_the_callers_workspace():
    """A checkout's run does not inherit another checkout's library paths or virtual environment
    (an older ``formation shell-env`` appended to them, and its nodes then loaded the caller's messages),
    nor the ROS wheels' mark that their library path is set (its Python would then not set it)."""
    caller = {'PATH': '/work/other/.venv/bin:/usr/local/bin:/usr/bin', 'VIRTUAL_ENV': '/work/other/.venv',
              'LD_LIBRARY_PATH': '/work/other/install/formation_msgs/lib', 'PYTHONPATH': '/work/other/install/x',
              'AMENT_PREFIX_PATH': '/work/other/install/formation_msgs', 'HOME': '/root', 'ROS_DOMAIN_ID': '7',
              '_ROS_WHEELS_BOOTSTRAP_COMPLETE': '1'}
    env = compare_trees.tree_environment(caller)
    assert env == {'PATH': '/usr/local/bin:/usr/bin', 'HOME': '/root', 'ROS_DOMAIN_ID': '7'}
