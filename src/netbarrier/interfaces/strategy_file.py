"""A grid strategy written as a controller (SPEC 6.5): ``strategy.json`` beside ``controller.toml``.

``controller.toml`` is the header (comments with the certified bounds, never read back as truth)::

    [controller]
    format = 1
    name = "strategy"
    model = "scalar_input"
    kind = "table"
    table = "strategy.json"

``strategy.json`` holds one entry per distinct subsystem (type and parameters)::

    {"format": 1, "model": ..., "horizon": T, "domain": "strict",
     "subsystems": [{"type": ..., "parameters": {...},
                     "partition": [[cut, ...] per grid coordinate],   # the grid the table was certified on
                     "observed": ["x_hat", ...],                        # what the law looks up
                     "inputs": [[u, ...], ...],                         # U_f: the values the table uses
                     "table": [[index into inputs per observed cell] per step],
                     "outside": [u, ...]}]}                             # applied outside X (never certified upon)

Reading (:func:`read_strategy_file`) checks everything against a *model*: the model's name, every
distinct subsystem present once, the partition a partition of that subsystem's grid domain keeping
its unsafe boxes whole, the observed coordinates the grid's, ``T`` rows of one index per observed
cell, every input finite and inside ``U``.  Every failure is a
:class:`~netbarrier.interfaces.model_file.ModelFileError` naming the file and the key (exit 2).  The
bound is never read: whoever uses the table recomputes it (:func:`~netbarrier.certificates.grid.strategy.certify_table_law`).
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .controller_file import CONTROLLER_FILE, controller_path
from .model_file import ModelFileError

__all__ = ["TABLE_FILE", "STRATEGY_FORMAT", "SavedStrategy", "is_table_controller", "write_strategy_files",
           "read_strategy_file"]

TABLE_FILE = "strategy.json"
STRATEGY_FORMAT = 1


@dataclass(frozen=True, eq=False)
class SavedStrategy:
    """A table law read from ``strategy.json`` and checked against a model.

    Attributes
    ----------
    path : str
        The table file.
    name : str
        The law's name (``controller.name`` of the header).
    laws : dict
        ``{(type, parameters): TableLaw}`` for every distinct subsystem of the model.
    partitions : dict
        ``{(type, parameters): edges}``: the grid partition (cut points per grid coordinate) of each.
    """

    path: str
    name: str
    laws: dict
    partitions: dict


def _header_text(model_name: str, name: str, header: str) -> str:
    lines = ["# " + line if line else "#" for line in header.splitlines()]
    lines += ([""] if lines else []) + ["[controller]", "format = 1", f'name = "{name}"', f'model = "{model_name}"',
                                        'kind = "table"', f'table = "{TABLE_FILE}"']
    return "\n".join(lines) + "\n"


def write_strategy_files(out, model, results: dict, name: str = "strategy", header: str = "") -> Path:
    """Write ``out/controller.toml`` (the header) and ``out/strategy.json`` (the tables) and return the table's path.

    ``results`` is ``{(type, parameters): StrategyResult}`` (each with its ``law``, ``edges`` and ``inputs``) for
    every distinct subsystem of ``model``; ``name`` is the law's name and ``header`` becomes comments of
    ``controller.toml``."""
    entries = []
    for (type_name, params), result in results.items():
        law = result.law
        inputs, index = np.unique(law.inputs.reshape(-1, law.inputs.shape[2]), axis=0, return_inverse=True)
        entries.append({"type": type_name, "parameters": {k: v for k, v in params},
                        "partition": [list(map(float, e)) for e in result.edges], "observed": list(result.observed),
                        "inputs": inputs.tolist(), "table": index.reshape(law.inputs.shape[:2]).tolist(),
                        "outside": [float(v) for v in law.outside]})
    document = {"format": STRATEGY_FORMAT, "model": model.name, "horizon": model.horizon,
                "domain": str(model.certificate.domain), "subsystems": entries}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / CONTROLLER_FILE).write_text(_header_text(model.name, name, header))
    path = out / TABLE_FILE
    path.write_text(json.dumps(document, separators=(",", ":")) + "\n")
    return path


def is_table_controller(path) -> bool:
    """Whether the controller at ``path`` (a directory or its ``controller.toml``) is a table law
    (``controller.kind = "table"``); False for anything else, the polynomial reader's to judge."""
    try:
        data = tomllib.loads(controller_path(path).read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False
    head = data.get("controller")
    return isinstance(head, dict) and head.get("kind") == "table"


def _fail(file, key, problem, expected):
    raise ModelFileError(file, key, problem, expected)


def _read_header(file: Path, model) -> tuple[str, Path]:
    data = tomllib.loads(file.read_text())
    head = data.get("controller")
    unknown = [k for k in data if k != "controller"]
    if unknown:
        _fail(str(file), unknown[0], "unknown key", "only a [controller] table in a table law's header")
    for key in head:
        if key not in ("format", "name", "model", "kind", "table"):
            _fail(str(file), f"controller.{key}", "unknown key", "one of format, name, model, kind, table")
    if head.get("format") != 1:
        _fail(str(file), "controller.format", f"is {head.get('format')!r}", "1")
    name = head.get("name")
    if not isinstance(name, str) or not name.isidentifier():
        _fail(str(file), "controller.name", f"is {name!r}", "an identifier string")
    if head.get("model", model.name) != model.name:
        _fail(str(file), "controller.model", f"is {head.get('model')!r}, but {model.path} is the model "
                                             f"{model.name!r}", "the name of the model the table was made for")
    table = head.get("table")
    if not isinstance(table, str) or Path(table).name != table:
        _fail(str(file), "controller.table", f"is {table!r}", f"a file name beside {CONTROLLER_FILE}")
    return name, file.parent / table


def _entry_law(file, key, entry, model, type_key):
    """``(TableLaw, edges)`` of one entry, checked against the distinct subsystem ``type_key``."""
    from ..certificates.grid.model import GridUnavailable
    from ..certificates.grid.strategy import constant_controller, partition_obstacle
    from ..certificates.grid.model import grid_model
    from ..models.table_law import TableLaw

    sub, est = model.subsystem(*type_key)
    allowed = {"type", "parameters", "partition", "observed", "inputs", "table", "outside"}
    for k in entry:
        if k not in allowed:
            _fail(file, f"{key}.{k}", "unknown key", ", ".join(sorted(allowed)))
    m = len(sub.inputs)
    lo, hi = np.asarray(sub.input_set.lower, float), np.asarray(sub.input_set.upper, float)
    inputs = entry.get("inputs")
    if not isinstance(inputs, list) or not inputs:
        _fail(file, f"{key}.inputs", f"is {inputs!r}"[:120], f"a non-empty list of input vectors of length {m}")
    for j, u in enumerate(inputs):
        ok = isinstance(u, list) and len(u) == m and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                         for v in u)
        if not ok or not np.all(np.isfinite(np.asarray(u, float))):
            _fail(file, f"{key}.inputs[{j}]", f"is {u!r}"[:120], f"{m} finite numbers ({', '.join(sub.inputs)})")
        u = np.asarray(u, float)
        if np.any(u < lo) or np.any(u > hi):
            _fail(file, f"{key}.inputs[{j}]", f"is {u.tolist()}, outside U = {lo.tolist()}..{hi.tolist()}",
                  "an input inside U")
    values = np.asarray(inputs, float)
    outside = entry.get("outside", (0.5 * (lo + hi)).tolist())
    if not (isinstance(outside, list) and len(outside) == m and all(isinstance(v, (int, float)) for v in outside)) \
            or np.any(np.asarray(outside, float) < lo) or np.any(np.asarray(outside, float) > hi):
        _fail(file, f"{key}.outside", f"is {outside!r}"[:120], f"{m} numbers inside U")
    try:
        gm = grid_model(sub, est, constant_controller(sub, est, values[0]))
    except GridUnavailable as exc:
        _fail(file, key, f"the grid does not apply to the model's type {type_key[0]!r} ({exc})", "a grid model")
    partition = entry.get("partition")
    if not isinstance(partition, list) or not all(isinstance(e, list) and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in e) for e in partition):
        _fail(file, f"{key}.partition", "is not a list of lists of numbers", "cut points per grid coordinate")
    why = partition_obstacle(gm, partition)
    if why is not None:
        _fail(file, f"{key}.partition", f"does not fit the model: {why}", "a partition of the grid domain of "
              f"({', '.join(gm.coordinates)})")
    n = gm.n
    names = list(gm.coordinates[:n] if gm.fully_observed else gm.coordinates[n:])
    if entry.get("observed") != names:
        _fail(file, f"{key}.observed", f"is {entry.get('observed')!r}", f"{names} (what the controller sees)")
    edges = [np.asarray(e, float) for e in partition]
    observed_edges = edges[:n] if gm.fully_observed else edges[n:]
    cells = int(np.prod([e.size - 1 for e in observed_edges]))
    table = entry.get("table")
    T = model.horizon
    if not isinstance(table, list) or len(table) != T:
        _fail(file, f"{key}.table", f"has {len(table) if isinstance(table, list) else 'no'} steps",
              f"T = {T} lists (one per step)")
    for k, step in enumerate(table):
        if not isinstance(step, list) or len(step) != cells or not all(
                isinstance(v, int) and not isinstance(v, bool) and 0 <= v < len(values) for v in step):
            _fail(file, f"{key}.table[{k}]", "is not one index per observed cell" if not isinstance(step, list) or
                  len(step) != cells else "has an index outside inputs",
                  f"{cells} integers in 0..{len(values) - 1} (the cells of {', '.join(names)} in C order)")
    law = TableLaw(tuple(observed_edges), values[np.asarray(table, np.int64)], np.asarray(outside, float))
    return law, tuple(tuple(float(v) for v in e) for e in edges)


