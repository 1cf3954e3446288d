"""Two "hosts" on one machine: two Linux network namespaces joined by a veth pair (``ip netns``).

:func:`two_hosts` creates namespaces ``formation-a-<pid>-<n>`` and ``formation-b-<pid>-<n>``, a veth
pair ``fva<pid><n>`` (in A) / ``fvb<pid><n>`` (in B) with addresses on a private /24, and brings
``lo`` and the veth up in both. A process started with :meth:`TwoHosts.argv` runs in one of them
(``ip netns exec`` execs the command, so the process id is the command's own). The link is cut
with :meth:`TwoHosts.set_link` (``ip link set DEV down``: a veth whose peer is down carries
nothing either way). :meth:`TwoHosts.close` kills what is still running inside the two
namespaces (``ip netns pids``: only processes started in them, so only this test's) and deletes
them, which deletes the veth pair too.

Where namespaces cannot be made (``ip`` missing, or no CAP_SYS_ADMIN and CAP_NET_ADMIN),
:class:`NetnsUnavailable` says why, for a skip; a process that holds both and is still refused
gets a RuntimeError instead (a broken machine is a failure, not a skip).
"""

from __future__ import annotations

import itertools
import os
import shutil
import signal
import subprocess
import time
from dataclasses import dataclass

_COUNTER = itertools.count()
#: Every ``ip`` call is local and quick; a hung one is a broken machine, not a slow one [s].
IP_TIMEOUT_S = 10.0


class NetnsUnavailable(RuntimeError):
    """Network namespaces cannot be created here; the message says why."""


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    proc = subprocess.run(['ip', *args], capture_output=True, text=True, timeout=IP_TIMEOUT_S,
                          stdin=subprocess.DEVNULL)
    if check and proc.returncode != 0:
        raise RuntimeError(f'ip {" ".join(args)} failed ({proc.returncode}): {proc.stderr.strip()}')
    return proc


@dataclass
class TwoHosts:
    """Namespaces ``a`` and ``b`` joined by veth ``dev['a']`` <-> ``dev['b']`` with addresses ``address``."""

    ns: dict[str, str]
    dev: dict[str, str]
    address: dict[str, str]             # 'a' / 'b' -> IPv4 address (no prefix length)

    def argv(self, side: str, argv: list[str]) -> list[str]:
        """``argv`` run inside namespace ``side`` (``'a'`` or ``'b'``)."""
        return ['ip', 'netns', 'exec', self.ns[side], *argv]

    def set_link(self, up: bool) -> None:
        """Bring A's end of the veth up or down (down: nothing passes either way)."""
        _ip('-n', self.ns['a'], 'link', 'set', self.dev['a'], 'up' if up else 'down')

    def link_state(self, side: str) -> str:
        """``operstate`` of ``side``'s veth end (``UP``, ``DOWN``, ``LOWERLAYERDOWN``)."""
        out = _ip('-n', self.ns[side], '-o', 'link', 'show', self.dev[side]).stdout
        return out.split(' state ', 1)[1].split()[0] if ' state ' in out else 'UNKNOWN'

    def pids(self, side: str) -> list[int]:
        """Processes running in namespace ``side``."""
        proc = _ip('netns', 'pids', self.ns[side], check=False)
        return [int(p) for p in proc.stdout.split()] if proc.returncode == 0 else []

    def close(self, grace: float = 5.0) -> list[int]:
        """Kill what still runs in either namespace (SIGKILL), delete both; return the pids killed."""
        killed = []
        for side in ('a', 'b'):
            for pid in self.pids(side):
                try:
                    os.kill(pid, signal.SIGKILL)
                    killed.append(pid)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + grace
        while any(self.pids(side) for side in ('a', 'b')) and time.monotonic() < deadline:
            time.sleep(0.05)
        for side in ('a', 'b'):
            _ip('netns', 'del', self.ns[side], check=False)
        return killed


#: Linux capability bits ``ip netns add`` needs: mounting /run/netns and creating the namespace.
CAP_NET_ADMIN, CAP_SYS_ADMIN = 12, 21


def may_create_namespaces() -> bool:
    """This process holds CAP_SYS_ADMIN and CAP_NET_ADMIN (its effective set, /proc/self/status)."""
    with open('/proc/self/status') as status:
        effective = next(int(line.split()[1], 16) for line in status if line.startswith('CapEff:'))
    return all(effective >> bit & 1 for bit in (CAP_NET_ADMIN, CAP_SYS_ADMIN))


def two_hosts(subnet_octet: int | None = None) -> TwoHosts:
    """Create the two namespaces and their link (see the module docstring).

    Raises:
        NetnsUnavailable: ``ip`` is missing, or creating a namespace is refused to a process without
            CAP_SYS_ADMIN and CAP_NET_ADMIN. A refusal despite both is a RuntimeError: the test fails.
    """
    if shutil.which('ip') is None:
        raise NetnsUnavailable('the ip command (iproute2) is not installed')
    n = next(_COUNTER)
    tag = f'{os.getpid()}-{n}'
    ns = {'a': f'formation-a-{tag}', 'b': f'formation-b-{tag}'}
    dev = {'a': f'fva{os.getpid()}{n}'[:15], 'b': f'fvb{os.getpid()}{n}'[:15]}
    octet = (os.getpid() + n) % 250 + 1 if subnet_octet is None else subnet_octet
    address = {'a': f'10.231.{octet}.1', 'b': f'10.231.{octet}.2'}
    made = TwoHosts(ns, dev, address)
    proc = _ip('netns', 'add', ns['a'], check=False)
    if proc.returncode != 0:
        if may_create_namespaces():
            raise RuntimeError(f'ip netns add failed although this process holds CAP_SYS_ADMIN and CAP_NET_ADMIN: '
                               f'{proc.stderr.strip()}')
        raise NetnsUnavailable(f'creating a network namespace is not permitted here (needs CAP_SYS_ADMIN and '
                               f'CAP_NET_ADMIN, e.g. root): ip netns add: {proc.stderr.strip()}')
    try:
        _ip('netns', 'add', ns['b'])
        _ip('link', 'add', dev['a'], 'type', 'veth', 'peer', 'name', dev['b'])
        for side in ('a', 'b'):
            _ip('link', 'set', dev[side], 'netns', ns[side])
            _ip('-n', ns[side], 'addr', 'add', f'{address[side]}/24', 'dev', dev[side])
            _ip('-n', ns[side], 'link', 'set', 'lo', 'up')
            _ip('-n', ns[side], 'link', 'set', dev[side], 'up')
    except BaseException:
        _ip('link', 'del', dev['a'], check=False)           # if it never moved into A
        made.close()
        raise
    return made
