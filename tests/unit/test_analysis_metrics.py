"""Unit tests of the analysis stages bag -> arrays -> metrics (no DDS).

Metrics are checked on synthetic arrays with known answers; the bag -> arrays stage on small
bags written here in tmp_path (rosbags' writer for a cleanly closed bag, mcap's writer without
finish() for one left by a killed recorder).
"""

from __future__ import annotations

import pathlib
import shutil

import numpy as np
import pytest
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as BagWriter
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from formation_core.formation import regular_polygon_positions
from formation_core.scenario import scenario_from_dict
from formation_core.sensing import GraphClass
from formation_core.simulate import classify_all, simulate
from formation_analysis import metrics as M
from formation_analysis.arrays import RunArrays, from_simulation, hold, load_run
from formation_ros.codes import CLASS_UNKNOWN, STATE_READY, class_label

MSG_DIR = pathlib.Path(__file__).resolve().parents[2] / 'src' / 'formation_msgs' / 'msg'
SIDE = 1.0
TRIANGLE = regular_polygon_positions(3, SIDE)        # (3, 2), centred on the origin


def triangle_dict(**changes) -> dict:
    data = {
        'name': 'synthetic_triangle', 'dimension': 2, 'duration': 3.0,
        'robots': [{'id': i + 1, 'initial_position': TRIANGLE[i].tolist(), 'sensing_range': 5.0} for i in range(3)],
        'formation': {'shape': 'regular_polygon', 'side': SIDE, 'pairs': 'all', 'weight': 1.0, 'leader_weight': 1.0},
        'leader': {'path': {'type': 'straight_line', 'start': [0.0, 0.0], 'direction': [1.0, 0.0]}, 'c0': 0.1},
        'reference': {'c': 0.5},
        'robot_model': {'type': 'single_integrator', 'tracking_gain': 2.0, 'max_speed': 1.0},
        'rates': {'control_hz': 10.0, 'leader_hz': 10.0, 'sensor_hz': 10.0, 'monitor_hz': 10.0},
    }
    data.update(changes)
    return data


def synthetic_arrays(scenario, positions, *, classes=None, adjacency=None, rho=None) -> RunArrays:
    """RunArrays of robots at ``positions`` (T, m, n) [m; world] with the leader at the origin."""
    positions = np.asarray(positions, dtype=float)
    t_len, m, n = positions.shape
    time = np.arange(t_len) * 0.1
    adjacency = np.ones((t_len, m, m), dtype=bool) & ~np.eye(m, dtype=bool) if adjacency is None else adjacency
    classes = np.zeros(t_len, dtype=np.int64) if classes is None else np.asarray(classes)
    rho = np.zeros((t_len, m)) if rho is None else rho
    return RunArrays(
        scenario=scenario, bag_path=pathlib.Path('<memory>'), start_stamp_ns=0, dt=0.1, time=time,
        positions=positions, references=positions, positions_tilde=positions, references_tilde=positions,
        tracking_error=rho, robot_state=np.zeros((t_len, m), dtype=np.int64), safety_active=np.zeros((t_len, m), bool),
        leader_position=np.zeros((t_len, n)),
        s0=0.1 * time, rho_a=rho.sum(axis=1), leader_running=np.ones(t_len, dtype=bool), graph_time=time,
        adjacency=adjacency, graph_complete=np.ones(t_len, dtype=bool), status_time=time, graph_class=classes,
        formation_value_reference_recorded=np.zeros(t_len), formation_value_true_recorded=np.zeros(t_len),
        weak_component_count_recorded=np.ones(t_len, dtype=np.int64), status_references_tilde=positions,
        status_positions_tilde=positions)


# --- metrics on synthetic arrays ------------------------------------------------------------

def test_exact_triangle_has_zero_F_and_zero_pair_errors():
    sc = scenario_from_dict(triangle_dict())
    arrays = synthetic_arrays(sc, np.broadcast_to(TRIANGLE, (5, 3, 2)))
    met = M.compute_metrics(arrays)
    np.testing.assert_allclose(met.formation_value_reference, 0.0, atol=1e-24)
    np.testing.assert_allclose(met.formation_value_true, 0.0, atol=1e-24)
    np.testing.assert_allclose(met.pair_errors, 0.0, atol=1e-12)
    assert met.pair_errors.shape == (5, 3)
    assert met.scalars['final_formation_error_m'] == pytest.approx(0.0, abs=1e-12)
    assert met.scalars['time_to_threshold_s'] == 0.0              # already there at t = 0
    assert met.scalars['final_graph_class'] == 'global'
    assert met.scalars['min_inter_robot_distance_m'] == pytest.approx(SIDE)


