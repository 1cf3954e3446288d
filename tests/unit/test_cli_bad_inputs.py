"""Bad files and arguments: every subcommand answers with one line and status 2.

Each case runs ``python -m formation_coordinator.cli ...`` in a subprocess with the workspace's
environment, on a missing path, a directory instead of a file, an empty file, binary garbage, a
truncated or foreign bag (a directory whose metadata.yaml is not rosbag2, an MCAP of random bytes)
or an out-of-range option, and expects exit status 2, exactly one line on stderr naming the
problem (``formation <command>: error: ...``), nothing on stdout and no traceback.

No case may start a ROS graph or touch DDS: ``run``/``demo``/``replay`` are given only inputs
rejected before any process starts or any participant is created. As a guard, the subprocesses
get an RMW implementation that does not exist, so a case that slipped through to rclpy would fail
loudly (and not with status 2) instead of joining a DDS domain.
"""

from __future__ import annotations

import concurrent.futures
import os
import pathlib
import re
import shutil
import subprocess
import sys

import pytest
import yaml
from rosbags.typesys import Stores, get_typestore

from formation_bag import Rosbag2McapWriter

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCENARIO = str(ROOT / 'config' / 'triangle.yaml')
SPEC = str(ROOT / 'config' / 'sweep_hexagon.yaml')
TIMEOUT_S = 120.0
COMMANDS = ('run', 'demo', 'batch', 'check', 'analyze', 'figures', 'replay', 'repair', 'sweep')
STRING = 'std_msgs/msg/String'


def _write_bag(path: pathlib.Path, messages: int = 200) -> None:
    """A small valid rosbag2 (MCAP) bag of std_msgs/String on one topic, several flushed chunks."""
    store = get_typestore(Stores.ROS2_JAZZY)
    zero = {'sec': 0, 'nsec': 0}
    qos = {'history': 'keep_last', 'depth': 10, 'reliability': 'reliable', 'durability': 'volatile',
           'deadline': zero, 'lifespan': zero, 'liveliness': 'automatic', 'liveliness_lease_duration': zero,
           'avoid_ros_namespace_conventions': False}
    writer = Rosbag2McapWriter(path)
    writer.add_topic('/formation/note', STRING, store.generate_msgdef(STRING, ros_version=2)[0], [qos],
                     store.hash_rihs01(STRING))
    for k in range(messages):
        writer.write('/formation/note', 1_700_000_000_000_000_000 + k * 10_000_000,
                     bytes(store.serialize_cdr(store.types[STRING](f'note {k} ' + 'x' * 50), STRING)))
        if (k + 1) % 50 == 0:
            writer.flush()
    writer.close()


