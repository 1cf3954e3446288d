"""Unit tests of formation_analysis.sweep (ROS-free sweeps) and the ``formation sweep`` command.

Specs and scenarios are written in memory (inline scenario mappings); tables go to tmp_path. The
cases run in this process (the inline engine) or in a process pool; the Dask engine, worker
failures, failing cases and the Parquet table are tested in test_sweep_engines.py.
"""

import argparse
import copy

import numpy as np
import pytest

from formation_analysis.sweep import (
    CLASS_LABELS,
    COLUMNS,
    SweepSpecError,
    SweepTableError,
    class_counts,
    load_sweep_spec,
    phase_grid,
    read_results,
    run_sweep,
    sweep_cases,
    sweep_spec_from_dict,
)
from formation_core.sweep_maths import converge_time
from formation_coordinator.cli import sweep as sweep_command

HEXAGON = {
    'name': 'hexagon', 'dimension': 2, 'duration': 8.0,
    'robots': [{'id': i, 'initial_position': [0.0, 0.0], 'sensing_range': 2.6} for i in range(6)],
    'formation': {'shape': 'regular_polygon', 'side': 1.0, 'pairs': 'all'},   # size (diameter) 2 m
    'leader': {'path': {'type': 'straight_line', 'start': [0.0, 0.0], 'direction': [1.0, 0.0]}, 'c0': 0.1},
    'reference': {'c': 0.1},
    'robot_model': {'type': 'perfect'},
    'rates': {'control_hz': 20.0, 'leader_hz': 20.0, 'sensor_hz': 20.0, 'monitor_hz': 10.0},
}
LAWS = {'gradient': {'type': 'gradient'},
        'local': {'type': 'social_potential', 'spacing': 1.0, 'repulsion_width': 0.5}}

# Corners of the (delta / size, spread) grid, for both laws:
#   delta / size 1.6 (3.2 m, above the 2 m diameter), spread 0.02: global;
#   delta / size 0.2 (0.4 m, below the 1 m side), spread 1.0 (start noise 2 m): disconnected;
#   delta / size 0.7 (1.4 m: the sides but not the sqrt(3) m diagonals), spread 0.02: weakly connected.
CORNERS = {(1.6, 0.02): 'global', (0.2, 1.0): 'disconnected', (0.7, 0.02): 'weakly_connected'}


def small_spec(**override):
    data = {'name': 'small', 'scenarios': {'hexagon': copy.deepcopy(HEXAGON)}, 'laws': copy.deepcopy(LAWS),
            'delta_over_size': [0.2, 0.7, 1.6], 'spread': [0.02, 1.0], 'seeds': 2, 'seed': 7, 'duration': 8.0}
    data.update(override)
    return sweep_spec_from_dict(data, 'small.yaml')


@pytest.fixture(scope='module')
def small_table(tmp_path_factory):
    out = tmp_path_factory.mktemp('sweep')
    report = run_sweep(small_spec(), out, 'inline')
    return out, report


def test_small_sweep_reproduces_the_three_classes_at_the_corners(small_table):
    _, report = small_table
    assert report.ran == len(report.rows) == 3 * 2 * 2 * 2 and report.skipped == 0
    seen = set()
    for row in report.rows:
        key = (float(row['delta_over_size']), float(row['spread']))
        if key in CORNERS:
            assert row['final_class'] == CORNERS[key], row
            seen.add((key, row['law']))
        assert float(row['min_distance_m']) > 0.0
    assert len(seen) == len(CORNERS) * len(LAWS)
    counts = class_counts(report.rows)
    assert set(counts) == set(LAWS) and all(counts[law][label] > 0 for law in LAWS for label in CLASS_LABELS)
    assert [int(r['case_id']) for r in report.rows] == list(range(len(report.rows)))


def test_section_3_1_guarantee_is_never_contradicted(small_table):
    _, report = small_table
    held = [r for r in report.rows if r['certificate_holds'] == 'true']
    assert held, 'the grid has no case where the condition holds'
    for row in report.rows:
        if row['law'] == 'gradient' and row['certificate_holds'] == 'true':
            assert row['always_global'] == 'true' and row['final_class'] == 'global', row
            assert float(row['certificate_margin_m']) > 0
        if row['always_global'] == 'true':
            assert row['initial_class'] == row['final_class'] == 'global'


