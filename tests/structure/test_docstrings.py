"""Every public definition of ``netbarrier`` has an informative numpydoc docstring.

The rule, checked over every module of ``src/netbarrier`` (found with :mod:`pkgutil`, imported
with :mod:`importlib`):

* **What is checked.**  Every public module (no path component with a leading underscore),
  every public (no leading underscore) module-level function and class *defined* in that module
  (``obj.__module__`` is the module: a re-export is checked where it is defined), and every
  public method, ``classmethod``, ``staticmethod`` and ``property`` defined in the body of such
  a class.  Dunder methods are private by this rule, except that a hand-written ``__init__``'s
  parameters count as the class's parameters (below).
* **A docstring.**  Each of them has a non-empty docstring.  A method that overrides a
  documented method of a base class may inherit its docstring (:func:`inspect.getdoc`): the
  contract is documented once, where it is defined.
* **Parameters.**  A function or method with parameters (``self`` and ``cls`` do not count;
  ``*args`` and ``**kwargs`` do) either has a numpydoc ``Parameters`` section whose entries list
  every parameter (``name : type`` lines; ``a, b : float`` lists two), or, for a short
  docstring without that section, names every parameter as a word in its text
  (``"... of the polynomial ``p`` over ``variables`` ..."``).  A ``Parameters`` section that
  exists must be complete: it claims to be the list.
* **Classes.**  A dataclass or named tuple documents each public field, either by naming it in
  the class docstring (an ``Attributes`` or ``Parameters`` section, or the text) or by a
  comment on the field's line or the line above it in the class body (a comment table).  A
  class with a hand-written ``__init__`` names each of its parameters in the class docstring or
  in the ``__init__`` docstring.

The failures are reported all at once, one line per definition, so that the message is the
to-do list.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import pkgutil
import re

import netbarrier

def _modules():
    yield netbarrier
    for info in pkgutil.walk_packages(netbarrier.__path__, prefix="netbarrier."):
        if any(part.startswith("_") for part in info.name.split(".")):
            continue
        yield importlib.import_module(info.name)


def _sections(doc: str) -> dict[str, str]:
    """Numpydoc sections of ``doc``: title to body (the text up to the next title)."""
    lines = doc.splitlines()
    out: dict[str, list[str]] = {}
    current = None
    i = 0
    while i < len(lines):
        line = lines[i]
        nxt = lines[i + 1] if i + 1 < len(lines) else ""
        if line.strip() and re.fullmatch(r"\s*-{3,}\s*", nxt) and re.fullmatch(r"\s*[A-Z][A-Za-z ]+\s*", line):
            current = line.strip()
            out[current] = []
            i += 2
            continue
        if current is not None:
            out[current].append(line)
        i += 1
    return {k: "\n".join(v) for k, v in out.items()}


def _section_entries(body: str) -> set[str]:
    """Names listed by a numpydoc Parameters-style section (``a, b : type`` or ``*args``)."""
    names: set[str] = set()
    lines = [ln for ln in body.splitlines() if ln.strip()]
    if not lines:
        return names
    indent = min(len(ln) - len(ln.lstrip()) for ln in lines)
    for ln in lines:
        if len(ln) - len(ln.lstrip()) != indent:
            continue
        head = ln.strip().split(" : ")[0].rstrip(":")
        for name in head.split(","):
            name = name.strip().lstrip("*").strip("`")
            if name:
                names.add(name)
    return names


def _named(name: str, doc: str) -> bool:
    return re.search(rf"(?<![A-Za-z0-9_]){re.escape(name)}(?![A-Za-z0-9_])", doc) is not None


def _parameters(func) -> list[str]:
    try:
        sig = inspect.signature(func)
    except (TypeError, ValueError):
        return []
    return [p for p in sig.parameters if p not in ("self", "cls")]


def _check_parameters(label: str, func, doc: str, problems: list[str]) -> None:
    params = _parameters(func)
    if not params:
        return
    sections = _sections(doc)
    if "Parameters" in sections:
        listed = _section_entries(sections["Parameters"])
        if "Other Parameters" in sections:
            listed |= _section_entries(sections["Other Parameters"])
        missing = [p for p in params if p not in listed]
        if missing:
            problems.append(f"{label}: Parameters section does not list {missing}")
    else:
        missing = [p for p in params if not _named(p, doc)]
        if missing:
            problems.append(f"{label}: docstring names no {missing} (and has no Parameters section)")


def _commented_fields(cls) -> set[str]:
    """Fields with a comment on their line or on the line above, in the class body's source."""
    try:
        source = inspect.getsource(cls)
    except (OSError, TypeError):
        return set()
    lines = source.splitlines()
    out = set()
    for i, line in enumerate(lines):
        m = re.match(r"\s+([A-Za-z_][A-Za-z0-9_]*)\s*:", line)
        if not m:
            continue
        above = lines[i - 1].strip() if i else ""
        if "#" in line.split(":", 1)[1] or above.startswith("#"):
            out.add(m.group(1))
    return out