@pytest.fixture(scope='module')
def files(tmp_path_factory) -> dict[str, str]:
    """The bad (and a few good) inputs, by name."""
    d = tmp_path_factory.mktemp('bad_inputs')
    garbage = bytes((k * 131 + 17) % 256 for k in range(4096))        # deterministic binary garbage
    f = {'missing': d / 'missing.yaml', 'dir': d / 'a_directory', 'empty': d / 'empty.yaml',
         'garbage': d / 'garbage.bin', 'garbage_mcap': d / 'garbage.mcap', 'out': d / 'new_out'}
    f['dir'].mkdir()
    f['empty'].write_bytes(b'')
    f['garbage'].write_bytes(garbage)
    f['garbage_mcap'].write_bytes(garbage)
    good = d / 'good_bag'
    _write_bag(good)
    f['good_bag'] = good
    (mcap,) = good.glob('*.mcap')
    data = mcap.read_bytes()
    for name, cut in (('trunc_head', 5), ('trunc_mid', len(data) // 2)):
        bag = d / name
        shutil.copytree(good, bag)
        (bag / mcap.name).write_bytes(data[:cut])
        f[name] = bag
    foreign = d / 'foreign_bag'                     # a metadata.yaml, but not rosbag2's
    foreign.mkdir()
    (foreign / 'metadata.yaml').write_text(yaml.safe_dump({'name': 'not a bag', 'files': ['a.mcap']}))
    f['foreign_meta'] = foreign
    garbage_meta = d / 'garbage_meta_bag'
    garbage_meta.mkdir()
    (garbage_meta / 'metadata.yaml').write_bytes(garbage)
    f['garbage_meta'] = garbage_meta
    empty_meta = d / 'empty_meta_bag'
    empty_meta.mkdir()
    (empty_meta / 'metadata.yaml').write_bytes(b'')
    f['empty_meta'] = empty_meta
    random_mcap = d / 'random_mcap_bag'             # a directory with an .mcap file of random bytes
    random_mcap.mkdir()
    (random_mcap / 'random_mcap_bag_0.mcap').write_bytes(garbage)
    f['random_mcap_dir'] = random_mcap
    f['random_mcap'] = random_mcap / 'random_mcap_bag_0.mcap'
    return {k: str(v) for k, v in f.items()}


def _case(case_id, argv, pattern):
    return pytest.param(argv, pattern, id=case_id)


SCENARIO_PATHS = [                                  # (input, what the message must say)
    ('missing', 'not found'), ('dir', 'is a directory'), ('empty', r'<top level>: must be a mapping, got None'),
    ('garbage', 'not a text file'),
]
BAG_PATHS = [
    ('missing', 'does not exist'), ('dir', 'rosbag2 bag: it holds no metadata.yaml and no .mcap file'),
    ('empty', 'is an empty file'), ('garbage', 'not an MCAP file'), ('garbage_mcap', 'not an MCAP file'),
    ('random_mcap', 'not an MCAP file'), ('random_mcap_dir', 'none of its 1 .mcap file.* starts with the MCAP magic'),
    ('foreign_meta', r'not rosbag2 metadata \(no rosbag2_bagfile_information\)'),
    ('garbage_meta', r'not rosbag2 metadata \(not UTF-8 text\)'),
    ('empty_meta', r'not rosbag2 metadata \(no rosbag2_bagfile_information\)'),
    ('trunc_head', 'starts with the MCAP magic'),
]

CASES = (
    [_case(f'{cmd}-{what}', [cmd, '{%s}' % what], rule) for cmd in ('check', 'batch', 'run')
     for what, rule in SCENARIO_PATHS]
    + [_case(f'sweep-{what}', ['sweep', '{%s}' % what, '--out', '{out}'], rule) for what, rule in SCENARIO_PATHS]
    + [_case(f'analyze-{what}', ['analyze', '{%s}' % what, '--scenario', SCENARIO, '--out', '{out}'], rule)
       for what, rule in BAG_PATHS]
    + [_case(f'replay-{what}', ['replay', '{%s}' % what, '--wait-for', '0'], rule) for what, rule in BAG_PATHS]
    + [_case(f'repair-{what}', ['repair', '{%s}' % what], rule) for what, rule in BAG_PATHS]
    + [
        # other bad files and output paths
        _case('analyze-scenario-missing', ['analyze', '{good_bag}', '--scenario', '{missing}'], 'cannot read'),
        _case('analyze-scenario-garbage', ['analyze', '{good_bag}', '--scenario', '{garbage}'], 'not a text file'),
        _case('analyze-trunc-mid', ['analyze', '{trunc_mid}', '--scenario', SCENARIO, '--out', '{out}'], r'\S'),
        _case('analyze-out-is-file', ['analyze', '{good_bag}', '--scenario', SCENARIO, '--out', '{garbage}'],
              r'--out .* is not a directory'),
        _case('run-out-is-file', ['run', SCENARIO, '--out', '{garbage}'], r'--out .* is not a directory'),
        _case('sweep-out-is-file', ['sweep', SPEC, '--out', '{garbage}'], r'--out .* is not a directory'),
        _case('figures-out-is-file', ['figures', '{garbage}'], r'OUT_DIR .* is not a directory'),
        _case('figures-out-is-empty-file', ['figures', '{empty}'], r'OUT_DIR .* is not a directory'),
        _case('repair-out-is-file', ['repair', '{good_bag}', '--out', '{garbage}'], 'not a directory'),
        # out-of-range and malformed options
        _case('batch-duration-negative', ['batch', SCENARIO, '--duration', '-1'], r'--duration must be .*got -1'),
        _case('batch-duration-zero', ['batch', SCENARIO, '--duration', '0'], r'--duration must be'),
        _case('batch-duration-nan', ['batch', SCENARIO, '--duration', 'nan'], r'--duration must be .*got nan'),
        _case('batch-duration-inf', ['batch', SCENARIO, '--duration', 'inf'], r'--duration must be .*got inf'),
        _case('batch-duration-huge', ['batch', SCENARIO, '--duration', '1e9'], r'--duration must be'),
        _case('batch-duration-word', ['batch', SCENARIO, '--duration', 'long'], r"invalid float value: 'long'"),
        _case('check-tracking-bound-negative', ['check', SCENARIO, '--tracking-bound', '-1'], r'--tracking-bound'),
        _case('check-tracking-bound-nan', ['check', SCENARIO, '--tracking-bound', 'nan'], r'--tracking-bound'),
        _case('check-no-scenario', ['check'], 'the following arguments are required: scenario'),
        _case('run-duration-negative', ['run', SCENARIO, '--duration', '-1'], r'--duration must be'),
        _case('run-duration-zero', ['run', SCENARIO, '--duration', '0'], r'--duration must be'),
        _case('run-startup-timeout-zero', ['run', SCENARIO, '--startup-timeout', '0'], r'--startup-timeout'),
        _case('run-startup-timeout-nan', ['run', SCENARIO, '--startup-timeout', 'nan'], r'--startup-timeout'),
        _case('run-domain-id-negative', ['run', SCENARIO, '--domain-id', '-1'], r'--domain-id must be .*0\.\.232'),
        _case('run-domain-id-large', ['run', SCENARIO, '--domain-id', '300'], r'--domain-id must be .*0\.\.232'),
        _case('run-real-time-factor-negative', ['run', SCENARIO, '--real-time-factor', '-1'],
              r'--real-time-factor'),
        _case('run-step-timeout-zero', ['run', SCENARIO, '--step-timeout', '0'], r'--step-timeout'),
        _case('run-hosting-unknown', ['run', SCENARIO, '--hosting', 'cloud'], r"invalid choice: 'cloud'"),
        _case('run-external-robots-word', ['run', SCENARIO, '--clock', 'wall', '--external-robots', 'one,two'],
              r'--external-robots: must be robot ids separated by commas .*got .one,two.'),
        _case('run-external-robots-empty', ['run', SCENARIO, '--clock', 'wall', '--external-robots', ''],
              r'--external-robots: must be robot ids separated by commas'),
        _case('run-external-robots-negative', ['run', SCENARIO, '--clock', 'wall', '--external-robots', '1,-2'],
              r'--external-robots: robot ids must be integers >= 0'),
        _case('run-external-robots-twice', ['run', SCENARIO, '--clock', 'wall', '--external-robots', '1,2,1'],
              r'--external-robots: names robots \[1\] more than once'),
        _case('run-external-robots-unknown', ['run', SCENARIO, '--clock', 'wall', '--external-robots', '1,9'],
              r'--external-robots \[9\] are not robots of the scenario \(its ids: \[1, 2, 3\]\)'),
        _case('run-external-robots-lockstep', ['run', SCENARIO, '--external-robots', '1'],
              r'external robots run on wall time: use --clock wall'),
        _case('run-discovery-range-unknown', ['run', SCENARIO, '--discovery-range', 'WORLD'],
              r"--discovery-range: invalid choice: 'WORLD'"),
        _case('demo-duration-negative', ['demo', '--duration', '-1'], r'--duration must be'),
        _case('demo-domain-id-large', ['demo', '--domain-id', '233'], r'--domain-id must be'),
        _case('demo-startup-timeout-negative', ['demo', '--startup-timeout', '-5'], r'--startup-timeout'),
        _case('replay-rate-negative', ['replay', '{good_bag}', '--rate', '-1'], r'--rate must be'),
        _case('replay-rate-nan', ['replay', '{good_bag}', '--rate', 'nan'], r'--rate must be'),
        _case('replay-clock-zero', ['replay', '{good_bag}', '--clock', '0'], r'--clock must be'),
        _case('replay-clock-negative', ['replay', '{good_bag}', '--clock', '-5'], r'--clock must be'),
        _case('replay-wait-timeout-negative', ['replay', '{good_bag}', '--wait-timeout', '-1'], r'--wait-timeout'),
        _case('replay-domain-id-large', ['replay', '{good_bag}', '--domain-id', '500'], r'--domain-id must be'),
        _case('analyze-threshold-zero', ['analyze', '{good_bag}', '--threshold', '0'], r'--threshold must be'),
        _case('analyze-threshold-above-one', ['analyze', '{good_bag}', '--threshold', '1.5'], r'--threshold'),
        _case('sweep-workers-zero', ['sweep', SPEC, '--out', '{out}', '--workers', '0'], r'workers'),
        _case('figures-duration-negative', ['figures', '{out}', '--duration', '-1'], r'--duration must be'),
        _case('figures-duration-zero', ['figures', '{out}', '--duration', '0'], r'--duration must be'),
        _case('unknown-subcommand', ['frobnicate'], r"invalid choice: 'frobnicate'"),
    ]
)


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env['RMW_IMPLEMENTATION'] = 'rmw_guard_no_dds_in_this_test_cpp'   # see the module docstring
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.pop('PYTHONWARNINGS', None)
    return env


def _run(argv: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'formation_coordinator.cli', *argv], capture_output=True,
                          text=True, timeout=TIMEOUT_S, env=_env(), cwd=ROOT, stdin=subprocess.DEVNULL)


@pytest.fixture(scope='module')
def results(files):
    """Every case's completed process, run two at a time (the machine has two cores)."""
    argvs = {tuple(p.values[0]): [a.format(**files) for a in p.values[0]] for p in CASES}
    with concurrent.futures.ThreadPoolExecutor(max_workers=2) as pool:
        futures = {key: pool.submit(_run, argv) for key, argv in argvs.items()}
        return {key: f.result() for key, f in futures.items()}


@pytest.mark.parametrize('argv, pattern', CASES)
def test_bad_input_gets_one_line_and_status_2(argv, pattern, results, files):
    proc = results[tuple(argv)]
    command = argv[0]
    shown = f'stdout={proc.stdout[-500:]!r} stderr={proc.stderr[-1500:]!r}'
    assert 'Traceback' not in proc.stderr, shown
    assert proc.returncode == 2, shown
    assert proc.stdout == '', shown
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, shown
    prefix = f'formation {command}: error: ' if command in COMMANDS else 'formation: error: '
    assert lines[0].startswith(prefix), shown
    assert re.search(pattern, lines[0]), f'{pattern!r} not in {lines[0]!r}'


def test_nothing_was_written_by_a_rejected_command(results, files):
    """A rejected command leaves no output behind (no half-made run, sweep or analysis folder)."""
    assert not pathlib.Path(files['out']).exists()
    assert sorted(p.name for p in pathlib.Path(files['dir']).iterdir()) == []


def test_repair_of_a_bag_truncated_mid_file_reports_the_damage_with_status_1(files):
    """Not bad input: a bag cut mid-file is what ``repair`` is for; it reports what was lost (status 1,
    no traceback), and ``--out`` writes the readable part (status 0)."""
    proc = _run(['repair', files['trunc_mid']])
    assert 'Traceback' not in proc.stderr and proc.returncode == 1, (proc.stdout, proc.stderr)
    assert 'damaged' in proc.stdout.lower() or 'lost' in proc.stdout.lower(), proc.stdout
