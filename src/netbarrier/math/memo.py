"""A least-recently-used memo bounded by the bytes it holds.

The integer plans of compositions (:func:`netbarrier.math.compose.image_plan`) and of the
falsifier's monomial tables depend only on exponent matrices, so same-shaped problems share
them.  A plan of a degree-6 program is about 10 MB, so a memo bounded by a count of entries
could hold gigabytes; this one evicts the least recently used plans once their bytes (keys
included) pass ``budget_bytes``, and does not keep a plan larger than a quarter of it.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Callable, Hashable

import numpy as np


def nbytes(value) -> int:
    """The bytes of the numpy arrays in ``value`` (nested tuples, lists and dataclass fields)."""
    if isinstance(value, np.ndarray):
        return value.nbytes
    if isinstance(value, (bytes, bytearray)):
        return len(value)
    if isinstance(value, (tuple, list)):
        return sum(nbytes(v) for v in value)
    fields = getattr(value, "__dataclass_fields__", None)
    if fields:
        return sum(nbytes(getattr(value, name)) for name in fields)
    return 0


class BoundedMemo:
    """``memo.get(key, build)``: ``build()`` once per ``key`` while it stays in the budget.

    Parameters
    ----------
    budget_bytes : int
        The most bytes of keys and values held at once (values over a quarter of it are
        built every time, never held).
    """

    def __init__(self, budget_bytes: int):
        self.budget_bytes = int(budget_bytes)
        self._entries: OrderedDict = OrderedDict()
        self._held = 0
        self._lock = threading.Lock()

    def get(self, key: Hashable, build: Callable[[], object]):
        """The value memoised for ``key``, or ``build()`` (then memoised when it fits)."""
        with self._lock:
            if key in self._entries:
                self._entries.move_to_end(key)
                return self._entries[key][0]
        value = build()
        size = nbytes(key) + nbytes(value)
        if size > self.budget_bytes // 4:
            return value
        with self._lock:
            if key not in self._entries:
                self._entries[key] = (value, size)
                self._held += size
                while self._held > self.budget_bytes:
                    _, (_, dropped) = self._entries.popitem(last=False)
                    self._held -= dropped
        return value

    @property
    def held_bytes(self) -> int:
        """The bytes of keys and values held now."""
        return self._held

    def __len__(self) -> int:
        return len(self._entries)
