"""The runner's signal rules (formation_coordinator.runner.processes): SIGTERM raises
KeyboardInterrupt, and SIGINT/SIGTERM during a stop wait until its end (no DDS, no processes)."""

from __future__ import annotations

import os
import signal
import time

import pytest

from formation_coordinator.runner.processes import signals_deferred, terminate_as_interrupt


def _deliver(sig: int) -> None:
    os.kill(os.getpid(), sig)
    time.sleep(0.05)                                   # Python runs the handler at the next bytecode


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_a_deferred_block_interrupts_only_at_its_end(sig):
    reached_end = False
    with pytest.raises(KeyboardInterrupt, match=signal.Signals(sig).name):
        with signals_deferred():
            _deliver(sig)
            _deliver(signal.SIGINT)                    # a second one: still held, one interrupt at the end
            reached_end = True
    assert reached_end
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler      # handlers restored


def test_a_nested_block_leaves_the_interrupt_to_the_outer_one():
    steps = []
    with pytest.raises(KeyboardInterrupt):
        with signals_deferred():
            with signals_deferred():
                _deliver(signal.SIGINT)
                steps.append('inner')
            steps.append('after inner')                # the inner block's end did not raise
    assert steps == ['inner', 'after inner']


def test_sigterm_becomes_keyboard_interrupt_while_a_run_lasts():
    with pytest.raises(KeyboardInterrupt, match='SIGTERM'):
        with terminate_as_interrupt():
            _deliver(signal.SIGTERM)
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
