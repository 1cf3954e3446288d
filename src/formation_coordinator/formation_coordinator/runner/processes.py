"""Starting and stopping the node graph's processes, and DDS isolation (no ROS imports).

What `ros2 run` and `ros2 launch` would do on a full install, with the guarantees a test needs:
every process gets the same executable and ``--ros-args`` that ``ros2 run`` would use, its own
log file, and is always stopped (SIGINT, then SIGTERM, then SIGKILL after grace periods: Fast DDS
can deadlock at exit, eProsima/Fast-DDS#6502). Domain ids are leased with a lock file so that
parallel runs on one machine never share a domain; the Fast DDS shared-memory files a run leaves
behind are removed once no process maps them.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import pathlib
import signal
import subprocess
import threading
import time
from dataclasses import dataclass, field

LOCK_DIR = pathlib.Path(os.environ.get('FORMATION_LOCK_DIR', '/tmp/formation-domain-locks'))
SHM_DIR = pathlib.Path('/dev/shm')


def find_executable(package: str, executable: str) -> pathlib.Path:
    """``<prefix>/lib/<package>/<executable>`` from AMENT_PREFIX_PATH, as ``ros2 run`` resolves it."""
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            path = pathlib.Path(prefix) / 'lib' / package / executable
            if path.is_file() and os.access(path, os.X_OK):
                return path
    raise FileNotFoundError(f'executable {executable!r} of package {package!r} not found under AMENT_PREFIX_PATH '
                            '(run ./formation setup)')


@dataclass
class DomainLease:
    """An exclusive ROS_DOMAIN_ID on this machine, held until :meth:`release`."""

    domain_id: int
    _fd: int = field(repr=False, default=-1)

    def release(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


def lease_domain(requested: int | None = None, first: int = 1, last: int = 101) -> DomainLease:
    """Lease ``requested`` (fail if busy) or the first free domain id in ``[first, last]``."""
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    candidates = [requested] if requested is not None else list(range(first, last + 1))
    for domain in candidates:
        if not 0 <= domain <= 232:
            raise ValueError(f'domain id must be in 0..232, got {domain}')
        fd = os.open(LOCK_DIR / f'domain-{domain}.lock', os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            continue
        return DomainLease(domain, fd)
    raise RuntimeError(f'no free ROS domain id (tried {candidates[0]}..{candidates[-1]})')


def dds_environment(domain_id: int, discovery_range: str = 'LOCALHOST') -> dict[str, str]:
    """The environment of every process of a run: its domain, discovery range, unbuffered logs."""
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE=discovery_range,
               PYTHONUNBUFFERED='1', RCUTILS_COLORIZED_OUTPUT='0')
    return env


@dataclass
class ManagedProcess:
    """One started process and its log."""

    name: str
    popen: subprocess.Popen
    log_path: pathlib.Path

    def alive(self) -> bool:
        return self.popen.poll() is None

    def log_tail(self, lines: int = 20) -> str:
        try:
            return '\n'.join(self.log_path.read_text(errors='replace').splitlines()[-lines:])
        except OSError:
            return ''


class ProcessGroup:
    """Processes started together and always stopped together (a context manager)."""

    def __init__(self, log_dir: pathlib.Path, env: dict[str, str]) -> None:
        self.log_dir = pathlib.Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.env = env
        self.processes: list[ManagedProcess] = []
        self._shm_before = _shm_files()

    def start(self, name: str, argv: list[str]) -> ManagedProcess:
        """Start ``argv`` in its own session (so signals reach only it), output to ``<log_dir>/<name>.log``."""
        log_path = self.log_dir / f'{name}.log'
        with open(log_path, 'wb') as log:
            popen = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     env=self.env, start_new_session=True)
        proc = ManagedProcess(name, popen, log_path)
        self.processes.append(proc)
        return proc

    def failed(self) -> list[ManagedProcess]:
        """Processes that have exited (any exit before stop() is a failure of the run)."""
        return [p for p in self.processes if not p.alive()]

    def stop(self, stages: list[list[ManagedProcess]] | None = None, sigint_grace: float = 5.0,
             sigterm_grace: float = 3.0) -> dict[str, int]:
        """Stop every process, stage by stage (the rest last): SIGINT, then SIGTERM, then SIGKILL.

        Returns each process's exit code (negative: ended by that signal). A SIGINT or SIGTERM to
        this process meanwhile (a second Ctrl-C) waits until every process is stopped
        (:func:`signals_deferred`), so that none is left running.
        """
        with signals_deferred():
            return self._stop(stages, sigint_grace, sigterm_grace)

    def _stop(self, stages, sigint_grace: float, sigterm_grace: float) -> dict[str, int]:
        staged = [p for stage in (stages or []) for p in stage]
        rest = [p for p in self.processes if p not in staged]
        for stage in [*(stages or []), rest]:
            for sig, grace in ((signal.SIGINT, sigint_grace), (signal.SIGTERM, sigterm_grace), (signal.SIGKILL, 5.0)):
                live = [p for p in stage if p.alive()]
                if not live:
                    break
                for proc in live:
                    _signal(proc, sig)
                deadline = time.monotonic() + grace
                for proc in live:
                    _wait(proc, max(0.0, deadline - time.monotonic()))
        self.cleanup_shared_memory()
        return {p.name: p.popen.returncode for p in self.processes}

    def cleanup_shared_memory(self) -> list[str]:
        """Remove the Fast DDS /dev/shm files created since this group started that no process uses.

        A file is in use when a process maps it or holds it open (Fast DDS keeps its ``*_el``
        lock files open, not mapped); a segment and its ``_el`` lock file go together: if either
        is in use, both stay. Live participants of other runs are never disturbed.
        """
        new = _shm_files() - self._shm_before
        if not new:
            return []
        in_use = _used_shm_files()
        busy_stems = {name.removesuffix('_el') for name in in_use}
        removed = []
        for name in sorted(n for n in new if n.removesuffix('_el') not in busy_stems):
            with contextlib.suppress(OSError):
                (SHM_DIR / name).unlink()
                removed.append(name)
        return removed

    def __enter__(self) -> ProcessGroup:
        return self

    def __exit__(self, *exc) -> None:
        if any(p.alive() for p in self.processes):
            self.stop()


def _signal(proc: ManagedProcess, sig: int) -> None:
    if proc.alive():
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.popen.pid, sig)


def _wait(proc: ManagedProcess, timeout: float) -> None:
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.popen.wait(timeout=timeout)


INTERRUPTS = {signal.SIGINT, signal.SIGTERM}
_DEFERRING: list[bool] = []                            # non-empty while signals_deferred holds them


@contextlib.contextmanager
def signals_deferred():
    """A SIGINT or SIGTERM meanwhile is held: KeyboardInterrupt is raised when the block ends, not
    inside it. Only in the main thread (where Python runs signal handlers); elsewhere a no-op.

    (Handlers, not the signal mask: DDS threads do not block the signals, and Python's handler
    interrupts the main thread whichever thread the kernel hands a signal to.)
    """
    if threading.current_thread() is not threading.main_thread() or _DEFERRING:
        yield                                          # (nested: the outer block raises at its end)
        return
    caught: list[int] = []
    previous = {sig: signal.getsignal(sig) for sig in INTERRUPTS}
    for sig in INTERRUPTS:
        signal.signal(sig, lambda signum, _frame: caught.append(signum))
    _DEFERRING.append(True)
    try:
        yield
    finally:
        _DEFERRING.clear()
        for sig, handler in previous.items():
            signal.signal(sig, signal.SIG_DFL if handler is None else handler)
    if caught:
        raise KeyboardInterrupt(signal.Signals(caught[0]).name)


def _raise_interrupt(signum, frame) -> None:
    raise KeyboardInterrupt(signal.Signals(signum).name)


@contextlib.contextmanager
def terminate_as_interrupt():
    """SIGTERM raises KeyboardInterrupt (as Ctrl-C does) instead of ending Python at once, so that a
    run stopped with ``kill`` still stops its graph; only where SIGTERM has its default action and
    in the main thread."""
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL):
        yield
        return
    signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _shm_files() -> set[str]:
    try:
        return {p.name for p in SHM_DIR.iterdir() if 'fastrtps' in p.name or 'fastdds' in p.name}
    except OSError:
        return set()


def _used_shm_files() -> set[str]:
    """Names of /dev/shm files that some process maps or holds open."""
    used: set[str] = set()
    for proc in pathlib.Path('/proc').glob('[0-9]*'):
        with contextlib.suppress(OSError):
            for line in (proc / 'maps').read_text().splitlines():
                if '/dev/shm/' in line:
                    used.add(line.rsplit('/', 1)[-1].replace(' (deleted)', ''))
        with contextlib.suppress(OSError):
            for fd in (proc / 'fd').iterdir():
                with contextlib.suppress(OSError):
                    target = os.readlink(fd)
                    if target.startswith('/dev/shm/'):
                        used.add(target.rsplit('/', 1)[-1].replace(' (deleted)', ''))
    return used