def read_strategy_file(path, model) -> SavedStrategy:
    """Read the table law at ``path`` (a directory holding ``controller.toml`` with ``kind = "table"``, or that
    file) and check it against ``model`` (see the module doc); raises ModelFileError naming file and key."""
    header = controller_path(path)
    name, file = _read_header(header, model)
    try:
        data = json.loads(file.read_text())
    except FileNotFoundError:
        _fail(str(file), "", "file not found", f"the table named by {header}'s controller.table")
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        _fail(str(file), "", f"is not a JSON file ({exc})", "a strategy.json written by `netbarrier synthesize`")
    file = str(file)
    if not isinstance(data, dict):
        _fail(file, "", "is not a JSON object", "the object `synthesize` writes")
    if data.get("format") != STRATEGY_FORMAT:
        _fail(file, "format", f"is {data.get('format')!r}", str(STRATEGY_FORMAT))
    if data.get("model") != model.name:
        _fail(file, "model", f"is {data.get('model')!r}, but {model.path} is the model {model.name!r}",
              "the name of the model the table was made for")
    if data.get("horizon") != model.horizon:
        _fail(file, "horizon", f"is {data.get('horizon')!r}", f"the model's T = {model.horizon}")
    entries = data.get("subsystems")
    if not isinstance(entries, list):
        _fail(file, "subsystems", "is not a list", "one entry per distinct subsystem")
    laws, partitions = {}, {}
    keys = set(model.distinct_keys())
    for i, entry in enumerate(entries):
        key = f"subsystems[{i}]"
        if not isinstance(entry, dict):
            _fail(file, key, "is not an object", "an object with type, parameters, partition, table, ...")
        params = entry.get("parameters", {})
        type_key = (entry.get("type"), tuple(sorted(params.items())) if isinstance(params, dict) else None)
        match = next((k for k in keys if k[0] == type_key[0] and tuple(sorted(k[1])) == type_key[1]), None)
        if match is None or match in laws:
            _fail(file, f"{key}.type", f"names {type_key[0]!r} {params!r}, " + ("a second time" if match in laws
                  else "which is no distinct subsystem of the model"), "each distinct subsystem of the model once")
        laws[match], partitions[match] = _entry_law(file, key, entry, model, match)
    missing = [k for k in keys if k not in laws and model.subsystem(*k)[0].inputs]
    if missing:
        _fail(file, "subsystems", f"has no table for the model's type {missing[0][0]!r}", "one entry per distinct "
              "subsystem with inputs")
    return SavedStrategy(file, name, laws, partitions)
