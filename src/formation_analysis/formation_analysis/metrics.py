"""Stage 2 of the analysis: metrics, pure functions on arrays.

Every equation is formation_core's (F of eq. (1): :func:`formation_core.formation.formation_value`;
components: :func:`formation_core.sensing.weak_components`; the class:
:func:`formation_core.sensing.classify`; Section 3.1: :func:`formation_core.certificate.global_keeping_certificate`);
nothing is re-implemented. The functions take plain arrays (time ``(T,)`` [s], positions
``(T, m, n)`` [m], ...) so they are testable on synthetic data; :func:`compute_metrics` applies
them to a :class:`~.arrays.RunArrays` and bundles the result in a frozen :class:`RunMetrics`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formation_core.certificate import Certificate, global_keeping_certificate
from formation_core.formation import Formation, formation_value, pair_distances
from formation_core.sensing import GraphClass, distance_matrix, weak_components
from formation_core.simulate import classify_all, simulate
from formation_core.sweep_maths import converge_time

from formation_ros.codes import CLASS_UNKNOWN, STATE_HOLDING, class_label

from .arrays import RunArrays, hold_indices

# F below this counts as zero [m^4]: position rounding of ~1e-12 m on metre-scale distances
# gives F ~ (2 a e)^2 ~ 1e-24; exact shapes evaluate to ~1e-31.
F_ZERO = 1e-24

# --- F, pair errors ---------------------------------------------------------------------------

def formation_value_series(x_tilde: np.ndarray, formation: Formation) -> np.ndarray:
    """F of eq. (1) at every sample of ``x_tilde`` ``(T, m, n)`` [m; leader frame] -> ``(T,)`` [m^4] (NaN where a robot is NaN)."""
    return formation_value(x_tilde, formation)


def recorded_agreement(recorded: np.ndarray, recomputed: np.ndarray, scale: float) -> dict:
    """How far the monitor's F ``(S,)`` is from F recomputed at the same instants ``(S,)`` [m^4].

    Only samples where both are finite count. ``scale`` [m^4] (e.g. F at the start) normalises
    the error. Returns ``{'samples', 'max_abs_error', 'max_error_over_scale',
    'median_error_over_scale'}`` (None when no sample). The maximum is large where the bag lost
    robot statuses that the monitor did receive (the recomputation then holds older ones); the
    median is the typical agreement.
    """
    ok = np.isfinite(recorded) & np.isfinite(recomputed)
    if not np.any(ok):
        return {'samples': 0, 'max_abs_error': None, 'max_error_over_scale': None, 'median_error_over_scale': None}
    diff = np.abs(recorded[ok] - recomputed[ok])
    err, med = float(np.max(diff)), float(np.median(diff))
    return {'samples': int(ok.sum()), 'max_abs_error': err,
            'max_error_over_scale': err / scale if scale > 0 else None,
            'median_error_over_scale': med / scale if scale > 0 else None}


def pair_distance_errors(positions: np.ndarray, formation: Formation) -> tuple[np.ndarray, np.ndarray]:
    """``|x_i - x_j| - a_ij`` over the formation's active pairs (w_ij > 0).

    Args:
        positions: ``(T, m, n)`` [m] (any frame: distances are frame-free).
    Returns:
        ``(pairs (P', 2) robot indices, errors (T, P') [m])``.
    """
    active = formation.weights > 0
    return formation.pairs[active], pair_distances(positions, formation)[..., active] - formation.distances[active]


def final_formation_error(pair_errors: np.ndarray) -> float | None:
    """``max |pair error|`` at the last sample where every pair is finite [m] (None: no such sample)."""
    e = np.asarray(pair_errors, dtype=float)
    if e.ndim != 2 or e.shape[1] == 0:
        return 0.0 if e.ndim == 2 and len(e) else None
    ok = np.flatnonzero(np.all(np.isfinite(e), axis=1))
    return None if not ok.size else float(np.max(np.abs(e[ok[-1]])))


def time_to_threshold(time: np.ndarray, values: np.ndarray, threshold: float, floor: float = 0.0) -> float | None:
    """First time F drops to ``max(threshold * F(0), floor)`` and stays there to the end [s].

    ``F(0)`` is the first finite value; non-finite samples are ignored. ``floor`` [m^4] counts
    rounding noise as zero (see :data:`F_ZERO`). Returns None when the last finite value is
    above the level (not reached, or left again).
    """
    if not threshold >= 0:
        raise ValueError(f'threshold must be >= 0, got {threshold}')
    t, f = np.asarray(time, dtype=float), np.asarray(values, dtype=float)
    ok = np.isfinite(f)
    t, f = t[ok], f[ok]
    if not len(f):
        return None
    # The sweep's rule (converge_time) on F with every sample at or below the level set to 0: a
    # sample is "above" exactly when F > max(threshold F(0), floor).
    level = max(threshold * f[0], floor)
    found = converge_time(t, np.where(f > level, f, 0.0), threshold)
    return None if np.isnan(found) else found


# --- sensing graph and classes ----------------------------------------------------------------

def component_counts(adjacency: np.ndarray) -> np.ndarray:
    """``(G,)`` number of weakly connected components of each digraph ``(G, m, m)``."""
    return np.array([weak_components(a)[0] for a in np.asarray(adjacency, dtype=bool)], dtype=np.int64)


def class_segments(time: np.ndarray, classes: np.ndarray, end: float | None = None) -> list[tuple[float, float, str]]:
    """``[(t_from, t_to, label), ...]``: maximal runs of one class over the samples ``(S,)``.

    Sample k's class holds from ``time[k]`` to ``time[k+1]`` (the last one to ``end``, default its own time).
    """
    t, c = np.asarray(time, dtype=float), np.asarray(classes, dtype=np.int64)
    out: list[tuple[float, float, str]] = []
    for k in range(len(c)):
        t_to = float(t[k + 1]) if k + 1 < len(t) else float(t[k] if end is None else max(end, t[k]))
        label = class_label(c[k])
        if out and out[-1][2] == label:
            out[-1] = (out[-1][0], t_to, label)
        else:
            out.append((float(t[k]), t_to, label))
    return out


def class_durations(segments: list[tuple[float, float, str]]) -> dict[str, float]:
    """Total time per class label [s]."""
    out: dict[str, float] = {}
    for t0, t1, label in segments:
        out[label] = out.get(label, 0.0) + (t1 - t0)
    return out


def certificate_outcome(holds: bool, classes: np.ndarray) -> dict:
    """Whether Section 3.1's prediction came true on the recorded classes ``(S,)`` (unknown ones ignored).

    If the certificate held, the run must have stayed ``global`` at every known sample; if it did
    not hold, the condition (sufficient only) predicts nothing and ``came_true`` is None.
    """
    c = np.asarray(classes, dtype=np.int64)
    known = c[c != CLASS_UNKNOWN]
    stayed = bool(known.size) and bool(np.all(known == int(GraphClass.GLOBAL)))
    if not holds:
        return {'holds': False, 'prediction': 'none (the condition is sufficient, not necessary)',
                'stayed_global': stayed, 'came_true': None}
    return {'holds': True, 'prediction': "stays 'global' the whole run", 'stayed_global': stayed,
            'came_true': stayed}


# --- distances and tracking -------------------------------------------------------------------

def min_inter_robot_distance(time: np.ndarray, positions: np.ndarray) -> tuple[float, float, tuple[int, int]] | None:
    """Smallest ``|x_i - x_j|`` over all robot pairs and samples: ``(distance [m], time [s], (i, j) indices)``.

    Samples with a NaN robot are skipped; None if there is none (or fewer than 2 robots).
    """
    x = np.asarray(positions, dtype=float)
    if x.ndim != 3 or x.shape[1] < 2:
        return None
    ok = np.all(np.isfinite(x), axis=(1, 2))
    if not np.any(ok):
        return None
    d = distance_matrix(x[ok])
    m = x.shape[1]
    d[:, np.arange(m), np.arange(m)] = np.inf
    k, i, j = np.unravel_index(int(np.argmin(d)), d.shape)
    i, j = sorted((int(i), int(j)))
    return float(d[k, i, j]), float(np.asarray(time, dtype=float)[ok][k]), (i, j)


def max_tracking_errors(tracking_error: np.ndarray) -> np.ndarray:
    """``(m,)`` max over time of rho_i [m] (NaN where never recorded): Corollary 2.1's bound rho."""
    e = np.asarray(tracking_error, dtype=float)
    out = np.full(e.shape[1], np.nan)
    ok = np.any(np.isfinite(e), axis=0)
    out[ok] = np.nanmax(e[:, ok], axis=0)
    return out