def test_section_3_1_guarantee_holds_on_many_random_starts(tmp_path):
    # Denser near the guarantee's edge: every gradient-law case whose start satisfies the
    # condition must stay global all along (perfect tracking, the certificate's setting).
    spec = small_spec(laws={'gradient': {'type': 'gradient'}}, delta_over_size=[1.02, 1.05, 1.1, 1.2],
                      spread=[0.005, 0.01, 0.02, 0.03], seeds=3, duration=10.0)
    rows = run_sweep(spec, tmp_path, 'pool', workers=2).rows
    held = [r for r in rows if r['certificate_holds'] == 'true']
    assert len(held) >= 10
    assert all(r['always_global'] == 'true' for r in held), [r for r in held if r['always_global'] != 'true']


def test_same_seed_gives_the_byte_identical_table(small_table, tmp_path):
    out, _ = small_table
    run_sweep(small_spec(), tmp_path / 'pool', 'pool', workers=2)
    first = (out / 'results.csv').read_bytes()
    assert (tmp_path / 'pool' / 'results.csv').read_bytes() == first
    run_sweep(small_spec(seed=8), tmp_path / 'other_seed', 'inline')
    assert (tmp_path / 'other_seed' / 'results.csv').read_bytes() != first


def test_resuming_skips_finished_cases(small_table, tmp_path):
    out, report = small_table
    full = (out / 'results.csv').read_bytes()
    resumed = tmp_path / 'resumed'
    resumed.mkdir()
    (resumed / 'sweep_spec.json').write_bytes((out / 'sweep_spec.json').read_bytes())
    lines = full.decode().splitlines(keepends=True)
    kept = [lines[0]] + [ln for k, ln in enumerate(lines[1:]) if k not in (1, 5, 6)]
    kept.append(lines[2][:25])               # a row cut off mid-write by an interruption
    (resumed / 'results.csv').write_text(''.join(kept))
    again = run_sweep(small_spec(), resumed, 'inline')
    assert again.ran == 3 and again.skipped == len(report.rows) - 3
    assert (resumed / 'results.csv').read_bytes() == full
    done = run_sweep(small_spec(), resumed, 'pool', workers=2)
    assert done.ran == 0 and done.skipped == len(report.rows)
    assert (resumed / 'results.csv').read_bytes() == full


def test_a_table_of_another_spec_is_not_mixed_in(small_table):
    out, _ = small_table
    with pytest.raises(SweepSpecError, match='different sweep spec'):
        run_sweep(small_spec(seeds=3), out, 'inline')


def test_cases_are_keyed_so_laws_and_ranges_share_their_starts():
    cases = sweep_cases(small_spec())
    assert len(cases) == 24 and [c.case_id for c in cases] == list(range(24))
    by_key = {}
    for c in cases:
        by_key.setdefault(c.spawn_key, set()).add((c.law, c.delta_over_size, c.spread))
    assert set(by_key) == {(1, 0, 0), (1, 0, 1)}      # one start per seed, whatever law, delta, spread


def test_random_sampling_draws_reproducible_points_in_the_box():
    spec = small_spec(sampling='random', samples=5, delta_over_size=[0.5, 1.5], spread=[0.0, 0.3], seeds=1)
    cases = sweep_cases(spec)
    assert len(cases) == 5 * len(LAWS)
    assert all(0.5 <= c.delta_over_size <= 1.5 and 0.0 <= c.spread <= 0.3 for c in cases)
    assert [c.delta_over_size for c in cases] == [c.delta_over_size for c in sweep_cases(spec)]
    assert [c.delta_over_size for c in cases[:5]] == [c.delta_over_size for c in cases[5:]]   # same points per law


def test_per_robot_range_profile_scales_each_range(tmp_path):
    # Figure 2 (b): robot 0 sees 2.6 m, the others 1.2 m (delta / size 0.6 of the 2 m hexagon).
    spec = small_spec(laws={'gradient': {'type': 'gradient'}}, delta_over_size=[1.0], spread=[0.02], seeds=1,
                      profiles={'one_long': [1.3, 0.6, 0.6, 0.6, 0.6, 0.6]})
    (row,) = run_sweep(spec, tmp_path, 'inline').rows
    assert row['profile'] == 'one_long' and row['final_class'] == 'weakly_connected'
    assert row['certificate_holds'] == 'false'