def test_pair_errors_of_a_stretched_triangle():
    sc = scenario_from_dict(triangle_dict())
    stretched = TRIANGLE * np.array([2.0, 1.0])
    pairs, err = M.pair_distance_errors(stretched[None], sc.formation)
    expected = np.linalg.norm(stretched[pairs[:, 0]] - stretched[pairs[:, 1]], axis=1) - SIDE
    np.testing.assert_allclose(err[0], expected, rtol=1e-12)
    assert M.final_formation_error(err) == pytest.approx(np.max(np.abs(expected)))


def test_time_to_threshold_of_an_exponential():
    t = np.arange(0.0, 20.0, 0.001)
    f = 3.0 * np.exp(-t)
    # exp(-t) <= 1e-3 from t = ln(1000) on, to the grid step.
    assert M.time_to_threshold(t, f, 1e-3) == pytest.approx(np.log(1000.0), abs=1e-3)
    assert M.time_to_threshold(t, f, 1e-12) is None               # exp(-20) > 1e-12 * 3: not reached
    bumped = f.copy()
    bumped[(t > 10.0) & (t < 11.0)] = 1.0                         # goes back above the level
    assert M.time_to_threshold(t, bumped, 1e-3) == pytest.approx(11.0, abs=1e-3)
    bumped[-1] = 1.0                                              # ends above: not "for good"
    assert M.time_to_threshold(t, bumped, 1e-3) is None
    with_nan = f.copy()
    with_nan[:5] = np.nan                                         # F(0) is the first finite value
    assert M.time_to_threshold(t, with_nan, 1e-3) == pytest.approx(np.log(1000.0) + 0.005, abs=1e-3)
    with pytest.raises(ValueError, match='threshold'):
        M.time_to_threshold(t, f, -1.0)


def test_end_median_ignores_a_final_spike():
    t = np.arange(0.0, 10.0, 0.1)
    f = np.full_like(t, 1e-5)
    f[-3:] = 1e-2                                                 # the run ends in a short disturbance
    f[:5] = np.nan
    assert M.end_median(t, f, 2.0) == pytest.approx(1e-5)
    assert M.end_median(t, f, 0.15) == pytest.approx(1e-2)
    assert np.isnan(M.end_median(t, np.full_like(t, np.nan), 2.0))
    sc = scenario_from_dict(triangle_dict())
    with pytest.raises(ValueError, match='end_window'):
        M.compute_metrics(synthetic_arrays(sc, np.broadcast_to(TRIANGLE, (2, 3, 2))), end_window=0.0)


def test_class_timeline_segments_and_durations():
    t = np.array([0.0, 0.5, 1.0, 1.5, 2.0, 2.5])
    c = np.array([CLASS_UNKNOWN, 0, 0, 1, 1, 2])
    seg = M.class_segments(t, c, end=3.0)
    assert seg == [(0.0, 0.5, 'unknown'), (0.5, 1.5, 'global'), (1.5, 2.5, 'weakly_connected'),
                   (2.5, 3.0, 'disconnected')]
    assert M.class_durations(seg) == pytest.approx({'unknown': 0.5, 'global': 1.0, 'weakly_connected': 1.0,
                                                    'disconnected': 0.5})
    assert class_label(CLASS_UNKNOWN) == 'unknown' and class_label(1) == 'weakly_connected'


def test_component_counts_and_classes_of_each_digraph():
    sc = scenario_from_dict(triangle_dict())
    full = np.ones((3, 3), dtype=bool) & ~np.eye(3, dtype=bool)
    one_way = full.copy()
    one_way[1, 2] = False                                         # 2 -> 1 only: weakly connected
    isolated = full.copy()
    isolated[2, :] = isolated[:, 2] = False                       # robot 3 alone: two components
    adj = np.stack([full, one_way, isolated])
    np.testing.assert_array_equal(M.component_counts(adj), [1, 1, 2])
    np.testing.assert_array_equal(classify_all(adj, sc.formation),
                                  [GraphClass.GLOBAL, GraphClass.WEAKLY_CONNECTED, GraphClass.DISCONNECTED])


