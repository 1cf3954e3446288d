"""Refuse a non-finite state with a named error instead of propagating it.

A NaN or an infinity in a position, a reference, s0 or F never recovers: every later tick that
reads it is NaN too, and the run goes on reporting nonsense. The batch simulator and the nodes
check what they are about to use or publish with :func:`require_finite`, which raises
:class:`NonFiniteState` naming the quantity, so the failure is reported where it starts.

Pure (numpy only, no ROS); inputs are not mutated.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ['NonFiniteState', 'require_finite']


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
