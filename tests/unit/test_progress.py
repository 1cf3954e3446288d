"""The progress helper (formation_coordinator.progress) and the commands that use it."""

from __future__ import annotations

import io

import pytest

from formation_coordinator.progress import Progress, progress, progress_mode


class Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@pytest.mark.parametrize('quiet, stdout_tty, stream_tty, mode', [
    (False, True, True, 'bar'),
    (False, False, True, 'lines'),       # stdout to a file or pipe: no bar
    (False, True, False, 'lines'),       # stderr redirected: no bar either
    (False, False, False, 'lines'),
    (True, True, True, 'off'),
    (True, False, False, 'off'),
])
def test_mode_follows_the_terminals_and_quiet(quiet, stdout_tty, stream_tty, mode):
    stdout = Tty() if stdout_tty else io.StringIO()
    stream = Tty() if stream_tty else io.StringIO()
    assert progress_mode(quiet, stream, stdout) == mode


def test_plain_lines_come_every_period_with_rate_eta_and_postfix():
    clock, stream = Clock(), io.StringIO()
    bar = Progress(120, 'sweep', 'case', 'lines', initial=20, stream=stream, period=10.0, clock=clock)
    clock.t += 4.0
    bar.update(10, failed=0)
    assert stream.getvalue() == ''                      # not a period yet
    clock.t += 8.0                                      # 12 s, 30 cases done since the start
    bar.update(20, failed=1)
    line = stream.getvalue().splitlines()[-1]
    # Rate over the work of this run only (the 20 resumed cases are not part of it): 30 / 12 s.
    assert line == 'sweep: 50/120 cases (42%), 12 s, 2.5 case/s, ETA 28 s, failed=1'
    clock.t += 1.0
    bar.update(1)
    assert len(stream.getvalue().splitlines()) == 1     # the next one a period after the last
    clock.t += 100.0
    bar.n = 120
    bar.close()
    assert stream.getvalue().splitlines()[-1] == 'sweep: 120/120 cases (100%), 1 min 53 s, 0.885 case/s, failed=1'
    bar.close()
    assert len(stream.getvalue().splitlines()) == 2     # closing twice prints once


def test_a_quick_job_prints_no_progress_line():
    clock, stream = Clock(), io.StringIO()
    bar = Progress(4, 'analyze', 'stage', 'lines', stream=stream, clock=clock)
    for _ in range(4):
        clock.t += 0.5
        bar.update(1)
    bar.close()
    assert stream.getvalue() == ''


def test_the_bar_is_tqdm_on_the_stream_and_writes_go_above_it():
    stream, out = Tty(), io.StringIO()
    with progress(10, 'sweep', 'case', mode='bar', stream=stream, initial=2) as bar:
        bar.update(3, failed=1)
        bar.write('a result line', file=out)
    text = stream.getvalue()
    assert 'sweep' in text and '5/10' in text and 'failed=1' in text
    assert out.getvalue() == 'a result line\n'


def test_quiet_prints_no_progress_but_write_still_prints():
    stream, out = Tty(), io.StringIO()
    with progress(3, 'figures', 'scenario', quiet=True, stream=stream, period=1e-9) as bar:
        assert bar.mode == 'off'
        bar.update(3, failed=0)
        bar.write('headline', file=out)
    assert stream.getvalue() == '' and out.getvalue() == 'headline\n'


@pytest.mark.parametrize('kwargs, message', [
    ({'mode': 'fancy'}, "mode must be one of bar, lines, off, got 'fancy'"),
    ({'period': 0.0}, 'period must be > 0 [s], got 0.0'),
])
def test_bad_progress_options_are_named(kwargs, message):
    with pytest.raises(ValueError) as info:
        Progress(1, 'x', **kwargs)
    assert message in str(info.value)


def test_analyze_run_advances_one_stage_at_a_time(tmp_path, monkeypatch):
    from formation_core.simulate import simulate
    from formation_analysis import pipeline as command
    from formation_analysis.arrays import from_simulation
    from test_analysis_figures import scenario

    sc = scenario()
    arrays = from_simulation(sc, simulate(sc, duration=2.0))
    monkeypatch.setattr(command, 'load_run', lambda path, scenario=None: arrays)   # the bag reading stage

    seen = []

    class Recorder(Progress):
        def update(self, n=1, **postfix):
            super().update(n, **postfix)
            seen.append((self.n, postfix['stage']))

    bar = Recorder(len(command.ANALYSIS_STAGES), 'analyze', 'stage', 'off')
    result = command.analyze_run(tmp_path / 'run', tmp_path / 'out', bar=bar)
    assert seen == [(0, 'read bag'), (1, 'metrics'), (2, 'ideal sensor'), (3, 'figures'), (4, 'report'), (5, 'done')]
    assert result.json_path.is_file()