@pytest.mark.parametrize('override, message', [
    ({'delta_over_size': []}, 'delta_over_size: must be a non-empty list of numbers'),
    ({'delta_over_size': [0.5, -1.0]}, 'delta_over_size[1]: must be a finite number > 0, got -1.0'),
    ({'spread': [0.1, 0.1]}, 'spread: must not repeat a value'),
    ({'seeds': 0}, 'seeds: must be an integer >= 1, got 0'),
    ({'sampling': 'sobol'}, "sampling: must be 'grid' or 'random'"),
    ({'sampling': 'random'}, 'delta_over_size: must be a list of 2 numbers'),
    ({'laws': {'bad': {'type': 'social_potential'}}}, 'laws.bad.spacing: required field missing'),
    ({'profiles': {'p': [1.0, 2.0]}}, 'profiles.p: must be a list of 6 numbers'),
    ({'profiles': {'p': 2.0}}, 'profiles.p: must be 1.0 (uniform)'),
    ({'start': 'grid'}, 'start: must be one of target, scenario, disc'),
    ({'converge_threshold': 1.5}, 'converge_threshold: must be < 1'),
    ({'durations': 3.0}, 'durations: unknown key'),
    ({'scenarios': {'h': 'no_such_file.yaml'}}, 'scenarios.h: cannot read scenario file'),
])
def test_bad_spec_fields_are_named(override, message):
    with pytest.raises(SweepSpecError) as info:
        small_spec(**override)
    assert str(info.value).startswith('small.yaml: ') and message in str(info.value), str(info.value)


def test_specs_and_scenarios_share_one_checker(tmp_path):
    """The spec's errors are the scenario checker's (formation_core.validation): the same rule reads
    the same, several unknown keys are named together, and a key given twice is refused."""
    from formation_core.scenario import ScenarioError, scenario_from_dict
    from formation_core.validation import FieldError

    with pytest.raises(SweepSpecError) as spec_error:
        small_spec(duration=-2.0)
    bad = dict(copy.deepcopy(HEXAGON), duration=-2.0)
    with pytest.raises(ScenarioError) as scenario_error:
        scenario_from_dict(bad, 'small.yaml')
    expected = 'small.yaml: duration: must be a finite number > 0, got -2.0'
    assert str(spec_error.value) == str(scenario_error.value) == expected
    assert isinstance(spec_error.value, FieldError) and isinstance(scenario_error.value, FieldError)
    assert (spec_error.value.path, spec_error.value.value) == ('duration', -2.0)
    with pytest.raises(SweepSpecError, match=r"^small.yaml: <top level>: unknown keys 'a', 'b' \(allowed here: name, "):
        small_spec(a=1, b=2)
    (tmp_path / 'twice.yaml').write_text('name: x\nname: y\n')
    with pytest.raises(SweepSpecError, match='twice.yaml: not valid YAML: .*found duplicate key'):
        load_sweep_spec(tmp_path / 'twice.yaml')
    (tmp_path / 'spec.yaml').write_text('name: s\nscenarios: {h: base.yaml}\nlaws: {g: {type: gradient}}\n'
                                        'delta_over_size: [1.0]\nspread: [0.1]\n')
    (tmp_path / 'base.yaml').write_text('name: a\nname: b\n')
    with pytest.raises(ScenarioError, match='base.yaml: not valid YAML: .*found duplicate key'):
        load_sweep_spec(tmp_path / 'spec.yaml')


def test_bad_base_scenario_is_reported_with_its_field():
    bad = copy.deepcopy(HEXAGON)
    bad['reference']['c'] = -1.0
    with pytest.raises(ValueError, match=r'scenarios.h: reference.c: must be a finite number > 0'):
        small_spec(scenarios={'h': bad})


def test_converge_time_is_when_f_stays_below_the_threshold():
    t = np.arange(6.0)
    assert converge_time(t, np.array([1.0, 0.5, 1e-4, 0.5, 1e-4, 1e-5]), 1e-3) == 4.0
    assert np.isnan(converge_time(t, np.array([1.0, 1e-4, 1e-4, 1e-4, 1e-4, 0.1]), 1e-3))
    assert converge_time(t, np.zeros(6), 1e-3) == 0.0


def test_phase_grid_takes_the_majority_and_ties_go_to_the_worse_class():
    def row(d, s, cls, cert='false'):
        return {'scenario': 'h', 'profile': 'u', 'law': 'g', 'delta_over_size': str(d), 'spread': str(s),
                'final_class': cls, 'certificate_holds': cert}
    rows = [row(1.0, 0.1, 'global', 'true'), row(1.0, 0.1, 'global', 'true'), row(1.0, 0.1, 'disconnected', 'true'),
            row(0.5, 0.1, 'global'), row(0.5, 0.1, 'weakly_connected', 'true'),
            row(0.5, 0.3, 'disconnected')]
    g = phase_grid(rows, 'h', 'u', 'g')
    np.testing.assert_array_equal(g.delta_over_size, [0.5, 1.0])
    np.testing.assert_array_equal(g.spread, [0.1, 0.3])
    np.testing.assert_array_equal(g.final_class, [[1, 0], [2, -1]])
    np.testing.assert_array_equal(g.certificate_all, [[False, True], [False, False]])
    np.testing.assert_allclose(g.agreement, [[0.5, 2 / 3], [1.0, 0.0]])


