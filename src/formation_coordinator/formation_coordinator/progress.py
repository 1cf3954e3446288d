"""Progress of long jobs: a tqdm bar on a terminal, plain lines otherwise, nothing when quiet.

    with progress(total=120, desc='sweep', unit='case', quiet=args.quiet, initial=skipped) as bar:
        for row in results:
            bar.update(1, failed=failures)      # postfix values shown after the bar
        bar.write('a line above the bar')        # a message that does not break the bar

Modes (:func:`progress_mode`): ``'bar'`` when standard output *and* the progress stream (stderr)
are terminals; ``'lines'`` when either is not (CI, logs, ``| tee``): one plain line every
``period`` seconds, ``sweep: 37/120 cases (31%), 12 s, 3.08 case/s, ETA 27 s, failed=1``, and a
closing line if any line was printed or the job took a period; ``'off'`` with ``quiet``. Rate and
ETA count only the work done since the start (``initial``, e.g. cases resumed from a table, is
not part of the rate).
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
from collections.abc import Callable, Iterator
from typing import Any, TextIO

from tqdm import tqdm

MODES = ('bar', 'lines', 'off')


def _isatty(stream: Any) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):       # no isatty, or a closed stream
        return False


def progress_mode(quiet: bool = False, stream: TextIO | None = None, stdout: TextIO | None = None) -> str:
    """``'off'`` if ``quiet``; ``'bar'`` if ``stdout`` and ``stream`` (default sys.stdout, sys.stderr)
    are terminals; else ``'lines'``."""
    if quiet:
        return 'off'
    stdout = sys.stdout if stdout is None else stdout
    stream = sys.stderr if stream is None else stream
    return 'bar' if _isatty(stdout) and _isatty(stream) else 'lines'


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return '?'
    if seconds < 60:
        return f'{seconds:.0f} s'
    minutes, secs = divmod(int(round(seconds)), 60)
    if minutes < 60:
        return f'{minutes} min {secs:02d} s'
    hours, minutes = divmod(minutes, 60)
    return f'{hours} h {minutes:02d} min'


class Progress:
    """One job's progress (made by :func:`progress`; see the module docstring)."""

    def __init__(self, total: int | None, desc: str, unit: str = 'it', mode: str = 'lines', *,
                 initial: int = 0, stream: TextIO | None = None, period: float = 10.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if mode not in MODES:
            raise ValueError(f'mode must be one of {", ".join(MODES)}, got {mode!r}')
        if not period > 0:
            raise ValueError(f'period must be > 0 [s], got {period!r}')
        self.total, self.desc, self.unit, self.mode = total, desc, unit, mode
        self.initial = self.n = int(initial)
        self.stream = sys.stderr if stream is None else stream
        self.period, self._clock = float(period), clock
        self.postfix: dict[str, Any] = {}
        self._start = self._last = clock()
        self._printed = False
        self._closed = False
        self._bar = None
        if mode == 'bar':
            self._bar = tqdm(total=total, desc=desc, unit=unit, initial=initial, file=self.stream,
                             dynamic_ncols=True, leave=True)

    @property
    def elapsed(self) -> float:
        """Seconds since the start [s]."""
        return self._clock() - self._start

    def rate(self) -> float:
        """Work done per second since the start [unit/s] (``initial`` excluded); NaN before any."""
        elapsed, done = self.elapsed, self.n - self.initial
        return done / elapsed if elapsed > 0 and done > 0 else float('nan')

    def eta(self) -> float:
        """Seconds left at the current rate [s]; NaN when unknown."""
        rate = self.rate()
        if self.total is None or not rate > 0:
            return float('nan')
        return max(self.total - self.n, 0) / rate

    def line(self) -> str:
        """The plain progress line."""
        unit = self.unit if self.unit.endswith('s') else self.unit + 's'
        if self.total:
            count = f'{self.n}/{self.total} {unit} ({100.0 * self.n / self.total:.0f}%)'
        else:
            count = f'{self.n} {unit}'
        rate = self.rate()
        parts = [f'{self.desc}: {count}', _duration(self.elapsed)]
        if math.isfinite(rate):
            parts.append(f'{rate:.3g} {self.unit}/s')
        if self.total is not None and self.n < self.total:
            parts.append(f'ETA {_duration(self.eta())}')
        parts += [f'{k}={v}' for k, v in self.postfix.items()]
        return ', '.join(parts)

    def update(self, n: int = 1, **postfix: Any) -> None:
        """``n`` more units done; ``postfix`` values (e.g. ``failed=2``) replace earlier ones of the same name."""
        self.n += int(n)
        self.postfix.update(postfix)
        if self._bar is not None:
            if postfix:
                self._bar.set_postfix(self.postfix, refresh=False)
            self._bar.update(int(n))
        elif self.mode == 'lines':
            now = self._clock()
            if now - self._last >= self.period:
                self._emit()
                self._last = now

    def write(self, text: str, file: TextIO | None = None) -> None:
        """Print ``text`` (to ``file``, default stdout) without breaking the bar; in every mode."""
        file = sys.stdout if file is None else file
        if self._bar is not None:
            self._bar.write(text, file=file)
        else:
            print(text, file=file, flush=True)

    def _emit(self) -> None:
        self.stream.write(self.line() + '\n')
        self.stream.flush()
        self._printed = True

    def close(self) -> None:
        """End the bar (or print the closing line, see the module docstring)."""
        if self._closed:
            return
        self._closed = True
        if self._bar is not None:
            self._bar.close()
        elif self.mode == 'lines' and (self._printed or self.elapsed >= self.period):
            self._emit()


@contextlib.contextmanager
def progress(total: int | None, desc: str, unit: str = 'it', quiet: bool = False, *, initial: int = 0,
             stream: TextIO | None = None, period: float = 10.0, mode: str | None = None) -> Iterator[Progress]:
    """A :class:`Progress` for a job of ``total`` units (None: unknown), closed on exit.

    Args:
        desc: the job's name (``'sweep'``). unit: singular unit (``'case'``).
        quiet: no progress output at all. initial: units already done (resumed).
        stream: where the bar or the lines go (default stderr). period: seconds between lines.
        mode: force ``'bar'``, ``'lines'`` or ``'off'`` (default: :func:`progress_mode`).
    """
    chosen = progress_mode(quiet, stream) if mode is None else mode
    bar = Progress(total, desc, unit, chosen, initial=initial, stream=stream, period=period)
    try:
        yield bar
    finally:
        bar.close()
