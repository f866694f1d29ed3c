"""Within-run verdict memo: an identical certificate met twice in one run is validated once.

A re-validation (:func:`netbarrier.certificates.barrier.revalidate_local_barrier`) is a pure
function of what it is given: the model part (subsystem, estimator, controller, approach,
options), the certificate (its decision vector and claimed constants), the validator's
settings and the falsifier's seed.  :func:`remembered` calls it through the run's
:class:`VerdictMemo`, keyed by :func:`content_digest`, a SHA-256 of an exact, typed image of
every argument (arrays by dtype, shape and raw bytes, floats by their exact hexadecimal form,
so ``-0.0`` and ``0.0`` are different keys), so the verdict of one content is reused only for
the same content.

The memo lives in memory only, for one run: :func:`verdict_memo` opens it (a nested call
reuses the open one) and it is dropped when the outermost scope closes.  Outside a scope
:func:`remembered` just calls the function.  Nothing read from disk is ever a key's value:
a value is only what the function returned in this process, and a stored claim that differs
in any bit of its decisions or constants has another key, so it is validated on its own.
Content that cannot be imaged exactly (an object that is not a dataclass, array, number,
string, enum or container of these) is never memoised: the function is called.
"""

from __future__ import annotations

import contextlib
import contextvars
import enum
import hashlib
import struct
from collections import OrderedDict
from dataclasses import fields, is_dataclass
from typing import Callable, Hashable

import numpy as np


class _Unkeyable(TypeError):
    """An argument has no exact content image (the call is not memoised)."""


def _feed(digest, obj) -> None:
    """Feed an exact, typed image of ``obj`` into ``digest`` (raises :class:`_Unkeyable`)."""
    if obj is None or isinstance(obj, (bool, np.bool_)):
        digest.update(f"<{type(obj).__name__} {bool(obj)}>".encode())
    elif isinstance(obj, enum.Enum):
        digest.update(f"<enum {type(obj).__qualname__}>".encode())
        _feed(digest, obj.value)
    elif isinstance(obj, (int, np.integer)):
        digest.update(f"<{type(obj).__name__} {int(obj)}>".encode())
    elif isinstance(obj, (float, np.floating)):
        digest.update(f"<{type(obj).__name__}>".encode() + struct.pack("<d", float(obj)))
    elif isinstance(obj, str):
        digest.update(f"<str {len(obj)}>".encode() + obj.encode("utf-8", "surrogatepass"))
    elif isinstance(obj, np.ndarray):
        if obj.dtype.hasobject:
            raise _Unkeyable("an object array")
        data = np.ascontiguousarray(obj)
        digest.update(f"<array {data.dtype.str} {data.shape}>".encode())
        digest.update(data.tobytes())
    elif is_dataclass(obj) and not isinstance(obj, type):
        names = [f.name for f in fields(obj)]
        digest.update(f"<{type(obj).__module__}.{type(obj).__qualname__} {names}>".encode())
        for name in names:
            _feed(digest, getattr(obj, name))
    elif isinstance(obj, (list, tuple)):
        _feed_sequence(digest, obj)
    elif isinstance(obj, dict):
        items = sorted(obj.items(), key=lambda kv: repr(kv[0]))
        digest.update(f"<dict {len(items)}>".encode())
        for key, value in items:
            _feed(digest, key)
            _feed(digest, value)
    else:
        raise _Unkeyable(f"an object of type {type(obj).__name__}")


def _feed_sequence(digest, seq) -> None:
    kind = "list" if isinstance(seq, list) else "tuple"
    if seq and all(type(v) is float for v in seq):  # a decision vector read from JSON: one pass
        digest.update(f"<{kind} of float {len(seq)}>".encode() + np.asarray(seq, dtype="<f8").tobytes())
        return
    digest.update(f"<{kind} {len(seq)}>".encode())
    for v in seq:
        _feed(digest, v)


def content_digest(*parts) -> str:
    """SHA-256 (hex) of an exact, typed image of ``parts``.

    Parameters
    ----------
    *parts : object
        Dataclasses (by type and every field), NumPy arrays (dtype, shape, raw bytes), floats
        (their IEEE bits), ints, strings, booleans, None, enums and lists, tuples and dicts of
        these.

    Raises
    ------
    TypeError
        Some part has no exact image (e.g. a function or an object array).
    """
    digest = hashlib.sha256()
    _feed(digest, parts)
    return digest.hexdigest()


class VerdictMemo:
    """The verdicts of one run, by content key (least recently used dropped past ``capacity``).

    Parameters
    ----------
    capacity : int, optional
        The most verdicts held at once (default 4096; a verdict dropped is recomputed when met again).

    Attributes
    ----------
    hits, misses : int
        Lookups answered from the memo, and computed.
    """

    def __init__(self, capacity: int = 4096):
        self.capacity = int(capacity)
        self.hits = 0
        self.misses = 0
        self._entries: OrderedDict[Hashable, object] = OrderedDict()

    def get(self, key: Hashable, compute: Callable[[], object]):
        """The value held for ``key``, else ``compute()`` (then held; an exception is not held).

        ``key`` names the computation ``compute`` by content (e.g. a :func:`content_digest`)."""
        if key in self._entries:
            self._entries.move_to_end(key)
            self.hits += 1
            return self._entries[key]
        value = compute()
        self.misses += 1
        self._entries[key] = value
        while len(self._entries) > self.capacity:
            self._entries.popitem(last=False)
        return value

    def __len__(self) -> int:
        return len(self._entries)


_ACTIVE: contextvars.ContextVar[VerdictMemo | None] = contextvars.ContextVar("netbarrier_verdict_memo",
                                                                             default=None)


@contextlib.contextmanager
def verdict_memo(capacity: int = 4096):
    """Open the run's verdict memo for the ``with`` block and yield it (an open one is reused).

    Parameters
    ----------
    capacity : int, optional
        The capacity of a memo opened here (default 4096; ignored when one is open already).
    """
    active = _ACTIVE.get()
    if active is not None:
        yield active
        return
    memo = VerdictMemo(capacity)
    token = _ACTIVE.set(memo)
    try:
        yield memo
    finally:
        _ACTIVE.reset(token)


def active_memo() -> VerdictMemo | None:
    """The verdict memo open in this context, or None."""
    return _ACTIVE.get()


def remembered(function: Callable, *args, **kwargs):
    """``function(*args, **kwargs)``, through the open verdict memo.

    The key is :func:`content_digest` of the function's module and qualified name and every
    argument, so only a call with the same content is answered from the memo.  Without an open
    memo (:func:`verdict_memo`), or when an argument has no exact image, the function is
    simply called.  ``function`` must be a pure function of its arguments (the memo holds
    what it returned; callers must not change it).

    Parameters
    ----------
    function : callable
        The computation, e.g. :func:`netbarrier.certificates.barrier.revalidate_local_barrier`.
    *args, **kwargs
        Its arguments.
    """
    memo = _ACTIVE.get()
    if memo is None:
        return function(*args, **kwargs)
    try:
        key = content_digest(getattr(function, "__module__", None), getattr(function, "__qualname__", None),
                             args, kwargs)
    except _Unkeyable:
        return function(*args, **kwargs)
    return memo.get((function, key), lambda: function(*args, **kwargs))  # the function held: no id reuse
