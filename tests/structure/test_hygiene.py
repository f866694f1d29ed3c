"""The tests use the public API and write only into temporary directories (issue 12, item 9).

An AST scan of every ``tests/**/*.py`` (files are named by their base name):

* **private API**: ``from netbarrier... import _name``, ``netbarrier_module._name``,
  ``obj._name`` (any attribute with one leading underscore, except on ``self``/``cls`` and the
  public protocols ``_repr_html_``, ``_fields``, ``_asdict``, ``_replace``, ``_make`` and
  ``os._exit``) and ``monkeypatch.setattr(x, "_name", ...)``.  The uses that remain are listed
  in :data:`KNOWN_PRIVATE` (file, name) with what would replace them; the test fails on a new
  one *and* on a listed one that has gone, so the list only shrinks;
* **writes into tests/**: a ``write_text``, ``write_bytes``, ``mkdir``, ``touch`` or
  ``open(..., "w"/"a"/"x")`` on a path built from ``__file__`` (directly or through a name bound
  to such a path), which would leave files in the source tree.  Tests write into ``tmp_path``.
"""

from __future__ import annotations

import ast
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1]
PUBLIC_UNDERSCORE = {"_repr_html_", "_fields", "_asdict", "_replace", "_make", "_exit"}

# (test file, private name): why it is still used / what replaces it.
KNOWN_PRIVATE: dict[tuple[str, str], str] = {
    ("test_jobs_robustness.py", "_values_and_magnitudes"): "unit test of the falsifier's vectorised table",
    ("test_model_files.py", "_Parser"): "compares a parameter-bound parse with a direct parse of the parser",
    ("test_scale.py", "_sound"): "calls the sound composition of certify_approach on hand-made locals",
    ("test_soundness.py", "_sound"): "monkeypatches the sound composition to a wrong one",
    ("test_soundness.py", "_measurement_box"): "unit test of the paper measurement model's box",
    ("test_witness.py", "_classes"): "unit test of the witness's instance classes",
    ("test_witness.py", "_floor_sig"): "unit test of the statement's rounding",
    ("test_solvers.py", "_symmetric_from_lower"): "unit test of the MOSEK adapter's unpacking",
    ("test_grid_value.py", "_dual"): "the value iteration without its float padding, compared with the exact "
                                     "values and Storm's to 1e-9 relative (the public values are padded)",
    ("test_grid_value.py", "_rows_of"): "the abstraction's rows by the compiled kernel and by numpy, compared "
                                        "bit for bit (the public build takes one of them)",
    ("test_tube.py", "_raw"): "tampers with a tube's raw bounds to check that validate_tube catches it",
    ("test_tube_batch.py", "_raw"): "the closed loop and setup of a computed tube, whose moments it tampers with "
                                    "to check that check_moments catches it",
}


def _files():
    return sorted(p for p in TESTS.rglob("*.py") if p.name != Path(__file__).name and "__pycache__" not in p.parts)


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__") and name not in PUBLIC_UNDERSCORE


def private_uses(path: Path) -> list[tuple[str, int]]:
    """``(private name, line)`` of every reach into netbarrier's private API in ``path``."""
    tree = ast.parse(path.read_text(), str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "netbarrier":
            out += [(a.name, node.lineno) for a in node.names if _private(a.name)]
            out += [(part, node.lineno) for part in (node.module or "").split(".") if _private(part)]
        elif isinstance(node, ast.Import):
            out += [(part, node.lineno) for a in node.names if a.name.startswith("netbarrier")
                    for part in a.name.split(".") if _private(part)]
        elif isinstance(node, ast.Attribute) and _private(node.attr):
            if not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")):
                out.append((node.attr, node.lineno))
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "setattr":
            if len(node.args) >= 2 and isinstance(node.args[1], ast.Constant) and isinstance(node.args[1].value, str):
                if _private(node.args[1].value):
                    out.append((node.args[1].value, node.lineno))
    return out


PATH_METHODS = {"resolve", "absolute", "joinpath", "with_name", "with_suffix", "with_stem", "expanduser"}


def _pathy(node, names) -> bool:
    """Whether ``node`` is a path built from ``__file__`` (or from a name bound to one)."""
    if isinstance(node, ast.Name):
        return node.id == "__file__" or node.id in names
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Div):
        return _pathy(node.left, names)
    if isinstance(node, ast.Attribute) and node.attr in ("parent", "parents"):
        return _pathy(node.value, names)
    if isinstance(node, ast.Subscript):
        return _pathy(node.value, names)
    if isinstance(node, ast.Call):
        f = node.func
        if isinstance(f, ast.Attribute) and f.attr in PATH_METHODS:
            return _pathy(f.value, names)
        if ast.unparse(f) in ("Path", "pathlib.Path", "os.path.join", "os.path.dirname", "os.path.abspath"):
            return any(_pathy(a, names) for a in node.args)
    return False


def writes_into_tests(path: Path) -> list[int]:
    """Lines of ``path`` that write to a path built from ``__file__``."""
    tree = ast.parse(path.read_text(), str(path))
    derived: set[str] = set()
    for _ in range(3):  # names bound to __file__-based paths, and to paths built from those
        for node in ast.walk(tree):
            if isinstance(node, ast.Assign) and _pathy(node.value, derived):
                derived |= {t.id for t in node.targets if isinstance(t, ast.Name)}
    out = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        if isinstance(f, ast.Attribute) and f.attr in ("write_text", "write_bytes", "mkdir", "touch"):
            if _pathy(f.value, derived):
                out.append(node.lineno)
        elif isinstance(f, ast.Name) and f.id == "open" and node.args and _pathy(node.args[0], derived):
            modes = [a for a in node.args[1:2]] + [k.value for k in node.keywords if k.arg == "mode"]
            if any(isinstance(m, ast.Constant) and set(str(m.value)) & set("wax") for m in modes):
                out.append(node.lineno)
    return out


def test_no_test_reaches_private_api_beyond_the_known_list():
    found = {(p.name, name): line for p in _files() for name, line in private_uses(p)}
    new = [f"{f}:{line} uses the private {name}" for (f, name), line in sorted(found.items())
           if (f, name) not in KNOWN_PRIVATE]
    gone = [f"{f} no longer uses {name}: remove it from KNOWN_PRIVATE" for f, name in KNOWN_PRIVATE
            if (f, name) not in found]
    assert not new and not gone, "\n".join(new + gone)


def test_no_test_writes_into_the_tests_directory():
    problems = [f"{p.name}:{line} writes to a path built from __file__" for p in _files() for line in writes_into_tests(p)]
    assert not problems, "\n".join(problems)


def test_the_scans_see_what_they_look_for(tmp_path):
    sample = tmp_path / "sample.py"
    sample.write_text("from netbarrier.certificates.tube import _ldl, certify_tube\n"
                      "import netbarrier.certificates.tube as t\n"
                      "HERE = Path(__file__).parent\nOUT = HERE / 'out'\nTEXT = (HERE / 'a').read_text()\n"
                      "def test(monkeypatch, tmp_path):\n"
                      "    t._raw; self._x; monkeypatch.setattr(t, '_sound', 1)\n"
                      "    OUT.write_text('x'); (tmp_path / 'ok').write_text('y')\n"
                      "    open(HERE / 'f', 'w'); open(HERE / 'g')\n")
    assert sorted(private_uses(sample)) == [("_ldl", 1), ("_raw", 7), ("_sound", 7)]
    assert writes_into_tests(sample) == [8, 9]
