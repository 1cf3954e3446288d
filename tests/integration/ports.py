"""A TCP port for a server a test starts (the live view), without the bind-close-hand-on race.

A port found free (bound to port 0, then closed) can be taken by another process before the
server binds it. The runner needs the port before it starts the live view (``RunOptions.live_port``
must be 1..65535, and a restarted live view comes back on the same port), so the server cannot
bind port 0 and report the port it got. Instead :func:`on_free_port` starts the test's server on a
candidate port and, when the server reports the port taken, starts it again on another one.
"""

from __future__ import annotations

import pathlib
import socket
from collections.abc import Callable
from typing import TypeVar

T = TypeVar('T')

#: What the live view's log holds when its port was taken (foxglove-sdk's error from start_server).
PORT_TAKEN_TEXT = 'Address already in use'
#: Attempts of :func:`on_free_port` before it gives up.
ATTEMPTS = 5


class PortTaken(Exception):
    """The server of an attempt could not bind its port (another process holds it)."""


def candidate_port() -> int:
    """A TCP port that was free a moment ago (the kernel's choice for port 0): a candidate only,
    another process may bind it before the server does (then :class:`PortTaken`)."""
    with socket.socket() as s:
        s.bind(('0.0.0.0', 0))
        return s.getsockname()[1]


def on_free_port(attempt: Callable[[int], T], attempts: int = ATTEMPTS) -> T:
    """``attempt(port)`` on a candidate port; again on another port while it raises
    :class:`PortTaken` (at most ``attempts`` times, then AssertionError with the last one)."""
    tried = []
    for _ in range(attempts):
        port = candidate_port()
        try:
            return attempt(port)
        except PortTaken as exc:
            tried.append(f'{port}: {exc}')
    raise AssertionError(f'every port was taken before the server bound it: {tried}')


def live_view_port_taken(log_dir: pathlib.Path) -> bool:
    """A live view of the run whose logs are in ``log_dir`` (its first start or a restart) found its
    port taken."""
    return any(PORT_TAKEN_TEXT in log.read_text(errors='replace') for log in log_dir.glob('live_view*.log'))
