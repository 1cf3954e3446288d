"""Checks of states and of configuration: one named error for each way a value can be wrong.

States. A NaN or an infinity in a position, a reference, s0 or F never recovers: every later
tick that reads it is NaN too, and the run goes on reporting nonsense. The batch simulator and
the nodes check what they are about to use or publish with :func:`require_finite`, which raises
:class:`NonFiniteState` naming the quantity, so the failure is reported where it starts.

Configuration. Scenario files, sweep specs and the nodes' parameters are checked by one
:class:`Checker`, whose every error is a :class:`FieldError` naming the source, the field path,
the rule and the value (``config.yaml: robots[2].sensing_range: must be a finite number > 0,
got -1``); :func:`read_yaml` reads their files. The bounds on what is physically meaningful
(``MAX_*``, ``MIN_*``) are here too.

Pure (numpy and yaml only, no ROS); inputs are not mutated.
"""

from __future__ import annotations

import math
import os
import reprlib
from typing import Any

import numpy as np
import yaml

__all__ = ['Checker', 'FieldError', 'NonFiniteState', 'read_yaml', 'require_finite', 'show']


class NonFiniteState(ValueError):
    """A state quantity is NaN, infinite or not numeric; the message names it.

    Attributes:
        name: the quantity as the caller named it (e.g. ``'positions'``, ``'robot 3 reference'``).
        index: the index of the first offending element (``()`` for a scalar), or None when the
            value is not numeric at all.
        value: the first offending element (or the value itself when it is not numeric).
    """

    def __init__(self, name: str, message: str, index: tuple[int, ...] | None = None, value: Any = None) -> None:
        super().__init__(message)
        self.name = name
        self.index = index
        self.value = value


def require_finite(name: str, value: Any) -> np.ndarray:
    """``value`` as a float64 array if every element is a finite number; else :class:`NonFiniteState`.

    Args:
        name: what ``value`` is, for the message (``'positions'``, ``'s0'``, ``'robot 2 reference'``).
        value: a number or an array-like of numbers of any shape (bools and ints are accepted).

    Returns:
        ``np.asarray(value, dtype=float)``: the same shape (0-d for a scalar); no copy if ``value``
        already is a float64 array.

    Raises:
        NonFiniteState: naming ``name``, how many elements are not finite, the first one's index
            and value; or that ``value`` is not numeric (a string, None, a ragged list, complex).
    """
    try:
        if value is None:
            raise TypeError('None is not a number')
        if np.iscomplexobj(value):
            raise TypeError('complex values')
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:
        shown = repr(value)
        shown = shown if len(shown) <= 80 else shown[:77] + '...'
        raise NonFiniteState(name, f'{name} must be numeric, got {shown} ({exc})', None, value) from None
    bad = ~np.isfinite(array)
    if not bad.any():
        return array
    if array.ndim == 0:
        got = float(array)
        raise NonFiniteState(name, f'{name} must be finite, got {got!r}', (), got)
    first = tuple(int(k) for k in np.unravel_index(int(np.argmax(bad)), array.shape))
    got = float(array[first])
    raise NonFiniteState(name, f'{name} must be finite: {int(bad.sum())} of {array.size} values are NaN or '
                         f'infinite, the first at index {list(first)}: {got!r}', first, got)


# --------------------------------------------------------------------------------------------
# Checking configuration files (scenarios, sweep specs) and configuration values (the nodes'
# parameters). Every check raises a FieldError('<source>: <field path>: <rule>, got <value>');
# field paths read like ``robots[2].sensing_range`` or ``formation.pairs[1].between``.
# --------------------------------------------------------------------------------------------