def start_certificate(references_tilde0: np.ndarray, formation: Formation, ranges: np.ndarray,
                      tracking_bound: float = 0.0) -> Certificate:
    """Section 3.1's condition at the initial references ``(m, n)`` [m; leader frame]."""
    return global_keeping_certificate(references_tilde0, formation, ranges, tracking_bound)


# --- everything for one run -------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class RunMetrics:
    """All metrics of one run (series on the arrays' timelines; see :func:`compute_metrics`).

    Attributes:
        threshold: level of ``time_to_threshold`` as a fraction of F_ref(0).
        time: ``(T,)`` the grid [s]. formation_value_reference / formation_value_true: ``(T,)`` F
            recomputed from x~_d and x~ [m^4].
        pairs: ``(P', 2)`` active formation pairs (indices). pair_errors: ``(T, P')`` |x_i - x_j| - a_ij
            on true positions [m]. tracking_error: ``(T, m)`` rho_i [m]. rho_a, s0: ``(T,)``.
        graph_time: ``(G,)`` [s]; component_count, graph_class_recomputed: ``(G,)`` from the sensing digraphs.
        status_time: ``(S,)`` [s]; graph_class: ``(S,)`` recorded (255 unknown);
            formation_value_reference_recorded: ``(S,)`` [m^4]; class_segments: from the recorded classes.
        start_index: first grid sample where F_ref is finite (the start state).
        certificate, certificate_observed_rho: Section 3.1 at the start with rho = ``tracking_bound``
            and with rho = the largest tracking error observed.
        scalars: every number of the run (the JSON summary's body; see :func:`compute_metrics`).
    """

    threshold: float
    time: np.ndarray
    formation_value_reference: np.ndarray
    formation_value_true: np.ndarray
    pairs: np.ndarray
    pair_errors: np.ndarray
    tracking_error: np.ndarray
    rho_a: np.ndarray
    s0: np.ndarray
    graph_time: np.ndarray
    component_count: np.ndarray
    graph_class_recomputed: np.ndarray
    status_time: np.ndarray
    graph_class: np.ndarray
    formation_value_reference_recorded: np.ndarray
    class_segments: tuple[tuple[float, float, str], ...]
    start_index: int | None
    certificate: Certificate | None
    certificate_observed_rho: Certificate | None
    scalars: dict