def test_certificate_held_and_came_true_or_failed():
    sc = scenario_from_dict(triangle_dict())
    near = TRIANGLE * 1.05
    held = M.start_certificate(near, sc.formation, sc.sensing_ranges)
    assert held.holds
    short = M.start_certificate(near, sc.formation, np.full(3, 1.0))   # ranges below eps_ij > a_ij = 1 m
    assert not short.holds
    assert M.certificate_outcome(True, np.array([CLASS_UNKNOWN, 0, 0]))['came_true'] is True
    failed = M.certificate_outcome(True, np.array([0, 0, 1, 0]))
    assert failed['came_true'] is False and failed['stayed_global'] is False
    none = M.certificate_outcome(False, np.array([1, 1]))
    assert none['came_true'] is None and none['holds'] is False

    # Through compute_metrics: held at the start, but the recorded class left 'global'.
    x = np.broadcast_to(near, (4, 3, 2))
    met = M.compute_metrics(synthetic_arrays(sc, x, classes=[0, 0, 1, 1]))
    cert = met.scalars['certificate']
    assert cert['holds'] is True and cert['came_true'] is False
    assert met.scalars['graph_classes_seen'] == ['global', 'weakly_connected']
    far = scenario_from_dict(triangle_dict(robots=[
        {'id': i + 1, 'initial_position': TRIANGLE[i].tolist(), 'sensing_range': 0.9} for i in range(3)]))
    met = M.compute_metrics(synthetic_arrays(far, x, classes=[2, 2, 2, 2]))
    assert met.scalars['certificate']['holds'] is False and met.scalars['certificate']['came_true'] is None


def test_min_inter_robot_distance_and_tracking_errors():
    t = np.array([0.0, 1.0, 2.0])
    x = np.array([[[0.0, 0.0], [3.0, 0.0], [0.0, 4.0]],
                  [[0.0, 0.0], [0.5, 0.0], [0.0, 4.0]],         # robots 0 and 1 closest, at t = 1
                  [[0.0, 0.0], [2.0, 0.0], [np.nan, np.nan]]])  # skipped: a robot is missing
    d, when, pair = M.min_inter_robot_distance(t, x)
    assert d == pytest.approx(0.5) and when == 1.0 and pair == (0, 1)
    assert M.min_inter_robot_distance(t, x[:, :1]) is None
    rho = np.array([[0.1, np.nan], [0.3, np.nan], [0.2, np.nan]])
    np.testing.assert_array_equal(M.max_tracking_errors(rho), [0.3, np.nan])


def test_recorded_agreement():
    rec = np.array([np.nan, 1.0, 0.5, 0.25])
    recomputed = np.array([2.0, 1.0, 0.5, 0.26])
    out = M.recorded_agreement(rec, recomputed, scale=2.0)
    assert out['samples'] == 3
    assert out['max_abs_error'] == pytest.approx(0.01) and out['max_error_over_scale'] == pytest.approx(0.005)
    assert out['median_error_over_scale'] == 0.0
    assert M.recorded_agreement(np.full(2, np.nan), recomputed[:2], 1.0)['samples'] == 0


def test_metrics_of_a_batch_run_match_the_simulator():
    sc = scenario_from_dict(triangle_dict(robots=[
        {'id': 1, 'initial_position': [0.4, -0.3], 'sensing_range': 5.0},
        {'id': 2, 'initial_position': [0.1, 0.8], 'sensing_range': 5.0},
        {'id': 3, 'initial_position': [-0.7, -0.2], 'sensing_range': 5.0}]))
    result = simulate(sc, duration=10.0)
    met = M.compute_metrics(from_simulation(sc, result))
    np.testing.assert_allclose(met.formation_value_reference, result.formation_value_reference, rtol=1e-12, atol=1e-30)
    np.testing.assert_allclose(met.formation_value_true, result.formation_value_true, rtol=1e-12, atol=1e-30)
    s = met.scalars
    assert s['recorded_formation_value_reference_agreement']['max_error_over_scale'] < 1e-12
    assert s['formation_value_reference_ratio'] < 1e-3 and s['converged']
    assert s['final_graph_class'] == 'global' and s['graph_classes_seen'] == ['global']
    assert s['certificate']['holds'] and s['certificate']['came_true']
    assert s['max_tracking_error_all_m'] == pytest.approx(float(result.tracking_error.max()))
    assert s['weak_component_count_final'] == 1
    assert s['final_formation_error_m'] < 1e-3


