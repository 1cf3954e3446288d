"""Bad input on the command line: one line naming the problem, exit status 2, no traceback.

:func:`check_arguments` runs before any subcommand does anything (so before ``run``/``demo``
start a process or ``replay`` creates a DDS participant): it refuses an out-of-range option, an
output folder that is a file, a scenario path that is a directory, and a bag path that cannot be a
rosbag2 MCAP bag (missing, empty, no MCAP magic, a metadata.yaml that is not rosbag2's). What it
lets through is checked by the subcommands themselves; ``main`` turns the exception types of
:data:`BAD_INPUT` they raise into the same one line. :class:`OneLineParser` does the same for
argparse's own errors (an unknown option, a value that is not a number).

Only the magic number and metadata.yaml's top-level key are looked at here: whether a bag's
records are intact is the bag package's question (``repair`` reports a damaged bag, status 1).
"""

from __future__ import annotations

import argparse
import math
import pathlib

import yaml

from formation_bag import BagError
from formation_core.scenario import MAX_DURATION_S, ScenarioError

#: What ``main`` reports as bad input (one line, status 2): invalid scenarios and arguments
#: (ScenarioError and every ValueError, e.g. AnalysisError, a sweep spec's error, NonFiniteState),
#: bags that cannot be read (formation_bag.BagError), files that cannot be opened or written
#: (OSError), and a request too large for memory.
BAD_INPUT = (ScenarioError, ValueError, BagError, OSError, MemoryError)

#: The 8 bytes every MCAP file starts (and a complete one ends) with (MCAP specification).
MCAP_MAGIC = b'\x89MCAP0\r\n'
METADATA_FILE = 'metadata.yaml'
MAX_DOMAIN_ID = 232          # Fast DDS on Linux: the ports of a higher ROS_DOMAIN_ID overflow
MAX_CLOCK_HZ = 1000.0


