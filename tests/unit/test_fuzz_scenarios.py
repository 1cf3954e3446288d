"""Fuzzed scenarios: the loader names every bad field, and what it accepts runs.

Hypothesis mutates each shipped scenario (config/*.yaml, not the sweep specs): wrong types,
missing and unknown keys, NaN, infinities, huge, tiny and negative numbers, empty containers,
duplicated list entries (duplicate ids and pairs), unicode, deep nesting; some examples go
through a YAML file, some of those with the file's text cut short, spliced or replaced by bytes.
Every example must either raise ScenarioError whose message names a field (or, for a broken
file, the file's problem), or load and then run 2 s of the batch simulator, in bounded time and
without a warning (numpy's overflow warnings are errors), to a finite state. Anything else fails:
another exception, a NaN or infinity, a hang.

Deterministic: ``derandomize=True`` and no example database, so every run tries the same
examples (``EXAMPLES_PER_SCENARIO`` per shipped file).
"""

from __future__ import annotations

import collections
import contextlib
import copy
import datetime
import math
import pathlib
import signal
import threading
import time
import warnings

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from formation_core.scenario import ScenarioError, load_scenario, scenario_from_dict
from formation_core.simulate import simulate
from formation_core.validation import NonFiniteState, require_finite

CONFIG = pathlib.Path(__file__).resolve().parents[2] / 'config'
SHIPPED = sorted(p for p in CONFIG.glob('*.yaml') if not p.name.startswith('sweep_'))

EXAMPLES_PER_SCENARIO = 250      # structural mutations, x 12 shipped scenarios = 3,000 examples
NUMBER_EXAMPLES_PER_SCENARIO = 150  # numbers only, x 12 = 1,800 more
SIM_DURATION_S = 2.0             # simulated per loaded example
SIM_TIME_LIMIT_S = 10.0          # wall time allowed for those 2 s (a typical example takes < 0.1 s)
HANG_LIMIT_S = 30.0              # an example still running after this is interrupted and fails as a hang

TOP_LEVEL_FIELDS = ('name', 'dimension', 'duration', 'stale_timeout', 'robots', 'formation', 'leader', 'reference',
                    'robot_model', 'rates', 'law', 'sensing', 'safety', 'world')
#: What a broken *file* (not a bad field) is reported as: load_scenario's file-level errors.
FILE_PROBLEMS = ('cannot read the scenario file', 'not a text file', 'not valid YAML', 'nested too deeply')
#: The simulation result's state arrays, each of which must be finite.
STATE = ('time', 'positions', 'references', 'leader', 's0', 'tracking_error', 'headings',
         'formation_value_reference', 'formation_value_true')

NASTY = (math.nan, math.inf, -math.inf, 1e308, -1e308, 1.7976931348623157e308, 5e-324, -5e-324, 1e-300, 0.0, -0.0,
         2**70, -2**70, 2**64, 2**63, 2**53 + 1, 2**32, -1, 0, 1, 3, 1000, 10**6, 10**7, 1e6, 1.000001e6, -1e6, 1e-3,
         9.99e-4, 1e-9, True, False, None, '', '1.0', 'nan', 'ünïcødé 🤖', '\x00', '\u202e', 'a' * 300, [], {},
         [1.0], [1.0, 2.0], [1.0, 2.0, 3.0], [math.nan, 0.0], [1e308, 0.0], [[1.0, 2.0]], {'a': 1}, {'type': 'x'})

values = st.one_of(
    st.sampled_from(NASTY),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-2e6, max_value=2e6),
    st.integers(min_value=-2**80, max_value=2**80),
    st.text(max_size=12),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=4),
    st.dictionaries(st.text(max_size=4), st.integers(), max_size=3),
)
keys = st.one_of(st.text(max_size=8), st.integers(min_value=-5, max_value=10), st.none(), st.booleans())
FACTORS = (-1, 0, -1e-3, 1e-9, 1e-300, 0.5, 2, 1e3, 1e6, 1e9, 1e300, 2**70)
#: Values at and just inside the loader's bounds (config/README.md, "Bounds"): valid, but extreme.
EDGES = (1e6, -1e6, 999999.0, 1e-3, 0.001001, 1000.0, 999.0, 0.01, 86400.0, 3600.0, 10.0, 4 * math.pi, 1e4, 0.99,
         0.5, 2**32 - 1, 2**63 - 1)
OPS = ('replace', 'delete', 'scale', 'shift', 'duplicate', 'empty', 'unknown_key', 'nest', 'stringify',
       'tweak', 'tweak', 'tweak', 'edge', 'edge')


