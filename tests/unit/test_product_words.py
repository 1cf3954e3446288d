"""Lint as a test: no tracked file or file name speaks of work stops, sessions or issue numbers.

The repository describes the product as it is; how it got there is git's history. This fails on
"stop 25", "stop25", "this stop", "issue 10" / "issue #10" / "issues 9 and 10", and "session 3" in
the text of every tracked file (`git ls-files`; binary files skipped) and in every tracked path,
except this file, which has to spell the phrases out. Words the product itself uses are not
flagged: a POSIX, DDS or pytest session, a stop event, "stop 3 s" (a duration), an upstream
reference such as eProsima/Fast-DDS#3822.
"""

from __future__ import annotations

import pathlib
import re
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
THIS_FILE = pathlib.Path(__file__).resolve().relative_to(ROOT).as_posix()

_NUMBER = r'[\s_-]*#?\d+(?!\d|\.\d)(?!\s*(?:s|ms|us|ns|min|h|Hz|seconds?)\b)'

#: The one list of what is flagged: (rule, pattern), case-insensitive, over a whole file's text
#: (a phrase may wrap at a line end) and over each path. A letter right before the word does not
#: count ("nonstop"); an underscore or a dash does ("scale-stop25", "tick_stop23").
PATTERNS: tuple[tuple[str, re.Pattern[str]], ...] = tuple(
    (rule, re.compile(pattern, re.IGNORECASE)) for rule, pattern in (
        ('stop N', r'(?<![a-z])stops?' + _NUMBER),
        ('this stop', r'\bthis\s+stop\b(?!\s+(?:event|signal|request|flag)\b)'),
        ('issue N', r'(?<![a-z])issues?' + _NUMBER),
        ('session N', r'(?<![a-z])sessions?' + _NUMBER),
    ))

#: Test modules whose docstrings, comments or names still carry an issue number. They lie outside
#: the docs and code this lint was written with and are to be reworded: only the phrases listed
#: here pass, and only in these files. Drop an entry once its file is clean (a stale entry lets
#: nothing else through).
NOT_YET_REWORDED: dict[str, frozenset[str]] = {
    'tests/integration/test_fuzz_messages.py': frozenset({'issue 14'}),
    'tests/unit/test_batch_scale.py': frozenset({'issue 13'}),
}


def findings(text: str) -> list[tuple[str, str, int]]:
    """Every flagged phrase in ``text``: (rule, the phrase as written, 1-based line)."""
    out = []
    for rule, pattern in PATTERNS:
        for match in pattern.finditer(text):
            out.append((rule, match.group(0), text.count('\n', 0, match.start()) + 1))
    return sorted(out, key=lambda f: f[2])


def _normal(phrase: str) -> str:
    return ' '.join(phrase.lower().split())


def tracked_files() -> list[str]:
    result = subprocess.run(['git', 'ls-files', '-z'], cwd=ROOT, capture_output=True, check=True)
    return [p for p in result.stdout.decode('utf-8', 'surrogateescape').split('\0') if p]


def _text(path: pathlib.Path) -> str | None:
    """The file's text, or None for a binary file, a symlink or a file missing from the work tree."""
    if path.is_symlink() or not path.is_file():
        return None
    data = path.read_bytes()
    if b'\0' in data[:8192]:
        return None
    try:
        return data.decode('utf-8')
    except UnicodeDecodeError:
        return None


@pytest.mark.parametrize('text', [
    'stop 25', 'Stop 25', 'stops 21 and 22', 'scale-stop25-2026-12-22.json', 'tick_stop23.json',
    'at\nstop 24', 'in stop 25.', 'this stop', "this stop's changes", 'issue 10', 'Issue 6:', 'issue #10',
    'issues 9', 'issue10', 'INVALID_ISSUE_6', 'session 3', 'Sessions 2', 'session-4'])
def test_the_patterns_flag_journal_words(text):
    assert findings(text), text


@pytest.mark.parametrize('text', [
    'start_new_session=True', 'in its own session (so signals reach only it)', 'a pytest session fixture',
    'scope="session"', 'set a stop event', 'this stop event', 'stop 3 s after the start',
    'stop 0.5 s', 'nonstop25', 'eProsima/Fast-DDS#3822', 'the stop of every process', 'stop()',
    'the first 32 participants', 'tissue 3'])
def test_the_patterns_leave_product_words(text):
    assert not findings(text), text


def test_no_tracked_file_speaks_of_stops_sessions_or_issues():
    bad = []
    for name in tracked_files():
        if name == THIS_FILE:
            continue
        for rule, phrase, _ in findings(name):
            bad.append(f'{name}: file name has {phrase!r} ({rule})')
        text = _text(ROOT / name)
        if text is None:
            continue
        allowed = NOT_YET_REWORDED.get(name, frozenset())
        for rule, phrase, line in findings(text):
            if _normal(phrase) not in allowed:
                bad.append(f'{name}:{line}: {phrase!r} ({rule})')
    assert not bad, ('describe the product as it is, not the work on it (history is in git):\n'
                     + '\n'.join(bad))
