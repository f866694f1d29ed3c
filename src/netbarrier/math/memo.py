"""A least-recently-used memo bounded by the bytes it holds.

The integer plans of compositions (:func:`netbarrier.math.compose.image_plan`) and of the
falsifier's monomial tables depend only on exponent matrices, so same-shaped problems share
them.  A plan of a degree-6 program is about 10 MB, so a memo bounded by a count of entries
could hold gigabytes; this one evicts the least recently used plans once their bytes (keys
included) pass ``budget_bytes``, and does not keep a plan larger than a quarter of it.

:func:`content_key` is the exact byte image such memos are keyed by when the inputs are whole
objects (polynomials, sets, options): equal images mean equal content, bit for bit.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Callable, Hashable

import numpy as np


def nbytes(value) -> int:
    """The bytes of the numpy arrays in ``value`` (nested tuples, lists and dataclass fields, compressed
    sparse matrices included)."""
    if isinstance(value, np.ndarray):
        return value.nbytes
    if isinstance(value, (bytes, bytearray)):
        return len(value)
    if all(isinstance(getattr(value, name, None), np.ndarray) for name in ("data", "indices", "indptr")):
        return value.data.nbytes + value.indices.nbytes + value.indptr.nbytes  # a compressed sparse matrix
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


# ------------------------------------------------------------ exact content keys
class Unkeyable(TypeError):
    """An object has no exact content image (:func:`content_key`): the caller computes afresh."""


def content_key(obj) -> bytes:
    """An exact, typed, prefix-free byte image of ``obj``: equal images mean equal content.

    Numbers by their exact bytes (a float by its IEEE-754 bits, so ``-0.0`` and ``0.0`` differ),
    strings by UTF-8, arrays by dtype, shape and raw bytes, scipy sparse matrices by format,
    shape, dtype and their index and data arrays, dataclasses by their qualified type name and
    every field, enums by type and value, tuples, lists, dicts and sets item by item.  A memo
    keyed by it returns a stored value only for the same content (two different matrices never
    share an image; the same matrix stored differently, e.g. with explicit zeros, may have two).

    Parameters
    ----------
    obj : object
        The content.

    Raises
    ------
    Unkeyable
        For an object of any other type (or an object array).
    """
    parts: list[bytes] = []
    _image(obj, parts)
    return b"".join(parts)


def _atom(parts: list, tag: bytes, payload: bytes) -> None:
    parts.append(tag + len(payload).to_bytes(8, "little") + payload)


def _image(obj, parts: list) -> None:
    """Append the image of ``obj`` to ``parts`` (see :func:`content_key`)."""
    import enum
    import struct
    from dataclasses import fields, is_dataclass

    if obj is None or isinstance(obj, (bool, np.bool_)):
        _atom(parts, b"N" if obj is None else b"?", b"" if obj is None else bytes([bool(obj)]))
    elif isinstance(obj, enum.Enum):
        _atom(parts, b"E", f"{type(obj).__module__}.{type(obj).__qualname__}".encode())
        _image(obj.value, parts)
    elif isinstance(obj, (int, np.integer)):
        _atom(parts, b"i", f"{type(obj).__name__} {int(obj)}".encode())
    elif isinstance(obj, (float, np.floating)):
        _atom(parts, b"f", type(obj).__name__.encode() + b" " + struct.pack("<d", float(obj)))
    elif isinstance(obj, str):
        _atom(parts, b"s", obj.encode("utf-8", "surrogatepass"))
    elif isinstance(obj, (bytes, bytearray)):
        _atom(parts, b"b", bytes(obj))
    elif isinstance(obj, np.ndarray):
        _array_image(obj, parts)
    elif _is_sparse(obj):
        _atom(parts, b"S", f"{obj.format} {obj.shape}".encode())
        for name in ("data", "indices", "indptr") if obj.format in ("csr", "csc") else ():
            _array_image(getattr(obj, name), parts)
        if obj.format not in ("csr", "csc"):
            raise Unkeyable(f"a sparse matrix of format {obj.format}")
    elif is_dataclass(obj) and not isinstance(obj, type):
        names = [f.name for f in fields(obj)]
        _atom(parts, b"D", f"{type(obj).__module__}.{type(obj).__qualname__} {names}".encode())
        for name in names:
            _image(getattr(obj, name), parts)
    elif isinstance(obj, (tuple, list)):
        _atom(parts, b"t" if isinstance(obj, tuple) else b"l", str(len(obj)).encode())
        for item in obj:
            _image(item, parts)
    elif isinstance(obj, (dict, set, frozenset)):
        items = obj.items() if isinstance(obj, dict) else ((item, None) for item in obj)
        images = sorted(content_key(k) + content_key(v) for k, v in items)
        _atom(parts, b"d" if isinstance(obj, dict) else b"{", str(len(images)).encode())
        parts.extend(images)
    else:
        raise Unkeyable(f"an object of type {type(obj).__name__} has no exact content image")


def _array_image(array: np.ndarray, parts: list) -> None:
    if array.dtype.hasobject:
        raise Unkeyable("an object array")
    data = np.ascontiguousarray(array)
    _atom(parts, b"A", f"{data.dtype.str} {data.shape}".encode())
    _atom(parts, b"a", data.tobytes())


def _is_sparse(obj) -> bool:
    import scipy.sparse as sp

    return sp.issparse(obj)