def _slots(tree, path=()):
    """Every (container, key, path) of ``tree`` below the root (at most 2,000; nesting is cut at 12 levels)."""
    stack = [(tree, path)]
    out = []
    while stack and len(out) < 2000:
        node, p = stack.pop()
        if len(p) > 12:
            continue
        items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
        for k, v in items:
            out.append((node, k, p + (k,)))
            if isinstance(v, (dict, list)):
                stack.append((v, p + (k,)))
    return sorted(out, key=lambda s: (len(s[2]), repr(s[2])))


def _depth(tree) -> int:
    """Nesting depth of lists and dicts in ``tree`` (iterative: no recursion limit)."""
    deepest, stack = 0, [(tree, 0)]
    while stack:
        node, d = stack.pop()
        deepest = max(deepest, d)
        if isinstance(node, dict):
            stack.extend((v, d + 1) for v in node.values())
        elif isinstance(node, list):
            stack.extend((v, d + 1) for v in node)
    return deepest


def _nest(value, kinds):
    for kind in kinds:
        value = [value] if kind == 'list' else {'k': value}
    return value


#: Deeper values than this are not copied or printed by a mutation: ``copy.deepcopy`` and ``str`` of
#: a value nested thousands deep raise RecursionError or not depending on the caller's stack depth,
#: which differs between Hypothesis's first run of an example and its replay (FlakyStrategyDefinition).
SHALLOW = 100


def mutate(draw, tree) -> list[str]:
    """Apply 1-4 mutations to ``tree`` in place; return what was done (for failure reports)."""
    done = []
    for _ in range(draw(st.integers(min_value=1, max_value=4))):
        slots = _slots(tree)
        if not slots:
            break
        parent, key, path = draw(st.sampled_from(slots))
        current = parent[key]
        op = draw(st.sampled_from(OPS))
        if op == 'delete':
            del parent[key]
        elif op == 'scale' and isinstance(current, (int, float)) and not isinstance(current, bool):
            parent[key] = current * draw(st.sampled_from(FACTORS) | st.floats(allow_nan=True, allow_infinity=True))
        elif op == 'shift' and isinstance(current, (int, float)) and not isinstance(current, bool):
            parent[key] = current + draw(st.floats(min_value=-1.5e6, max_value=1.5e6))
        elif op == 'tweak' and isinstance(current, (int, float)) and not isinstance(current, bool):
            parent[key] = current * draw(st.floats(min_value=0.1, max_value=10.0))   # plausible: often still valid
        elif op == 'edge' and isinstance(current, (int, float)) and not isinstance(current, bool):
            parent[key] = draw(st.sampled_from(EDGES))
        elif op == 'duplicate' and isinstance(parent, list) and _depth(current) <= SHALLOW:
            parent.append(copy.deepcopy(current))          # duplicate ids, pairs, waypoints, terms
        elif op == 'empty' and isinstance(current, (list, dict, str)):
            parent[key] = type(current)()
        elif op == 'unknown_key' and isinstance(current, dict):
            current[draw(keys)] = copy.deepcopy(draw(values))    # never NASTY's own list or dict
        elif op == 'nest':
            depth = draw(st.sampled_from((1, 2, 10, 100, 1500, 3000)))
            parent[key] = _nest(current, [draw(st.sampled_from(('list', 'dict')))] * depth)
        elif op == 'stringify' and _depth(current) <= SHALLOW:
            parent[key] = str(current)[:200]
        else:                                               # replace (also the fallback of a misfit op)
            op = 'replace'
            parent[key] = copy.deepcopy(draw(values))
        done.append(f'{op} {"".join(f"[{k!r}]" for k in path)}')
    return done


SNIPPETS = ('[' * 3000 + ']' * 3000, '{' * 3000 + '}' * 3000, '&a [*a, *a]', '!!python/object/apply:os.system [ls]',
            '\x00\x01\x02', '\t\tname: x', '\ufeffname: 2', 'name: triangle', 'robots: [', '? [a, b]\n: 1',
            'a: &x [1, 2]\nb: [*x, *x, *x, *x, *x, *x, *x, *x]', "'unterminated", '- - - -', ': :', '%YAML 9.9')