def _num(x) -> float | None:
    """A JSON-able float (None for NaN/inf/None)."""
    if x is None:
        return None
    x = float(x)
    return x if np.isfinite(x) else None


def end_median(time: np.ndarray, values: np.ndarray, window: float) -> float:
    """Median of the finite ``values`` over the final ``window`` [s] of ``time`` (NaN if none).

    F of an asynchronous graph run has single-tick spikes (a node late by a tick or two); the
    median over the last seconds is the settled value, the last sample may be such a spike.
    """
    t, v = np.asarray(time, dtype=float), np.asarray(values, dtype=float)
    ok = np.isfinite(v)
    if not np.any(ok):
        return float('nan')
    t, v = t[ok], v[ok]
    return float(np.median(v[t >= t[-1] - window]))


def compute_metrics(arrays: RunArrays, threshold: float = 1e-3, tracking_bound: float = 0.0,
                    end_window: float = 2.0) -> RunMetrics:
    """Every metric of the run in ``arrays``.

    Args:
        threshold: ``time_to_threshold`` level, fraction of F_ref(0) (> 0).
        tracking_bound: rho [m] of the Section 3.1 certificate (0: Theorem 2.1's perfect tracking).
        end_window: the final window [s] of the ``*_end_median`` values (> 0).
    """
    if not threshold > 0:
        raise ValueError(f'threshold must be > 0, got {threshold}')
    if not end_window > 0:
        raise ValueError(f'end_window must be > 0, got {end_window}')
    sc = arrays.scenario
    form, ids = sc.formation, [int(i) for i in sc.ids]
    t = arrays.time
    f_ref = formation_value_series(arrays.references_tilde, form)
    f_true = formation_value_series(arrays.positions_tilde, form)
    finite = np.flatnonzero(np.isfinite(f_ref))
    start = int(finite[0]) if finite.size else None
    end = int(finite[-1]) if finite.size else None
    f0 = float(f_ref[start]) if start is not None else float('nan')

    pairs, pair_err = pair_distance_errors(arrays.positions, form)
    ref_pairs_err = pair_distance_errors(arrays.references, form)[1]
    after = t >= 0
    rho_max = max_tracking_errors(arrays.tracking_error[after])
    min_d = min_inter_robot_distance(t[after], arrays.positions[after])

    # Recorded vs recomputed F at the monitor's own instants.
    known = arrays.graph_class != CLASS_UNKNOWN
    f_ref_at_status = formation_value_series(arrays.status_references_tilde, form)
    f_true_at_status = formation_value_series(arrays.status_positions_tilde, form)
    scale = f0 if np.isfinite(f0) and f0 > 0 else 1.0
    agree_ref = recorded_agreement(np.where(known, arrays.formation_value_reference_recorded, np.nan),
                                   f_ref_at_status, scale)
    agree_true = recorded_agreement(np.where(known, arrays.formation_value_true_recorded, np.nan),
                                    f_true_at_status, scale)

    # Classes and components, over the run: from t = 0 to the last robot status (the graph's
    # nodes keep publishing while the robots are being stopped; those samples are not the run).
    t_end = float(t[-1]) if len(t) else 0.0
    # (to 1 ns: the grid's t_end = N dt and a graph's stamp time N / hz differ in the last bit)
    use_graph = arrays.graph_complete & (arrays.graph_time >= 0) & (arrays.graph_time <= t_end + 1e-9)
    counts = component_counts(arrays.adjacency)
    recomputed = classify_all(arrays.adjacency, form)
    # Statuses from the one held at t = 0 (its time clipped to 0) to the end.
    first = max(int(hold_indices(arrays.status_time, [0.0])[0]), 0)
    last = int(hold_indices(arrays.status_time, [t_end])[0]) + 1
    classes_run = arrays.graph_class[first:last]
    segments = class_segments(np.maximum(arrays.status_time[first:last], 0.0), classes_run, end=t_end)
    known_run = classes_run[classes_run != CLASS_UNKNOWN]
    monitor_final = class_label(known_run[-1]) if known_run.size else None
    # The class of the run's last tick: the sensing digraph held at t_end, classified as the monitor
    # does (the monitor's own last sample may be up to one monitor period earlier).
    final_class = class_label(recomputed[use_graph][-1]) if np.any(use_graph) else monitor_final

    cert = cert_obs = None
    outcome = None
    if start is not None:
        ref0 = arrays.references_tilde[start]
        cert = start_certificate(ref0, form, sc.sensing_ranges, tracking_bound)
        rho_obs = float(np.nanmax(rho_max)) if np.any(np.isfinite(rho_max)) else 0.0
        cert_obs = start_certificate(ref0, form, sc.sensing_ranges, rho_obs)
        outcome = certificate_outcome(cert.holds, classes_run)

    ttt = time_to_threshold(t, f_ref, threshold, F_ZERO)
    ttt_true = time_to_threshold(t, f_true, threshold, F_ZERO)
    f_end = float(f_ref[end]) if end is not None else float('nan')
    ft_finite = np.flatnonzero(np.isfinite(f_true))
    ft0 = float(f_true[ft_finite[0]]) if ft_finite.size else float('nan')
    ft_end = float(f_true[ft_finite[-1]]) if ft_finite.size else float('nan')
    s0_ok = np.flatnonzero(np.isfinite(arrays.s0))
    f_ref_med, f_true_med = end_median(t, f_ref, end_window), end_median(t, f_true, end_window)
    scalars = {
        'scenario': sc.name,
        'robots': sc.size,
        'robot_ids': ids,
        'dimension': sc.dimension,
        'duration_s': _num(t[-1]) if len(t) else None,
        'grid_step_s': arrays.dt,
        'threshold': threshold,
        'formation_value_reference_start': _num(f0),
        'formation_value_reference_end': _num(f_end),
        'formation_value_reference_ratio': _num(f_end / f0) if np.isfinite(f0) and f0 > 0 else None,
        'formation_value_true_start': _num(ft0),
        'formation_value_true_end': _num(ft_end),
        'formation_value_true_ratio': _num(ft_end / ft0) if np.isfinite(ft0) and ft0 > 0 else None,
        'end_window_s': end_window,
        'formation_value_reference_end_median': _num(f_ref_med),
        'formation_value_reference_ratio_median': _num(f_ref_med / f0) if np.isfinite(f0) and f0 > 0 else None,
        'formation_value_true_end_median': _num(f_true_med),
        'formation_value_true_ratio_median': _num(f_true_med / ft0) if np.isfinite(ft0) and ft0 > 0 else None,
        'start_time_s': _num(t[start]) if start is not None else None,
        'time_to_threshold_s': _num(ttt),
        'time_to_threshold_true_s': _num(ttt_true),
        'converged': ttt is not None,
        'recorded_formation_value_reference_agreement': agree_ref,
        'recorded_formation_value_true_agreement': agree_true,
        'final_formation_error_m': _num(final_formation_error(pair_err)),
        'final_formation_error_references_m': _num(final_formation_error(ref_pairs_err)),
        'final_pair_errors_m': {f'{ids[i]}-{ids[j]}': _num(e) for (i, j), e in zip(pairs, pair_err[end])}
        if end is not None else {},
        'final_pair_distances_m': {f'{ids[i]}-{ids[j]}': _num(e + a) for (i, j), e, a in
                                   zip(pairs, pair_err[end], form.distances[form.weights > 0])}
        if end is not None else {},
        'max_tracking_error_m': {str(ids[k]): _num(v) for k, v in enumerate(rho_max)},
        'holding_time_s': {str(ids[k]): round(float(np.sum(arrays.robot_state[after, k] == STATE_HOLDING)) * arrays.dt, 3)
                           for k in range(sc.size)},
        'max_tracking_error_all_m': _num(np.nanmax(rho_max)) if np.any(np.isfinite(rho_max)) else None,
        'rho_a_max_m': _num(np.nanmax(arrays.rho_a[after])) if np.any(np.isfinite(arrays.rho_a[after])) else None,
        'rho_a_end_m': _num(arrays.rho_a[s0_ok[-1]]) if s0_ok.size else None,
        's0_start': _num(arrays.s0[s0_ok[0]]) if s0_ok.size else None,
        's0_end': _num(arrays.s0[s0_ok[-1]]) if s0_ok.size else None,
        's0_travelled': _num(arrays.s0[s0_ok[-1]] - arrays.s0[s0_ok[0]]) if s0_ok.size else None,
        'min_inter_robot_distance_m': None if min_d is None else min_d[0],
        'min_inter_robot_distance_time_s': None if min_d is None else min_d[1],
        'min_inter_robot_distance_pair': None if min_d is None else [ids[min_d[2][0]], ids[min_d[2][1]]],
        'safety_radius_m': None if sc.safety is None else sc.safety.radius,
        'safety_held_time_s': None if sc.safety is None else {
            str(ids[k]): round(float(np.sum(arrays.safety_active[after, k])) * arrays.dt, 3) for k in range(sc.size)},
        'safety_infeasible_ticks': None if sc.safety is None else {
            str(ids[k]): int(arrays.safety_infeasible[:, k].max(initial=0)) for k in range(sc.size)},
        'final_graph_class': final_class,
        'final_graph_class_monitor': monitor_final,
        'graph_classes_seen': sorted({class_label(c) for c in known_run}),
        'class_timeline': [[round(a, 3), round(b, 3), label] for a, b, label in segments],
        'class_durations_s': {k: round(v, 3) for k, v in class_durations(segments).items()},
        'weak_component_count_final': int(counts[use_graph][-1]) if np.any(use_graph) else None,
        'weak_component_count_max': int(counts[use_graph].max()) if np.any(use_graph) else None,
        'certificate': None if cert is None else {
            'tracking_bound_m': tracking_bound,
            'holds': cert.holds,
            'initial_formation_value': _num(cert.initial_value),
            'min_margin_m': _num(np.min(cert.margin)) if len(cert.margin) else None,
            # The largest common rho_i bound for which the condition still holds at the start: with
            # every rho_i below it (Corollary 2.1's bounded errors) every formation pair stays sensed.
            'tolerated_tracking_error_m': (_num(max(0.0, tracking_bound + float(np.min(cert.margin)) / 2.0))
                                           if len(cert.margin) else None),
            'pairs': [[ids[i], ids[j]] for i, j in cert.pairs],
            'bound_m': [_num(v) for v in cert.bound],
            'margin_m': [_num(v) for v in cert.margin],
            **(outcome or {}),
        },
        'certificate_observed_rho': None if cert_obs is None else {
            'tracking_bound_m': _num(np.nanmax(rho_max)) if np.any(np.isfinite(rho_max)) else 0.0,
            'holds': cert_obs.holds,
            'min_margin_m': _num(np.min(cert_obs.margin)) if len(cert_obs.margin) else None,
        },
        'completeness': arrays.completeness.to_dict(),
    }
    return RunMetrics(
        threshold=threshold, time=t, formation_value_reference=f_ref, formation_value_true=f_true,
        pairs=pairs, pair_errors=pair_err, tracking_error=arrays.tracking_error, rho_a=arrays.rho_a,
        s0=arrays.s0, graph_time=arrays.graph_time, component_count=counts, graph_class_recomputed=recomputed,
        status_time=arrays.status_time, graph_class=arrays.graph_class,
        formation_value_reference_recorded=arrays.formation_value_reference_recorded,
        class_segments=tuple(segments), start_index=start, certificate=cert, certificate_observed_rho=cert_obs,
        scalars=scalars)