# Bounds on what is physically meaningful (config/README.md, "Bounds"). Beyond them a scenario
# is refused naming the field: a position of 1e308 m loads as a finite number and overflows to
# NaN within a tick, a rate of 1 MHz or a noise std far beyond the sensing range makes two
# simulated seconds take minutes. Inside them every quantity of a run stays many orders of
# magnitude below float64's range (F of eq. 1 grows as w |x|^4).
MAX_COORDINATE_M = 1e6          # |each coordinate| of a position, target or path point [m]
MAX_LENGTH_M = 1e6              # ranges, distances, sides, radii, amplitudes, periods, spacings [m]
MIN_LENGTH_M = 1e-3             # the smallest sensing range, pair distance, side, radius, period, ... [m]
MAX_PATH_PARAMETER = 1e6        # |leader.s0_initial| [path parameter]
MIN_PATH_SPEED = 1e-3           # |p0'| of a straight line (|direction|) [m per unit of s]
MAX_SPEED_MPS = 1e3             # leader.c0, max_speed [m/s]
MAX_ACCEL_MPS2 = 1e4            # max_accel [m/s^2]
MAX_TURN_RATE_RADPS = 1e3       # max_turn_rate [rad/s]
MAX_HEADING_RAD = 4.0 * math.pi  # |initial_heading| [rad]: two turns either way
MAX_GAIN = 1e6                  # weights, c, alpha, alpha0, potential gains [their units]
MIN_TAPER, MAX_TAPER = 0.01, 0.99   # the social potential's cut-off taper [1]
MIN_RATE_HZ, MAX_RATE_HZ = 0.01, 1000.0  # every rate [Hz]
MAX_DURATION_S = 86400.0        # duration [s]: one day
MAX_STALE_TIMEOUT_S = 3600.0    # stale_timeout [s]
MAX_LATENCY_S = 10.0            # sensing.latency [s]
MAX_NOISE_PER_M = 1.0           # sensing.noise_std_per_m [m/m]; noise_std is bounded by the largest range
MAX_ROBOTS = 100_000            # robots in one scenario (the batch engine runs 10^4; graphs are bounded by the runner)
MAX_ROBOT_ID = 2**32 - 1        # robot ids travel as uint32 in formation_msgs
MAX_SEED = 2**63 - 1            # sensing.seed is an int64 node parameter
MAX_NAME_LENGTH = 100           # name [characters]: it names run folders


class FieldError(ValueError):
    """An invalid field of a configuration; the message names the source, the field path, the
    rule and the value: ``'<source>: <path>: <rule>, got <value>'`` (no ``<source>: `` when the
    value has none, no ``, got ...`` when the rule says it all).

    Attributes (set by :meth:`Checker.fail`; None for an error made from a message alone):
        source: the file or the name the value came from.
        path: the field path (``robots[2].sensing_range``).
        rule: what the value must be (``must be a finite number > 0``).
        value: the offending value. shown: whether the message shows it.
    """

    source: str | None = None
    path: str | None = None
    rule: str | None = None
    value: Any = None
    shown: bool = False


def show(value: Any) -> str:
    """``repr(value)``, shortened: a message stays one readable line whatever a file holds
    (a 10,000-deep nested list would make ``repr`` itself fail)."""
    try:
        return _SHOW.repr(value)
    except (RecursionError, ValueError):   # ValueError: an int too long to convert to str
        return f'<{type(value).__name__}>'


_SHOW = reprlib.Repr()
_SHOW.maxlevel, _SHOW.maxlist, _SHOW.maxtuple, _SHOW.maxdict = 3, 8, 8, 8
_SHOW.maxstring, _SHOW.maxother, _SHOW.maxlong = 80, 80, 40


def join_path(path: str, key: str) -> str:
    """``path.key`` (``key`` alone at the top level)."""
    return f'{path}.{key}' if path else key