def _check_class(label: str, cls, problems: list[str]) -> None:
    doc = inspect.getdoc(cls) or ""
    own_doc = cls.__dict__.get("__doc__")
    if dataclasses.is_dataclass(cls) and own_doc and own_doc.startswith(f"{cls.__name__}("):
        own_doc = None  # the signature @dataclass writes where the class has no docstring
    if not (own_doc and own_doc.strip()):
        problems.append(f"{label}: class has no docstring")
        return
    fields: list[str] = []
    if dataclasses.is_dataclass(cls):
        fields = [f.name for f in dataclasses.fields(cls)]
    elif issubclass(cls, tuple) and hasattr(cls, "_fields"):
        fields = list(cls._fields)
    if fields:
        commented = _commented_fields(cls)
        missing = [f for f in fields if not f.startswith("_") and not _named(f, doc) and f not in commented]
        if missing:
            problems.append(f"{label}: fields not documented (docstring or comment): {missing}")
    elif "__init__" in cls.__dict__ and inspect.isfunction(cls.__dict__["__init__"]):
        init = cls.__dict__["__init__"]
        both = doc + "\n" + (inspect.getdoc(init) or "")
        missing = [p for p in _parameters(init) if not _named(p, both)]
        if missing:
            problems.append(f"{label}: __init__ parameters not named in the class docstring: {missing}")


def _method_function(obj):
    if isinstance(obj, (staticmethod, classmethod)):
        return obj.__func__
    if isinstance(obj, property):
        return obj.fget
    if inspect.isfunction(obj):
        return obj
    return None


def _method_doc(cls, name: str, raw) -> str:
    doc = raw.__doc__ if isinstance(raw, property) else getattr(_method_function(raw), "__doc__", None)
    if doc and doc.strip():
        return inspect.cleandoc(doc)
    for base in cls.__mro__[1:]:
        if name in base.__dict__:
            inherited = base.__dict__[name]
            fn = inherited if isinstance(inherited, property) else _method_function(inherited)
            if fn is not None and fn.__doc__ and fn.__doc__.strip():
                return inspect.cleandoc(fn.__doc__)
    return ""


def _problems() -> tuple[list[str], int]:
    problems: list[str] = []
    checked = 0
    for module in _modules():
        checked += 1
        if not (module.__doc__ and module.__doc__.strip()):
            problems.append(f"{module.__name__}: module has no docstring")
        for name, obj in sorted(vars(module).items()):
            if name.startswith("_"):
                continue
            label = f"{module.__name__}.{name}"
            if inspect.isclass(obj):
                if obj.__module__ != module.__name__:
                    continue
                checked += 1
                _check_class(label, obj, problems)
                for mname, raw in sorted(obj.__dict__.items()):
                    if mname.startswith("_"):
                        continue
                    fn = _method_function(raw)
                    if fn is None or getattr(fn, "__qualname__", "").split(".")[0] != obj.__qualname__.split(".")[0]:
                        continue
                    checked += 1
                    mdoc = _method_doc(obj, mname, raw)
                    if not mdoc:
                        problems.append(f"{label}.{mname}: method has no docstring")
                    elif not isinstance(raw, property):
                        _check_parameters(f"{label}.{mname}", fn, mdoc, problems)
                continue
            fn = inspect.unwrap(obj) if callable(obj) else None
            if not inspect.isfunction(fn) or getattr(obj, "__module__", None) != module.__name__:
                continue
            checked += 1
            doc = inspect.getdoc(obj) or ""
            if not doc.strip():
                problems.append(f"{label}: function has no docstring")
                continue
            _check_parameters(label, fn, doc, problems)
    return problems, checked


def test_every_public_definition_has_a_numpydoc_docstring():
    problems, checked = _problems()
    assert checked > 100, checked
    assert not problems, f"{len(problems)} of {checked} public definitions:\n" + "\n".join(problems)


def test_the_checker_sees_a_missing_parameter():
    def documented(a, b):
        """Sum of ``a`` and ``b``."""

    def half(a, b):
        """Twice ``a``."""

    def sectioned(a, b):
        """Sum.

        Parameters
        ----------
        a : float
            The first.
        """

    out: list[str] = []
    _check_parameters("documented", documented, inspect.getdoc(documented), out)
    assert out == []
    _check_parameters("half", half, inspect.getdoc(half), out)
    _check_parameters("sectioned", sectioned, inspect.getdoc(sectioned), out)
    assert out == [
        "half: docstring names no ['b'] (and has no Parameters section)",
        "sectioned: Parameters section does not list ['b']",
    ]