def test_read_results_ignores_a_row_cut_off_mid_write(tmp_path):
    path = tmp_path / 'results.csv'
    path.write_text(','.join(COLUMNS) + '\n' + ','.join(['0'] + ['x'] * (len(COLUMNS) - 1)) + '\n1,hex')
    assert [r['case_id'] for r in read_results(path)] == ['0']
    path.write_text('a,b\n')
    with pytest.raises(SweepTableError, match='not a sweep results table'):
        read_results(path)


# --- the command -------------------------------------------------------------------------------------------

def test_sweep_command_writes_the_table_and_the_phase_diagram(tmp_path, capsys):
    import yaml
    (tmp_path / 'hexagon.yaml').write_text(yaml.safe_dump(HEXAGON))
    spec = {'name': 'cli', 'scenarios': {'hexagon': 'hexagon.yaml'}, 'laws': LAWS, 'delta_over_size': [0.7, 1.6],
            'spread': [0.02], 'seeds': 1, 'duration': 2.0}
    (tmp_path / 'spec.yaml').write_text(yaml.safe_dump(spec))
    parser = argparse.ArgumentParser()
    sweep_command.add_sweep_parser(parser.add_subparsers(dest='command'))
    args = parser.parse_args(['sweep', str(tmp_path / 'spec.yaml'), '--out', str(tmp_path / 'out'),
                              '--engine', 'inline', '--quiet'])
    assert args.handler is sweep_command.run_sweep
    assert sweep_command.run_sweep(args) == 0
    captured = capsys.readouterr()
    lines = captured.out.splitlines()
    assert lines[0] == 'inline (this process, one case at a time)'
    assert lines[1].startswith('sweep cli: 4 cases (4 run now, 0 already in the table) in ')
    assert captured.err == ''                       # --quiet: no progress lines
    for name in ('results.csv', 'results.parquet', 'phase_diagram.png', 'phase_diagram.svg', 'sweep_spec.json'):
        assert (tmp_path / 'out' / name).stat().st_size > 0
    assert not (tmp_path / 'out' / 'errors.txt').exists()
    assert sweep_command.run_sweep(args) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == 'no engine started: all 4 cases are in the table'
    assert '(0 run now, 4 already in the table)' in lines[1]


@pytest.mark.parametrize('argv, message', [
    (['--workers', '0'], 'workers must be an integer >= 1, got 0'),
    (['--engine', 'inline', '--workers', '2'], 'the inline engine runs one case at a time'),
    (['--engine', 'pool', '--scheduler', 'tcp://127.0.0.1:8786'], "a scheduler address is for the dask engine"),
    (['--scheduler', 'not an address'], "scheduler must be an address like tcp://HOST:PORT, got 'not an address'"),
])
def test_sweep_command_rejects_bad_engine_options(tmp_path, argv, message):
    parser = argparse.ArgumentParser()
    sweep_command.add_sweep_parser(parser.add_subparsers(dest='command'))
    import yaml
    (tmp_path / 'spec.yaml').write_text(yaml.safe_dump({'name': 'x', 'scenarios': {'h': HEXAGON}, 'laws': LAWS,
                                                        'delta_over_size': [1.0], 'spread': [0.1]}))
    args = parser.parse_args(['sweep', str(tmp_path / 'spec.yaml'), '--out', str(tmp_path / 'out'), *argv])
    with pytest.raises(ValueError) as info:
        sweep_command.run_sweep(args)
    assert message in str(info.value)
    assert not (tmp_path / 'out').exists()          # nothing written before the options are checked


def test_workers_and_scheduler_exclude_each_other(tmp_path, capsys):
    parser = argparse.ArgumentParser()
    sweep_command.add_sweep_parser(parser.add_subparsers(dest='command'))
    with pytest.raises(SystemExit):
        parser.parse_args(['sweep', 'spec.yaml', '--out', 'o', '--workers', '2', '--scheduler', 'tcp://h:1'])
    assert 'not allowed with argument' in capsys.readouterr().err