class Checker:
    """The one checker of configuration files and values: each method returns the checked value
    or raises ``error`` (a :class:`FieldError` subclass) naming ``source``, the field path, the
    rule and the value.

    Args:
        source: what the value came from (a file name), the first part of every message; None: none.
        error: the exception class raised (``ScenarioError``, ``SweepSpecError``, ...).
    """

    def __init__(self, source: str | None = None, error: type[FieldError] = FieldError) -> None:
        self.source = source
        self.error = error

    def fail(self, path: str, rule: str, value: Any = None, *, show_value: bool = True) -> FieldError:
        """The error (to raise) for the field at ``path`` breaking ``rule`` with ``value``."""
        got = f', got {show(value)}' if show_value else ''
        where = path if self.source is None else f'{self.source}: {path}'
        exc = self.error(f'{where}: {rule}{got}')
        exc.source, exc.path, exc.rule, exc.value, exc.shown = self.source, path, rule, value, show_value
        return exc

    def within(self, path: str, exc: FieldError) -> FieldError:
        """``exc`` of a value checked on its own (no source, its field's name as path), as an error
        of the field at ``path`` + its path."""
        return self.fail(join_path(path, exc.path), exc.rule, exc.value, show_value=exc.shown)

    def bounded(self, v: float, raw: Any, path: str, low: float | None = None, high: float | None = None,
                unit: str = '', *, magnitude: bool = False) -> float:
        """``v`` if ``low <= v <= high`` (``|v| <= high`` with ``magnitude``), else an error
        naming the bound (see "Bounds" in config/README.md) and showing ``raw``."""
        u = f' {unit}' if unit else ''
        if magnitude and high is not None and abs(v) > high:
            raise self.fail(path, f'|value| must be <= {high:g}{u} (bound on what is physically meaningful)', raw)
        if not magnitude and high is not None and v > high:
            raise self.fail(path, f'must be <= {high:g}{u} (bound on what is physically meaningful)', raw)
        if low is not None and v < low:
            raise self.fail(path, f'must be >= {low:g}{u} (bound on what is physically meaningful)', raw)
        return v

    def length(self, value: Any, path: str) -> float:
        """A length > 0 in [MIN_LENGTH_M, MAX_LENGTH_M] [m]."""
        return self.bounded(self.positive(value, path), value, path, MIN_LENGTH_M, MAX_LENGTH_M, 'm')

    def gain(self, value: Any, path: str, unit: str = '', *, zero: bool = False) -> float:
        """A gain or weight, > 0 (>= 0 with ``zero``) and <= MAX_GAIN."""
        v = self.non_negative(value, path) if zero else self.positive(value, path)
        return self.bounded(v, value, path, None, MAX_GAIN, unit)

    def limit(self, value: Any, path: str, high: float, unit: str) -> float:
        """A limit (a speed, an acceleration, a turn rate) > 0 and <= ``high`` [``unit``]."""
        return self.bounded(self.positive(value, path), value, path, None, high, unit)

    def mapping(self, value: Any, path: str, required: tuple[str, ...], optional: tuple[str, ...] = ()) -> dict:
        """``value`` as a dict with every ``required`` key and no key outside required + optional."""
        if not isinstance(value, dict):
            raise self.fail(path or '<top level>', 'must be a mapping', value)
        unknown = [k for k in value if k not in required and k not in optional]
        if unknown:
            allowed = ', '.join(required + optional)
            if len(unknown) == 1:
                raise self.fail(join_path(path, str(unknown[0])), f'unknown key (allowed here: {allowed})',
                                show_value=False)
            raise self.fail(path or '<top level>', f'unknown keys {", ".join(map(repr, unknown))} '
                            f'(allowed here: {allowed})', show_value=False)
        for key in required:
            if key not in value:
                raise self.fail(join_path(path, key), 'required field missing', show_value=False)
        return value

    def sections(self, value: Any, path: str, what: str) -> dict:
        """``value`` if it is a non-empty mapping ``{name: what}``."""
        if not isinstance(value, dict) or not value:
            raise self.fail(path, f'must be a non-empty mapping {{name: {what}}}', value)
        return value

    def choice(self, value: Any, path: str, choices: tuple) -> Any:
        """``value`` if it is one of ``choices``."""
        if value not in choices:
            raise self.fail(path, f'must be one of {", ".join(map(str, choices))}', value)
        return value

    def number(self, value: Any, path: str) -> float:
        """A finite real number (int or float, not bool) as float."""
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self.fail(path, 'must be a finite number', value)
        return float(value)

    def positive(self, value: Any, path: str) -> float:
        """A finite number > 0 as float."""
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
            raise self.fail(path, 'must be a finite number > 0', value)
        return float(value)

    def non_negative(self, value: Any, path: str) -> float:
        """A finite number >= 0 as float."""
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value >= 0):
            raise self.fail(path, 'must be a finite number >= 0', value)
        return float(value)

    def probability(self, value: Any, path: str) -> float:
        """A number in [0, 1] as float."""
        v = self.number(value, path)
        if not 0.0 <= v <= 1.0:
            raise self.fail(path, 'must be a probability in [0, 1]', value)
        return v

    def integer(self, value: Any, path: str, low: int = 0) -> int:
        """An int (not bool) >= ``low``."""
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise self.fail(path, f'must be an integer >= {low}', value)
        return int(value)

    def numbers(self, value: Any, path: str, check, count: int | None = None) -> tuple[float, ...]:
        """A non-empty list (of ``count`` entries if given), each entry passing ``check(entry, path)``
        (:meth:`number`, :meth:`positive`, :meth:`non_negative`)."""
        if not isinstance(value, list) or not value or (count is not None and len(value) != count):
            what = 'a non-empty list of numbers' if count is None else f'a list of {count} numbers'
            raise self.fail(path, f'must be {what}', value)
        return tuple(check(v, f'{path}[{k}]') for k, v in enumerate(value))

    def vector(self, value: Any, path: str, dimension: int, limit: float = MAX_COORDINATE_M) -> np.ndarray:
        """A read-only ``(dimension,)`` float vector of finite numbers, each ``|x| <= limit`` [m]."""
        if not isinstance(value, (list, tuple)) or len(value) != dimension:
            raise self.fail(path, f'must be a list of {dimension} numbers (dimension is {dimension})', value)
        v = np.array([self.bounded(self.number(x, f'{path}[{k}]'), x, f'{path}[{k}]', high=limit, unit='m',
                                   magnitude=True) for k, x in enumerate(value)], dtype=float)
        v.setflags(write=False)
        return v

    def robot_id(self, value: Any, path: str, known: dict[int, int] | None = None) -> int:
        """A robot id (int >= 0, not bool); with ``known`` (id -> index) it must be one of them."""
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise self.fail(path, 'must be an integer robot id >= 0', value)
        if value > MAX_ROBOT_ID:
            raise self.fail(path, f'must be <= {MAX_ROBOT_ID} (robot ids travel as uint32 in formation_msgs)', value)
        if known is not None and value not in known:
            raise self.fail(path, f'names unknown robot id {value} (ids: {sorted(known)})', show_value=False)
        return int(value)