def ideal_sensor_comparison(arrays: RunArrays, metrics: RunMetrics) -> dict | None:
    """How far the run's outcome is from the same scenario with the paper's ideal sensor.

    ``None`` when the scenario's sensing is already ideal, or its robots are bodies in a physics world
    (that batch needs the world's engine: ``./formation batch``). Otherwise the batch simulator runs the
    scenario for the run's duration with ``ideal_sensor=True`` and the result compares: the final
    class, F_ref(end) / F_ref(0) of both, and the largest difference of final pair distances [m]
    (recorded run minus ideal-sensor run).
    """
    scenario = arrays.scenario
    if scenario.sensing.model.ideal or scenario.world is not None:
        return None
    duration = float(arrays.time[-1] - arrays.time[0])
    ideal = simulate(scenario, duration=duration, ideal_sensor=True)
    f_ideal = ideal.formation_value_reference
    recorded_final = arrays.positions[-1][:, :scenario.dimension]
    diff = pair_distances(recorded_final, scenario.formation) - pair_distances(ideal.positions[-1], scenario.formation)
    s = metrics.scalars
    return {
        'ideal_final_graph_class': ideal.final_class.label,
        'final_graph_class': s['final_graph_class'],
        'ideal_formation_value_reference_ratio': float(f_ideal[-1] / f_ideal[0]) if f_ideal[0] > 0 else None,
        'formation_value_reference_ratio': s['formation_value_reference_ratio'],
        'max_final_pair_distance_difference_m': float(np.max(np.abs(diff))) if diff.size else 0.0,
    }