class BadArgument(ValueError):
    """An option or path argument that cannot be used; the message names it, the rule and the value."""


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line (``prog: error: ...``) and exit status 2.

    argparse prints the usage before its error; the usage of a subcommand spans several lines.
    Subparsers made with ``add_subparsers`` are of the parent's class, so they inherit this.
    """

    def error(self, message: str):
        self.exit(2, f'{self.prog}: error: {message} (see: {self.prog} --help)\n')


def error_line(exc: BaseException) -> str:
    """``exc`` as one line: an OSError as ``<reason>: <path>``, anything else its message with line breaks joined."""
    if isinstance(exc, MemoryError):
        return 'out of memory (the request is too large for this machine)'
    if isinstance(exc, OSError) and exc.strerror:
        where = ''.join(f': {f!s}' for f in (exc.filename, exc.filename2) if f is not None)
        return f'{exc.strerror}{where}'
    text = str(exc) or type(exc).__name__
    return '; '.join(line.strip() for line in text.splitlines() if line.strip())


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v)


#: dest -> (commands it is checked for, test, rule). An option left at None (not given) is not checked.
OPTION_RULES = {
    'duration': (('run', 'demo', 'batch', 'figures'), lambda v: _finite(v) and 0 < v <= MAX_DURATION_S,
                 f'a finite number of seconds in (0, {MAX_DURATION_S:g}] (the scenario bound on duration)'),
    'startup_timeout': (('run', 'demo'), lambda v: _finite(v) and v > 0, 'a finite number of seconds > 0'),
    'step_timeout': (('run', 'demo'), lambda v: _finite(v) and v > 0, 'a finite number of seconds > 0'),
    'real_time_factor': (('run', 'demo'), lambda v: _finite(v) and v >= 0,
                         'a finite factor >= 0 (0: as fast as possible)'),
    'domain_id': (('run', 'demo', 'replay'), lambda v: 0 <= v <= MAX_DOMAIN_ID,
                  f'a ROS_DOMAIN_ID in 0..{MAX_DOMAIN_ID}'),
    'tracking_bound': (('check',), lambda v: _finite(v) and v >= 0, 'a finite bound rho >= 0 [m]'),
    'rate': (('replay',), lambda v: _finite(v) and v >= 0, 'a finite time scale factor >= 0 (0: as fast as possible)'),
    'clock': (('replay',), lambda v: _finite(v) and 0 < v <= MAX_CLOCK_HZ,
              f'a /clock rate in (0, {MAX_CLOCK_HZ:g}] Hz'),
    'wait_timeout': (('replay',), lambda v: _finite(v) and v >= 0, 'a finite number of seconds >= 0'),
    'threshold': (('analyze',), lambda v: _finite(v) and 0 < v < 1, 'a fraction of F(0) in (0, 1)'),
    'workers': (('sweep',), lambda v: v >= 1, 'an integer >= 1'),
}

#: dest of a path that must be a file if it exists (a directory is refused), per command.
FILE_ARGUMENTS = {'run': ('scenario',), 'batch': ('scenario',), 'check': ('scenario',), 'sweep': ('spec',),
                  'analyze': ('scenario',)}
#: dest of a bag (or run folder, for analyze) argument, per command.
BAG_ARGUMENTS = {'analyze': 'run', 'replay': 'bag', 'repair': 'bag'}
#: dest of an output folder, per command (repair's --out is a bag the bag package checks).
OUT_ARGUMENTS = {'run': 'out', 'demo': 'out', 'analyze': 'out', 'sweep': 'out', 'figures': 'out_dir'}


def _option_name(dest: str, positional: bool = False) -> str:
    return dest.upper() if positional else '--' + dest.replace('_', '-')


def check_arguments(args: argparse.Namespace) -> None:
    """Refuse what no subcommand can use, before it starts anything.

    Raises:
        BadArgument: naming the option or path, the rule and the value.
    """
    command = args.command
    for dest, (commands, test, rule) in OPTION_RULES.items():
        value = getattr(args, dest, None)
        if command in commands and value is not None and not test(value):
            raise BadArgument(f'{_option_name(dest)} must be {rule}, got {value!r}')
    for dest in FILE_ARGUMENTS.get(command, ()):
        value = getattr(args, dest, None)
        if value is not None:
            _check_input_file(pathlib.Path(value), 'SPEC' if dest == 'spec' else 'scenario file', dest == 'spec')
    out_dest = OUT_ARGUMENTS.get(command)
    out = getattr(args, out_dest, None) if out_dest else None
    if out is not None and pathlib.Path(out).exists() and not pathlib.Path(out).is_dir():
        raise BadArgument(f'{_option_name(out_dest, out_dest == "out_dir")} {out!r} exists and is not a directory')
    bag_dest = BAG_ARGUMENTS.get(command)
    if bag_dest is not None:
        problem = bag_problem(pathlib.Path(getattr(args, bag_dest)), run_folder=command == 'analyze')
        if problem:
            raise BadArgument(problem)


def _check_input_file(path: pathlib.Path, what: str, text: bool) -> None:
    """A path given as a file: a directory is refused; with ``text``, so is a file that is not UTF-8.

    A path that does not exist is left to the subcommand (it may name a file of config/).
    """
    if path.is_dir():
        raise BadArgument(f'{what} {str(path)!r} is a directory, not a file')
    if text and path.is_file():
        try:
            path.read_bytes().decode('utf-8')
        except UnicodeDecodeError as exc:
            raise BadArgument(f'{what} {str(path)!r} is not a text file (not UTF-8 at byte {exc.start})') from None


def _starts_with_magic(file: pathlib.Path) -> bool:
    try:
        with open(file, 'rb') as f:
            return f.read(len(MCAP_MAGIC)) == MCAP_MAGIC
    except OSError:
        return False


def bag_problem(path: pathlib.Path, run_folder: bool = False) -> str | None:
    """Why ``path`` cannot be a rosbag2 MCAP bag (an ``.mcap`` file or a bag directory), or None.

    With ``run_folder``, a directory holding ``bag/`` stands for that bag (``formation analyze``).
    Only the obvious is checked: that the path exists, that an MCAP file starts with the MCAP
    magic (at least one, in a directory), and that a metadata.yaml is rosbag2's. Whether the
    records are intact is left to the bag package (a damaged bag is still a bag).
    """
    shown = repr(str(path))
    if not path.exists():
        return f'{shown} does not exist'
    if path.is_file():
        if path.stat().st_size == 0:
            return f'{shown} is an empty file, not an MCAP bag'
        if not _starts_with_magic(path):
            return f'{shown} is not an MCAP file (it does not start with the MCAP magic)'
        return None
    if not path.is_dir():
        return f'{shown} is neither a file nor a directory'
    if run_folder and (path / 'bag').is_dir():
        path, shown = path / 'bag', repr(str(path / 'bag'))
    metadata = path / METADATA_FILE
    files = sorted(path.glob('*.mcap'))
    if not metadata.exists() and not files:
        kind = 'is neither a run folder (with bag/) nor a rosbag2 bag' if run_folder else 'is not a rosbag2 bag'
        return f'{shown} {kind}: it holds no {METADATA_FILE} and no .mcap file'
    if metadata.exists():
        try:
            data = yaml.safe_load(metadata.read_bytes().decode('utf-8'))
        except (OSError, UnicodeDecodeError, yaml.YAMLError, RecursionError) as exc:
            why = 'not UTF-8 text' if isinstance(exc, UnicodeDecodeError) else 'not readable YAML'
            return f'{str(metadata)!r} is not rosbag2 metadata ({why})'
        if not isinstance(data, dict) or 'rosbag2_bagfile_information' not in data:
            return f'{str(metadata)!r} is not rosbag2 metadata (no rosbag2_bagfile_information)'
    if files and not any(_starts_with_magic(f) for f in files):
        return (f'{shown} is not an MCAP bag: none of its {len(files)} .mcap file(s) starts with the MCAP magic '
                '(random bytes, or cut short within the header)')
    return None