def test_hold_is_a_zero_order_hold():
    t = np.array([0.0, 1.0, 2.0])
    v = np.array([10.0, 11.0, 12.0])
    np.testing.assert_array_equal(hold(t, v, np.array([-0.5, 0.0, 0.99, 1.0, 5.0])), [np.nan, 10.0, 10.0, 11.0, 12.0])


def test_compute_metrics_rejects_a_bad_threshold():
    sc = scenario_from_dict(triangle_dict())
    with pytest.raises(ValueError, match='threshold'):
        M.compute_metrics(synthetic_arrays(sc, np.broadcast_to(TRIANGLE, (2, 3, 2))), threshold=0.0)


def test_run_arrays_checks_shapes():
    sc = scenario_from_dict(triangle_dict())
    with pytest.raises(ValueError, match='positions'):
        synthetic_arrays(sc, np.zeros((3, 2, 2)))


# --- bag -> arrays on small bags written here -----------------------------------------------

def _typestore():
    ts = get_typestore(Stores.ROS2_JAZZY)
    for f in sorted(MSG_DIR.glob('*.msg')):
        ts.register(get_types_from_msg(f.read_text(), f'formation_msgs/msg/{f.stem}'))
    return ts


START_NS = 1_000_000_000_000          # the leader starts at 1000 s on the graph clock
STEP_NS = 100_000_000                 # 0.1 s


def _messages(ts, lockstep_leader: bool = False):
    """``[(topic, msgtype, stamp_ns, msg)]`` of a 3-s triangle run moving along x at 0.1 m/s.

    Robots report READY 20 ms after the leader's start (held backwards), then TRACKING every
    0.1 s at +20 ms; the sensing graph loses robot 3 from t = 2.0 s. ``lockstep_leader``: the
    leader's first running state is the one after the first step (k = 1, s0 already moved), as in
    a lock-step run; the state of k = 0 (s0 at the start) says not running.
    """
    T = ts.types
    Time, Header, Point = T['builtin_interfaces/msg/Time'], T['std_msgs/msg/Header'], T['geometry_msgs/msg/Point']

    def header(ns):
        return Header(stamp=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000), frame_id='world')

    def point(v):
        v = list(v) + [0.0] * (3 - len(v))
        return Point(x=float(v[0]), y=float(v[1]), z=float(v[2]))

    out = []
    for k in range(-5, 31):                     # leader: not running before the start
        ns = START_NS + k * STEP_NS
        s0 = max(k, 0) * 0.01
        out.append(('/formation/leader', 'formation_msgs/msg/LeaderState', ns, T['formation_msgs/msg/LeaderState'](
            header=header(ns), s0=s0, s0_rate=0.1, rho_a=0.06, position=point([s0, 0.0]),
            velocity=T['geometry_msgs/msg/Vector3'](x=0.1, y=0.0, z=0.0),
            running=k >= 1 if lockstep_leader else k >= 0, robots_reporting=3,
            stale_robot_ids=np.zeros(0, dtype=np.uint32))))
    for r in range(3):
        for k in range(0, 31):
            ns = START_NS + k * STEP_NS + 20_000_000
            s0 = k * 0.01
            state = STATE_READY if k == 0 else 0
            pos = TRIANGLE[r] + [s0, 0.0]
            out.append((f'/robot_{r + 1}/status', 'formation_msgs/msg/RobotStatus', ns,
                        T['formation_msgs/msg/RobotStatus'](
                            header=header(ns), robot_id=r + 1, state=state, position=point(pos), reference=point(pos),
                            reference_relative=point(TRIANGLE[r]), tracking_error=0.01 * (r + 1), s_rate=0.5,
                            gradient_norm=0.0, local_formation_value=0.0, partners_sensed=2, partners_total=2,
                            step_limited=False, path_advance=0.0, sensed_pose_age=0.0, dropped_messages=0,
                            safety_active=False, closest_sensed_distance=float('inf'),
                            safety_infeasible_ticks=0, plant_state=np.zeros(0))))
    full = [(i, j) for i in (1, 2, 3) for j in (1, 2, 3) if i != j]
    for k in range(-3, 31):
        ns = START_NS + k * STEP_NS + 10_000_000
        edges = [(i, j) for i, j in full if k < 20 or 3 not in (i, j)]
        positions = [np.nan] * 9 if k == -3 else [0.0] * 9   # the first graph misses poses (start-up)
        out.append(('/formation/sensing_graph', 'formation_msgs/msg/SensingGraph', ns,
                    T['formation_msgs/msg/SensingGraph'](
                        header=header(ns), robot_ids=np.array([1, 2, 3], dtype=np.uint32),
                        sensing_ranges=np.full(3, 5.0), positions=np.array(positions, dtype=float),
                        edge_from=np.array([e[0] for e in edges], dtype=np.uint32),
                        edge_to=np.array([e[1] for e in edges], dtype=np.uint32))))
    for k in range(-2, 31):
        ns = START_NS + k * STEP_NS + 50_000_000
        cls = CLASS_UNKNOWN if k < 1 else (0 if k < 20 else 2)
        out.append(('/formation/status', 'formation_msgs/msg/FormationStatus', ns,
                    T['formation_msgs/msg/FormationStatus'](
                        header=header(ns), graph_class=cls, formation_value_reference=0.0 if cls != 255 else np.nan,
                        formation_value_true=0.0 if cls != 255 else np.nan, s0=0.0,
                        robot_ids=np.array([1, 2, 3], dtype=np.uint32), weak_component=np.zeros(3, dtype=np.uint32),
                        weak_component_count=1, strong_component=np.zeros(3, dtype=np.uint32), strong_component_count=1,
                        formation_pairs=3, formation_pairs_sensed=3, stale_robot_ids=np.zeros(0, dtype=np.uint32))))
    out.sort(key=lambda m: m[2])
    return out