def mutate_text(draw, text: str) -> tuple[bytes, str]:
    """A YAML text broken at the text level: cut short, spliced, overwritten with bytes or replaced."""
    data = text.encode('utf-8')
    how = draw(st.sampled_from(('truncate', 'splice', 'bytes', 'garbage')))
    if how == 'truncate':
        return data[:draw(st.integers(min_value=0, max_value=len(data)))], how
    if how == 'splice':
        lines = text.splitlines()
        at = draw(st.integers(min_value=0, max_value=len(lines)))
        lines.insert(at, draw(st.sampled_from(SNIPPETS) | st.text(max_size=20)))
        return '\n'.join(lines).encode('utf-8', 'surrogatepass'), how
    if how == 'bytes':
        at = draw(st.integers(min_value=0, max_value=len(data)))
        return data[:at] + draw(st.binary(min_size=1, max_size=16)) + data[at + 16:], how
    return draw(st.binary(max_size=200)), how


class Hang(Exception):
    """An example ran past HANG_LIMIT_S."""


@contextlib.contextmanager
def hang_guard(seconds: float):
    """Interrupt the block with :class:`Hang` after ``seconds`` (main thread only; elsewhere no guard)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_alarm(signum, frame):
        raise Hang(f'still running after {seconds} s')

    previous = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def assert_names_a_field(message: str, source: str, data, file_level: bool) -> None:
    """The ScenarioError message is ``<source>: <field path>: <rule>`` on one line (or a file problem)."""
    assert '\n' not in message, message
    assert message.startswith(f'{source}: '), message
    rest = message[len(source) + 2:]
    if file_level and rest.startswith(FILE_PROBLEMS):
        return
    heads = set(TOP_LEVEL_FIELDS) | {'<top level>'}
    if isinstance(data, dict):
        heads |= {str(k) for k in data}           # an unknown top-level key is named as itself
    assert any(rest.startswith(h + sep) for h in heads for sep in (': ', '.', '[')), message


def check_runs(scenario) -> None:
    """2 s of the batch simulator: bounded time, no warning, a finite state of the expected length."""
    t0 = time.perf_counter()
    plant = None
    if scenario.world is not None:                   # the bodies in their world
        from physics_world.plant import WorldPlant
        plant = WorldPlant(scenario)
    result = simulate(scenario, duration=SIM_DURATION_S, world_plant=plant)
    elapsed = time.perf_counter() - t0
    assert elapsed < SIM_TIME_LIMIT_S, f'2 s of simulation took {elapsed:.1f} s'
    steps = int(round(SIM_DURATION_S * scenario.rates.control_hz))
    assert result.time.shape == (steps + 1,)
    for name in STATE:
        try:
            require_finite(name, getattr(result, name))
        except NonFiniteState as exc:
            pytest.fail(f'the simulation produced a non-finite state: {exc}')


@pytest.mark.parametrize('path', SHIPPED, ids=lambda p: p.stem)
def test_fuzzed_scenario_is_rejected_by_field_or_runs_finite(path, tmp_path):
    base = yaml.safe_load(path.read_text())
    outcomes = collections.Counter()
    file = tmp_path / 'fuzzed.yaml'

    @settings(max_examples=EXAMPLES_PER_SCENARIO, derandomize=True, database=None,
              deadline=datetime.timedelta(seconds=SIM_TIME_LIMIT_S + 5.0), print_blob=False,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(st.data())
    def one(data):
        tree = copy.deepcopy(base)
        done = mutate(data.draw, tree)
        mode = data.draw(st.sampled_from(('dict', 'dict', 'yaml', 'text')), label='mode')
        text_broken = False
        if mode != 'dict' and _depth(tree) > 100:
            mode = 'dict'                   # too deep for yaml.safe_dump: the loader sees the dict instead
        if mode != 'dict':
            text = yaml.safe_dump(tree, allow_unicode=True, sort_keys=False)
        with warnings.catch_warnings(), hang_guard(HANG_LIMIT_S):
            warnings.simplefilter('error')
            try:
                if mode == 'dict':
                    source = f'fuzz:{path.name}'
                    scenario = scenario_from_dict(tree, source)
                else:
                    raw = text.encode('utf-8')
                    if mode == 'text':
                        raw, how = mutate_text(data.draw, text)
                        done.append(f'text {how}')
                        text_broken = True
                    file.write_bytes(raw)
                    source = str(file)
                    scenario = load_scenario(file)
            except ScenarioError as exc:
                loaded = tree
                if text_broken:                     # the fields are those of the broken text, if it parses
                    try:
                        loaded = yaml.safe_load(raw)
                    except (yaml.YAMLError, RecursionError, UnicodeDecodeError):
                        loaded = None
                assert_names_a_field(str(exc), source, loaded, text_broken)
                outcomes['rejected'] += 1
                return
            check_runs(scenario)
            outcomes['ran'] += 1

    one()
    print(f'{path.name}: {sum(outcomes.values())} examples, {outcomes["rejected"]} rejected by a named '
          f'ScenarioError, {outcomes["ran"]} loaded and ran {SIM_DURATION_S:g} s finite')
    # The fuzzer must exercise both outcomes, or it is not testing what it claims to.
    assert sum(outcomes.values()) >= EXAMPLES_PER_SCENARIO
    assert outcomes['rejected'] >= EXAMPLES_PER_SCENARIO // 10 and outcomes['ran'] >= 10, outcomes


NUMBERS = st.one_of(
    st.sampled_from(tuple(v for v in NASTY if isinstance(v, (int, float)) and not isinstance(v, bool)) + EDGES),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-1e7, max_value=1e7),
)


def _numeric_slots(tree):
    return [s for s in _slots(tree) if isinstance(s[0][s[1]], (int, float)) and not isinstance(s[0][s[1]], bool)]


@pytest.mark.parametrize('path', SHIPPED, ids=lambda p: p.stem)
def test_fuzzed_numbers_are_rejected_by_field_or_run_finite(path):
    """Only numbers change (1-3 of them: extreme, tiny, negative, NaN, at the bounds, scaled), the
    structure stays valid: what the bounds let through must run finite, what they stop is named."""
    base = yaml.safe_load(path.read_text())
    outcomes = collections.Counter()

    @settings(max_examples=NUMBER_EXAMPLES_PER_SCENARIO, derandomize=True, database=None,
              deadline=datetime.timedelta(seconds=SIM_TIME_LIMIT_S + 5.0), print_blob=False,
              suppress_health_check=[HealthCheck.too_slow])
    @given(st.data())
    def one(data):
        tree = copy.deepcopy(base)
        for _ in range(data.draw(st.integers(min_value=1, max_value=3))):
            parent, key, _ = data.draw(st.sampled_from(_numeric_slots(tree)))
            if data.draw(st.booleans()):
                parent[key] = data.draw(NUMBERS)
            else:
                parent[key] = parent[key] * data.draw(st.sampled_from(FACTORS) | st.floats(0.1, 10.0))
        with warnings.catch_warnings(), hang_guard(HANG_LIMIT_S):
            warnings.simplefilter('error')
            try:
                scenario = scenario_from_dict(tree, f'fuzz:{path.name}')
            except ScenarioError as exc:
                assert_names_a_field(str(exc), f'fuzz:{path.name}', tree, False)
                outcomes['rejected'] += 1
                return
            check_runs(scenario)
            outcomes['ran'] += 1

    one()
    print(f'{path.name} (numbers): {sum(outcomes.values())} examples, {outcomes["rejected"]} rejected by a named '
          f'ScenarioError, {outcomes["ran"]} loaded and ran {SIM_DURATION_S:g} s finite')
    assert sum(outcomes.values()) >= NUMBER_EXAMPLES_PER_SCENARIO
    assert outcomes['rejected'] >= 5 and outcomes['ran'] >= 5, outcomes


def test_fuzzer_mutations_break_a_scenario_in_each_advertised_way():
    """The mutation vocabulary really produces the advertised kinds of bad input (a check of the fuzzer)."""
    base = yaml.safe_load((CONFIG / 'triangle.yaml').read_text())
    cases = {
        'nan': lambda d: d['robots'][0]['initial_position'].__setitem__(0, math.nan),
        'inf': lambda d: d['leader'].__setitem__('c0', math.inf),
        'huge': lambda d: d['robots'][0]['initial_position'].__setitem__(0, 1e308),
        'negative': lambda d: d['robots'][1].__setitem__('sensing_range', -1.0),
        'missing': lambda d: d.pop('rates'),
        'unknown': lambda d: d['leader'].__setitem__('ünï', 1.0),
        'wrong type': lambda d: d.__setitem__('dimension', '2'),
        'empty list': lambda d: d.__setitem__('robots', []),
        'duplicate id': lambda d: d['robots'].append(copy.deepcopy(d['robots'][0])),
        'deep nesting': lambda d: d.__setitem__('duration', _nest(1.0, ['list'] * 3000)),
    }
    for what, change in cases.items():
        d = copy.deepcopy(base)
        change(d)
        with pytest.raises(ScenarioError) as info:
            scenario_from_dict(d, 'fuzz')
        assert_names_a_field(str(info.value), 'fuzz', d, file_level=False)