class _UniqueKeyLoader(getattr(yaml, 'CSafeLoader', yaml.SafeLoader)):   # libyaml when present: 8x faster
    """``yaml.SafeLoader`` that rejects a mapping key given twice (plain YAML keeps the last one)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                duplicate = key in seen
            except TypeError:  # unhashable key: construct_mapping reports it
                break
            if duplicate:
                raise yaml.constructor.ConstructorError(
                    'while constructing a mapping', node.start_mark, f'found duplicate key {key!r}',
                    key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


def read_yaml(path: str | os.PathLike, what: str, error: type[FieldError] = FieldError) -> Any:
    """The YAML document of the file at ``path`` (safe types only; a key given twice is refused).

    Raises:
        error: naming the file: it cannot be read (``what`` says what it should have been: ``the
            scenario file``), is not UTF-8, not YAML, or nested too deeply to parse.
    """
    source = os.fspath(path)
    try:
        with open(source, encoding='utf-8') as stream:
            return yaml.load(stream, Loader=_UniqueKeyLoader)  # noqa: S506 (a SafeLoader subclass)
    except OSError as exc:
        raise error(f'{source}: cannot read {what}: {exc.strerror or exc}') from exc
    except UnicodeDecodeError as exc:
        raise error(f'{source}: not a text file (not UTF-8 at byte {exc.start})') from exc
    except yaml.YAMLError as exc:
        raise error(f'{source}: not valid YAML: {" ".join(str(exc).split())}') from exc
    except RecursionError as exc:
        raise error(f'{source}: YAML nested too deeply to parse') from exc