def write_bag(path: pathlib.Path, lockstep_leader: bool = False) -> dict[str, int]:
    """A cleanly closed rosbag2 (MCAP) bag; returns messages per topic."""
    ts = _typestore()
    counts: dict[str, int] = {}
    with BagWriter(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {}
        for topic, msgtype, ns, msg in _messages(ts, lockstep_leader):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(conns[topic], ns + 1_000_000, ts.serialize_cdr(msg, msgtype))   # received 1 ms later
            counts[topic] = counts.get(topic, 0) + 1
    return counts


def write_killed_bag(path: pathlib.Path, metadata_from: pathlib.Path, keep_fraction: float) -> None:
    """The same messages as a recorder killed mid-run leaves them: small chunks, no summary or
    footer, the file cut at ``keep_fraction`` of its length, the last flush's metadata.yaml."""
    ts = _typestore()
    path.mkdir()
    shutil.copy(metadata_from / 'metadata.yaml', path / 'metadata.yaml')
    name = next(metadata_from.glob('*.mcap')).name
    with open(path / name, 'wb') as f:
        writer = McapWriter(f, chunk_size=2048, compression=CompressionType.NONE)
        writer.start(profile='ros2', library='test')
        schemas, channels = {}, {}
        for topic, msgtype, ns, msg in _messages(ts):
            if msgtype not in schemas:
                schemas[msgtype] = writer.register_schema(msgtype, 'ros2msg', ts.generate_msgdef(msgtype)[0].encode())
            if topic not in channels:
                channels[topic] = writer.register_channel(topic, 'cdr', schemas[msgtype])
            writer.add_message(channels[topic], ns + 1_000_000, ts.serialize_cdr(msg, msgtype), ns + 1_000_000)
        f.flush()                                       # killed: no writer.finish()
    data = (path / name).read_bytes()
    (path / name).write_bytes(data[:int(len(data) * keep_fraction)])


@pytest.mark.parametrize('lockstep_leader', [False, True], ids=['wall', 'lockstep'])
def test_load_run_reads_a_bag_onto_the_grid(tmp_path, lockstep_leader):
    """Both ways a leader starts give t = 0 at the start state (s0 not yet moved, robots READY)."""
    counts = write_bag(tmp_path / 'bag', lockstep_leader)
    sc = scenario_from_dict(triangle_dict())
    arrays = load_run(tmp_path / 'bag', scenario=sc)
    comp = arrays.completeness
    assert comp.complete and comp.footer_present and comp.metadata_present and not comp.missing
    assert comp.messages_read == counts == comp.messages_in_metadata
    assert arrays.start_stamp_ns == START_NS
    np.testing.assert_allclose(arrays.time, np.arange(31) * 0.1, atol=1e-12)
    # t = 0: the READY status (20 ms after the start) is held backwards: the start state.
    np.testing.assert_allclose(arrays.positions[0], TRIANGLE, atol=1e-12)
    assert np.all(arrays.robot_state[:2] == STATE_READY) and np.all(arrays.robot_state[2:] == 0)
    # t = 1.0 s holds the status of 0.92 s (stamped k = 9): x shifted by s0 = 0.09.
    np.testing.assert_allclose(arrays.positions[10], TRIANGLE + [0.09, 0.0], atol=1e-12)
    np.testing.assert_allclose(arrays.references_tilde[10], TRIANGLE, atol=1e-12)
    np.testing.assert_allclose(arrays.positions_tilde[10], TRIANGLE, atol=1e-12)
    np.testing.assert_allclose(arrays.tracking_error[5], [0.01, 0.02, 0.03])
    np.testing.assert_allclose(arrays.s0[10], 0.10)
    np.testing.assert_allclose(arrays.leader_position[10], [0.1, 0.0])
    assert arrays.leader_running[1:].all() and arrays.leader_running[0] == (not lockstep_leader)
    # Event series start at their last message before t = 0.
    assert arrays.graph_time[0] == pytest.approx(-0.09) and arrays.status_time[0] == pytest.approx(-0.05)
    assert arrays.graph_complete.all()                  # the pre-start graph without poses is before that
    assert arrays.adjacency[-1].sum() == 2 and arrays.adjacency[0].sum() == 6

    met = M.compute_metrics(arrays)
    s = met.scalars
    assert s['formation_value_reference_start'] == pytest.approx(0.0, abs=1e-20)
    assert s['final_formation_error_m'] == pytest.approx(0.0, abs=1e-12)
    assert s['weak_component_count_max'] == 2 and s['weak_component_count_final'] == 2
    assert s['final_graph_class'] == 'disconnected' and s['final_graph_class_monitor'] == 'disconnected'
    assert [seg[2] for seg in s['class_timeline']] == ['unknown', 'global', 'disconnected']
    assert s['certificate']['holds'] and s['certificate']['came_true'] is False
    assert s['max_tracking_error_m'] == {'1': 0.01, '2': 0.02, '3': 0.03}
    assert s['s0_travelled'] == pytest.approx(0.3)


def test_load_run_of_a_killed_recorder_reads_what_is_whole(tmp_path):
    write_bag(tmp_path / 'whole')
    write_killed_bag(tmp_path / 'killed', tmp_path / 'whole', keep_fraction=0.6)
    sc = scenario_from_dict(triangle_dict())
    arrays = load_run(tmp_path / 'killed', scenario=sc)
    comp = arrays.completeness
    assert not comp.complete and not comp.closed_properly and not comp.footer_present and comp.metadata_present
    assert comp.missing and all(comp.messages_read.get(t, 0) + n == comp.messages_in_metadata[t]
                                for t, n in comp.missing.items())
    assert any('footer' in note for note in comp.notes)
    assert 0.5 < arrays.time[-1] < 3.0                 # analysed as far as it is whole
    np.testing.assert_allclose(arrays.positions[0], TRIANGLE, atol=1e-12)
    met = M.compute_metrics(arrays)
    assert met.scalars['completeness']['complete'] is False
    assert met.scalars['final_formation_error_m'] == pytest.approx(0.0, abs=1e-12)


def test_load_run_finds_the_scenario_of_a_run_folder(tmp_path):
    import yaml
    from formation_analysis.arrays import AnalysisError
    run = tmp_path / 'run'
    run.mkdir()
    write_bag(run / 'bag')
    with pytest.raises(AnalysisError, match='scenario'):
        load_run(run / 'bag')
    (run / 'scenario.yaml').write_text(yaml.safe_dump(triangle_dict()))
    for path in (run, run / 'bag'):
        assert load_run(path).scenario.name == 'synthetic_triangle'
    with pytest.raises(AnalysisError, match='neither'):
        load_run(tmp_path)


@pytest.mark.parametrize('hz', [20.0, 25.0, 30.0, 12.5])
def test_the_grid_holds_each_ticks_own_sample(hz):
    """Tick k's stamp, (k * dt_ns) * 1e-9 s, and the grid's t_k = k * dt differ by an ulp for some k;
    the grid still holds tick k's sample at t_k, never tick k - 1's."""
    from formation_analysis.arrays import hold_indices

    k = np.arange(20_000)
    stamps = np.array([round(i * 1e9 / hz) for i in k]) * 1e-9
    grid = k * (1.0 / hz)
    assert np.any(grid < stamps)                          # the case that needs the resolution
    np.testing.assert_array_equal(hold_indices(stamps, grid), k)
