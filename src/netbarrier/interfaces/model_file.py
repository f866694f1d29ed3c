"""Model files (TOML) to :class:`Model` objects; every error names file, key and expectation.

The reference for every key (type and default) is the README section "Model file reference";
``examples/acc_platoon.toml`` is a complete example.
"""

from __future__ import annotations

from dataclasses import replace

import reprlib
from pathlib import Path

import numpy as np

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover
    import tomli as tomllib

from ..errors import ModelError, SOSProgramError
from ..enums import Approach, MeasurementModel
from ..models.model import Model, SimulationOptions
from ..options import AUTOMATIC_KINDS, CertificationOptions, OptionError
from ..models.network import Edge, chain_edges, grid_edges, ring_edges, star_edges, two_way_ring_edges
from ..models.noise import GaussianNoise, MomentTableNoise, UniformNoise
from ..math.sets import Box, BoxUnion, InitialPairs
from ..models.systems import (Subsystem, exact_estimator, hat, kalman_gain, luenberger, make_controller,
    make_estimator, place_observer_gain)
from ..solvers import BACKENDS
from .expressions import MAX_MAGNITUDE
from .functions import check_domain, parse_expression

REQUIRED = object()
TOP_KEYS = ("model", "types", "network", "certificate", "simulation")
TYPE_KEYS = ("states", "inputs", "internal_inputs", "process_noise", "measurement_noise", "parameters", "dynamics",
             "internal_output", "measurement", "sets", "noise", "estimator", "controllers", "unfed_inputs")
SET_KEYS = ("state", "input", "internal_input", "initial", "initial_estimate", "initial_error", "unsafe", "target")
TOPOLOGIES = ("chain", "ring", "two-way-ring", "star", "grid", "edges", "none")
SOLVERS = tuple(BACKENDS)  # certificate.solver: a known backend name (installed or not)

# Limits (README "Limits"): a file beyond them is refused before any work that could exhaust
# memory or time.  MAX_MAGNITUDE (1e12, from .expressions) bounds |x| of every number.
MAX_FILE_BYTES = 100 * 2**20    # a model file
MAX_HORIZON = 10_000            # model.horizon
MAX_INSTANCES = 1_000_000       # N: network.count, network.instances
MAX_DISTINCT = 10_000           # distinct (type, parameters) subsystems, each a local SOS problem
MAX_EDGES = 10_000_000          # network.edges
MAX_VARIABLES = 100             # names of one list (states, inputs, ...), and expressions of one list
MAX_NAME_LENGTH = 100           # instance names, network.prefix
MAX_LIST = 10_000               # any list of numbers, unsafe boxes, moment-table entries
MAX_RUNS = 10_000_000           # simulation.runs (and --runs)
MAX_SEED = 2**63 - 1            # seeds: 0 <= seed <= MAX_SEED (and --seed)
MAX_MEMORY_BUDGET_MB = 1e6      # simulation.memory_budget_mb

_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxdict, _REPR.maxstring, _REPR.maxother, _REPR.maxlong = 3, 8, 4, 60, 60, 40


def _show(value) -> str:
    """A short one-line repr of a user's value (deep, long or huge values are abbreviated)."""
    return _REPR.repr(value)


def _magnitude_ok(value) -> bool:
    """Finite and of magnitude <= MAX_MAGNITUDE (no float conversion: a huge TOML integer is fine to test)."""
    return abs(value) <= MAX_MAGNITUDE


class ModelFileError(ModelError):
    """A model file is malformed.  ``file``, ``key`` and ``expected`` say where and what.

    ``message`` says what is wrong; the error's text is one line
    ``"FILE: KEY: MESSAGE; expected EXPECTED"``."""

    def __init__(self, file: str, key: str, message: str, expected: str | None = None):
        self.file, self.key, self.expected = file, key, expected
        text = f"{file}: {key or '<top level>'}: {message}"
        if expected:
            text += f"; expected {expected}"
        super().__init__(text.replace("\r", "\\r").replace("\n", "\\n"))  # always one line


class _Reader:
    def __init__(self, file: str):
        self.file = file

    def fail(self, key, message, expected=None):
        raise ModelFileError(self.file, key, message, expected)

    def table(self, data, key, allowed):
        if not isinstance(data, dict):
            self.fail(key, f"is a {type(data).__name__}", "a table")
        unknown = [k for k in data if k not in allowed]
        if unknown:
            self.fail(f"{key}.{unknown[0]}" if key else unknown[0], "unknown key",
                      f"one of {', '.join(allowed)}")
        return data

    def get(self, data, name, key, kind, default=REQUIRED):
        path = f"{key}.{name}" if key else name
        if name not in data:
            if default is REQUIRED:
                self.fail(path, "is missing", _KIND_TEXT.get(kind, kind))
            return default
        return self.check(data[name], path, kind)

    def int_in(self, data, name, key, low, high, default=REQUIRED, what=None):
        """An integer ``low <= value <= high`` (``what`` describes the range in the message)."""
        value = self.get(data, name, key, "int", default)
        if name in data and not low <= value <= high:
            self.fail(f"{key}.{name}", f"is {value}", what or f"an integer in {low}..{high}")
        return value

    def check(self, value, path, kind):
        if kind == "str" and not isinstance(value, str):
            self.fail(path, f"is {_show(value)}", "a string")
        if kind == "int" and (isinstance(value, bool) or not isinstance(value, int)):
            self.fail(path, f"is {_show(value)}", "an integer")
        if kind == "number":
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not _magnitude_ok(value):
                self.fail(path, f"is {_show(value)}", f"a finite number of magnitude <= {MAX_MAGNITUDE:g}")
            value = float(value)
        if kind in ("names", "strings", "numbers", "matrix") and isinstance(value, list):
            limit = MAX_VARIABLES if kind in ("names", "strings") else MAX_LIST
            if len(value) > limit:
                self.fail(path, f"has {len(value)} entries", f"at most {limit}")
        if kind == "names":
            if not isinstance(value, list) or not all(isinstance(v, str) and v.isidentifier() and v.isascii()
                                                      for v in value):
                self.fail(path, f"is {_show(value)}", "a list of identifier strings (ASCII letters, digits, _)")
            if len(set(value)) != len(value):
                self.fail(path, f"repeats a name in {_show(value)}", "distinct names")
        if kind == "strings" and (not isinstance(value, list) or not all(isinstance(v, str) for v in value)):
            self.fail(path, f"is {_show(value)}", "a list of strings")
        if kind == "numbers":
            if not isinstance(value, list) or not all(
                    not isinstance(v, bool) and isinstance(v, (int, float)) and _magnitude_ok(v) for v in value):
                self.fail(path, f"is {_show(value)}", f"a list of finite numbers of magnitude <= {MAX_MAGNITUDE:g}")
            value = [float(v) for v in value]
        if kind == "matrix":
            if not isinstance(value, list) or not value or not all(isinstance(r, list) for r in value):
                self.fail(path, f"is {_show(value)}", "a matrix (list of rows of numbers)")
            rows = [self.check(r, f"{path}[{i}]", "numbers") for i, r in enumerate(value)]
            if len({len(r) for r in rows}) != 1:
                self.fail(path, "has rows of different lengths", "a rectangular matrix")
            value = rows
        return value


_KIND_TEXT = {"table-any": "a table", "str": "a string", "int": "an integer", "number": "a number", "names": "a list of names",
              "strings": "a list of strings", "numbers": "a list of numbers", "matrix": "a matrix"}


def load_model(path) -> Model:
    """Load and validate the model file at ``path`` (a ``.toml`` file; raises :class:`ModelFileError`)."""
    path = Path(path)
    name = str(path)
    if path.suffix != ".toml":
        raise ModelFileError(name, "", f"unsupported file extension {path.suffix or '(none)'!r}", "a .toml file")
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ModelFileError(name, "", f"has {size} bytes", f"a model file of at most {MAX_FILE_BYTES} bytes")
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ModelFileError(name, "", "file not found", "an existing model file") from None
    except OSError as exc:
        raise ModelFileError(name, "", f"cannot be read ({exc.strerror})", "a readable file") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ModelFileError(name, "", f"is not UTF-8 text (byte {exc.start})", "a UTF-8 TOML file") from None
    return loads_model(text, name)


def loads_model(text: str, file: str = "<string>") -> Model:
    """Parse and validate a model from TOML ``text``; ``file`` names it in error messages.

    The same checks as :func:`load_model` (size limit, TOML syntax, every key); raises
    :class:`ModelFileError`.
    """
    reader = _Reader(file)
    if len(text) > MAX_FILE_BYTES:
        reader.fail("", f"has {len(text)} characters", f"a model file of at most {MAX_FILE_BYTES} bytes")
    try:
        data = tomllib.loads(text)
    except RecursionError:  # tomllib recurses once per nested array or inline table
        raise ModelFileError(file, "", "arrays or inline tables are nested too deeply to parse",
                             "valid TOML nested a few levels deep") from None
    except tomllib.TOMLDecodeError as exc:
        line = getattr(exc, "lineno", None)
        where = f" (line {line}, column {getattr(exc, 'colno', '?')})" if line else ""
        msg = getattr(exc, "msg", str(exc))
        raise ModelFileError(file, "", f"TOML syntax error{where}: {msg}", "valid TOML") from None
    reader.table(data, "", TOP_KEYS)
    model = reader.table(reader.get(data, "model", "", "table-any"), "model", ("name", "horizon"))
    name = reader.get(model, "name", "model", "str")
    if not 0 < len(name) <= MAX_NAME_LENGTH or not name.isprintable():  # no NUL, no right-to-left override
        reader.fail("model.name", f"is {_show(name)}", f"1..{MAX_NAME_LENGTH} printable characters")
    horizon = reader.get(model, "horizon", "model", "int")
    if horizon <= 0:
        reader.fail("model.horizon", f"is {horizon}", "an integer >= 1")
    if horizon > MAX_HORIZON:
        reader.fail("model.horizon", f"is {horizon}", f"an integer <= {MAX_HORIZON} (the limit on T)")
    if "types" not in data:
        reader.fail("types", "is missing", "at least one [types.NAME] table")
    types = reader.table(data["types"], "types", tuple(data["types"]) if isinstance(data["types"], dict) else ())
    if not types:
        reader.fail("types", "is empty", "at least one [types.NAME] table")
    if "network" not in data:
        reader.fail("network", "is missing", "a [network] table")
    instances, edges = _network(reader, data["network"], types)
    distinct = len({(type_name, params) for _, type_name, params in instances})
    if distinct > MAX_DISTINCT:
        reader.fail("network", f"has {distinct} distinct (type, parameters) subsystems",
                    f"at most {MAX_DISTINCT} (each is a local SOS problem)")
    built = {}
    for _, type_name, params in instances:
        if (type_name, params) not in built:
            built[(type_name, params)] = _build_type(reader, type_name, types[type_name], dict(params))
    used = {type_name for _, type_name, _ in instances}
    for type_name in types:  # a type no instance uses is still checked (its sets, expressions, noise), then dropped
        if type_name not in used:
            _build_type(reader, type_name, types[type_name], {})
    certificate = _certificate(reader, data.get("certificate", {}), horizon)
    simulation = _simulation(reader, data.get("simulation", {}))
    exact_types = sorted({t for (t, _), (_, est, _) in built.items() if est.exact})
    if Approach.B in certificate.approaches and exact_types:
        reader.fail("certificate.approaches", f"approach B bounds the estimation error, but types {exact_types} "
                    f"are fully observed (estimator kind exact)", 'approaches = ["A"]')
    if Approach.B in certificate.approaches and certificate.measurement_model is MeasurementModel.PAPER:
        for (type_name, _), (sub, _, _) in built.items():
            if sub.measurement_noise_model.support() is None:
                reader.fail("certificate.measurement_model", f'"paper" needs bounded measurement noise, but '
                            f"types.{type_name}.noise.measurement is unbounded (its Y2 box would not hold every "
                            f"measurement)", '"error-bounded", or uniform measurement noise')
    model_obj = Model(name, file, tuple(instances), tuple(edges), certificate, simulation, built)
    if model_obj.reach is not None:
        if Approach.B in certificate.approaches:
            reader.fail("certificate.approaches", "approach B bounds the estimate alone, but a reach-avoid target "
                        "is a set of true states", 'approaches = ["A"]')
        model_obj = replace(model_obj, certificate=replace(certificate, reach=model_obj.reach))
    try:
        model_obj.network()
    except ModelError as exc:
        reader.fail("network", str(exc))
    return model_obj


def _network(reader, net, types):
    reader.table(net, "network", ("type", "count", "prefix", "instances", "topology", "connection", "grid",
                                  "center", "edges", "overrides", "random_parameters"))
    overrides = reader.table(net.get("overrides", {}), "network.overrides",
                             tuple(net.get("overrides", {})) if isinstance(net.get("overrides", {}), dict) else ())
    if "instances" in net:
        listed = net["instances"]
        if not isinstance(listed, list) or not listed:
            reader.fail("network.instances", f"is {_show(listed)}", "a non-empty list of {name, type, parameters} tables")
        if len(listed) > MAX_INSTANCES:
            reader.fail("network.instances", f"has {len(listed)} entries", f"at most {MAX_INSTANCES} (the limit on N)")
        instances = []
        for k, item in enumerate(listed):
            key = f"network.instances[{k}]"
            reader.table(item, key, ("name", "type", "parameters"))
            type_name = reader.get(item, "type", key, "str")
            if type_name not in types:
                reader.fail(f"{key}.type", f"unknown type {type_name!r}", f"one of {', '.join(types)}")
            params = _parameters(reader, item.get("parameters", {}), f"{key}.parameters")
            inst_name = reader.get(item, "name", key, "str")
            if not 0 < len(inst_name) <= MAX_NAME_LENGTH or not inst_name.isprintable():
                reader.fail(f"{key}.name", f"is {_show(inst_name)}", f"1..{MAX_NAME_LENGTH} printable characters")
            instances.append((inst_name, type_name, params))
    else:
        type_name = reader.get(net, "type", "network", "str")
        if type_name not in types:
            reader.fail("network.type", f"unknown type {type_name!r}", f"one of {', '.join(types)}")
        count = reader.get(net, "count", "network", "int")
        if count <= 0:
            reader.fail("network.count", f"is {count}", "an integer >= 1 (N = 0 is not a network)")
        if count > MAX_INSTANCES:
            reader.fail("network.count", f"is {count}", f"an integer <= {MAX_INSTANCES} (the limit on N)")
        prefix = reader.get(net, "prefix", "network", "str", "x")
        if len(prefix) > MAX_NAME_LENGTH - 7 or not prefix.isprintable():
            reader.fail("network.prefix", f"is {_show(prefix)}", f"at most {MAX_NAME_LENGTH - 7} printable characters")
        instances = [(f"{prefix}{k}", type_name, ()) for k in range(1, count + 1)]
    names = [n for n, _, _ in instances]
    seen = set()
    for n in names:
        if n in seen:
            reader.fail("network.instances", f"duplicate instance name {n!r}", "distinct names")
        seen.add(n)
    instances = _random_parameters(reader, net.get("random_parameters"), instances, types)
    for target, spec in overrides.items():
        if target not in seen:
            reader.fail(f"network.overrides.{target}", "unknown instance", "the name of an instance")
        reader.table(spec, f"network.overrides.{target}", ("parameters",))
        params = dict(_parameters(reader, spec.get("parameters", {}), f"network.overrides.{target}.parameters"))
        instances = [(n, t, tuple(sorted({**dict(p), **params}.items())) if n == target else p)
                     for n, t, p in instances]
    topology = reader.get(net, "topology", "network", "str", "chain")
    if topology not in TOPOLOGIES:
        reader.fail("network.topology", f"is {topology!r}", f"one of {', '.join(TOPOLOGIES)}")
    conn = reader.table(net.get("connection", {}), "network.connection", ("output", "input"))
    output = reader.get(conn, "output", "network.connection", "int", 0)
    input_ = reader.get(conn, "input", "network.connection", "int", 0)
    if topology == "chain":
        edges = chain_edges(names, output, input_)
    elif topology == "ring":
        edges = ring_edges(names, output, input_)
    elif topology == "two-way-ring":
        if len(names) < 3:
            reader.fail("network.topology", f"two-way-ring with {len(names)} instances", "at least 3 instances")
        edges = two_way_ring_edges(names, output)
    elif topology == "star":
        center = reader.get(net, "center", "network", "int", 0)
        if not 0 <= center < len(names):
            reader.fail("network.center", f"is {center}", f"an instance index in 0..{len(names) - 1}")
        edges = star_edges(names, center, output, input_)
    elif topology == "grid":
        grid = reader.table(net.get("grid", {}), "network.grid", ("rows", "cols"))
        rows = reader.int_in(grid, "rows", "network.grid", 1, MAX_INSTANCES)
        cols = reader.int_in(grid, "cols", "network.grid", 1, MAX_INSTANCES)
        if rows * cols != len(names):
            reader.fail("network.grid", f"{rows}x{cols} does not match {len(names)} instances", "rows * cols = N")
        edges = grid_edges(names, rows, cols, output)
    elif topology == "edges":
        listed = net.get("edges")
        if not isinstance(listed, list):
            reader.fail("network.edges", f"is {_show(listed)}", "a list of {source, target, output, input} tables")
        if len(listed) > MAX_EDGES:
            reader.fail("network.edges", f"has {len(listed)} entries", f"at most {MAX_EDGES}")
        edges = []
        for k, item in enumerate(listed):
            key = f"network.edges[{k}]"
            reader.table(item, key, ("source", "target", "output", "input"))
            src, dst = reader.get(item, "source", key, "str"), reader.get(item, "target", key, "str")
            for end, label in ((src, "source"), (dst, "target")):
                if end not in seen:
                    reader.fail(f"{key}.{label}", f"unknown instance {end!r}", "the name of an instance")
            if src == dst:
                reader.fail(f"{key}.target", f"is its source {src!r} (a self-loop)", "another instance (a subsystem's "
                            "feedback on itself belongs in its type's dynamics, not in an edge)")
            edges.append(Edge(src, dst, reader.get(item, "output", key, "int", 0), reader.get(item, "input", key, "int", 0)))
    else:
        edges = []
    return instances, edges


DISTRIBUTIONS = {"uniform": ("lower", "upper"), "normal": ("mean", "std")}


def _random_parameters(reader, spec, instances, types):
    """``[network.random_parameters]``: per-instance parameter values drawn from a seeded distribution.

    ``seed`` (an integer) and, per parameter, ``{distribution = "uniform", lower, upper}`` or
    ``{distribution = "normal", mean, std}``.  Parameters are drawn in name order, one value per
    instance in instance order, from ``numpy.random.default_rng(seed)``; overrides apply after.
    """
    if spec is None:
        return instances
    key = "network.random_parameters"
    reader.table(spec, key, tuple(spec) if isinstance(spec, dict) else ())
    seed = reader.int_in(spec, "seed", key, 0, MAX_SEED, what=f"an integer in 0..{MAX_SEED} (0 <= seed < 2^63)")
    rng = np.random.default_rng(seed)
    draws = {}
    for name in sorted(n for n in spec if n != "seed"):
        pkey = f"{key}.{name}"
        item = reader.table(spec[name], pkey, ("distribution",) + tuple(v for vs in DISTRIBUTIONS.values() for v in vs))
        kind = reader.get(item, "distribution", pkey, "str")
        if kind not in DISTRIBUTIONS:
            reader.fail(f"{pkey}.distribution", f"is {kind!r}", f"one of {', '.join(DISTRIBUTIONS)}")
        a, b = (reader.get(item, f, pkey, "number") for f in DISTRIBUTIONS[kind])
        if kind == "uniform" and a > b:
            reader.fail(pkey, f"lower {a} > upper {b}", "lower <= upper")
        if kind == "normal" and b < 0:
            reader.fail(f"{pkey}.std", f"is {b}", "a standard deviation >= 0")
        for type_name in {t for _, t, _ in instances}:
            declared = types[type_name].get("parameters", {}) if isinstance(types[type_name], dict) else {}
            if not isinstance(declared, dict):
                reader.fail(f"types.{type_name}.parameters", f"is {_show(declared)}", "a table of name = number")
            if name not in declared:
                reader.fail(pkey, f"type {type_name!r} does not declare the parameter {name!r}",
                            f"a parameter declared in types.{type_name}.parameters")
        values = rng.uniform(a, b, len(instances)) if kind == "uniform" else rng.normal(a, b, len(instances))
        draws[name] = [float(v) for v in values]
    return [(n, t, tuple(sorted({**dict(p), **{name: draws[name][k] for name in draws}}.items())))
            for k, (n, t, p) in enumerate(instances)]


def _parameters(reader, params, key) -> tuple:
    if not isinstance(params, dict):
        reader.fail(key, f"is {_show(params)}", "a table of name = number")
    return tuple(sorted((name, reader.check(v, f"{key}.{name}", "number")) for name, v in params.items()))


def _box(reader, spec, key, names) -> Box:
    reader.table(spec, key, ("lower", "upper"))
    lower = reader.get(spec, "lower", key, "numbers")
    upper = reader.get(spec, "upper", key, "numbers")
    for label, values in (("lower", lower), ("upper", upper)):
        if len(values) != len(names):
            reader.fail(f"{key}.{label}", f"has {len(values)} entries", f"{len(names)} (one per {', '.join(names)})")
    bad = [n for n, lo, hi in zip(names, lower, upper) if lo > hi]
    if bad:
        reader.fail(key, f"is empty or inverted: lower > upper for {', '.join(bad)}", "lower <= upper")
    return Box(tuple(names), lower, upper)


def _numbers_or_parameters(reader, spec, name, key, params):
    """A list of numbers, where an entry may also name a parameter of the type."""
    values = reader.get(spec, name, key, "table-any")
    if isinstance(values, list):
        resolved = []
        for k, v in enumerate(values):
            if isinstance(v, str):
                if v not in params:
                    reader.fail(f"{key}.{name}[{k}]", f"unknown parameter {v!r}",
                                f"a number or one of the parameters {', '.join(params) or '(none declared)'}")
                v = params[v]
            resolved.append(v)
        values = resolved
    return reader.check(values, f"{key}.{name}", "numbers")


NOISE_KEYS = {"gaussian": ("mean", "std", "covariance"), "uniform": ("lower", "upper"), "moments": ("moments",)}
"""The keys of each noise kind (besides ``kind``): a key of another kind is refused, never ignored."""


def _noise(reader, spec, key, dim, params=None):
    reader.table(spec, key, ("kind", "mean", "std", "covariance", "lower", "upper", "moments"))
    kind = reader.get(spec, "kind", key, "str")
    if kind in NOISE_KEYS:
        foreign = [k for k in spec if k != "kind" and k not in NOISE_KEYS[kind]]
        if foreign:
            reader.fail(f"{key}.{foreign[0]}", f"is not a key of a {kind} noise",
                        f"only {', '.join(NOISE_KEYS[kind])} beside kind")
    if kind == "gaussian" and "std" in spec and "covariance" in spec:
        reader.fail(f"{key}.covariance", "is given together with std (two different noises)",
                    "either std (independent components) or covariance, not both")
    if kind == "gaussian":
        mean = reader.get(spec, "mean", key, "numbers", [0.0] * dim)
        if len(mean) != dim:
            reader.fail(f"{key}.mean", f"has {len(mean)} entries", f"{dim}")
        if "covariance" in spec:
            cov = reader.get(spec, "covariance", key, "matrix")
            if len(cov) != dim or len(cov[0]) != dim:
                reader.fail(f"{key}.covariance", f"is {len(cov)}x{len(cov[0])}", f"a {dim}x{dim} matrix")
            try:
                return GaussianNoise(mean, cov)
            except ModelError as exc:
                reader.fail(f"{key}.covariance", str(exc), "a symmetric positive semidefinite matrix")
        std = _numbers_or_parameters(reader, spec, "std", key, params or {})
        if len(std) != dim:
            reader.fail(f"{key}.std", f"has {len(std)} entries", f"{dim}")
        if any(s < 0 for s in std):
            reader.fail(f"{key}.std", f"is {std}", "standard deviations >= 0")
        try:
            return GaussianNoise.from_std(std, mean)
        except ModelError as exc:
            reader.fail(f"{key}.std", str(exc), "standard deviations >= 0")
    if kind == "uniform":
        box = _box(reader, {k: spec[k] for k in ("lower", "upper") if k in spec}, key,
                   [f"noise{j}" for j in range(dim)])
        try:
            return UniformNoise(box.lower, box.upper)
        except ModelError as exc:
            reader.fail(key, str(exc), "a box lower <= upper")
    if kind == "moments":
        table = spec.get("moments")
        if not isinstance(table, list):
            reader.fail(f"{key}.moments", f"is {_show(table)}", "a list of {index = [...], value = ...} tables")
        if len(table) > MAX_LIST:
            reader.fail(f"{key}.moments", f"has {len(table)} entries", f"at most {MAX_LIST}")
        entries = {}
        for k, item in enumerate(table):
            ikey = f"{key}.moments[{k}]"
            reader.table(item, ikey, ("index", "value"))
            index = reader.get(item, "index", ikey, "numbers")
            if len(index) != dim or any(v != int(v) or v < 0 for v in index):
                reader.fail(f"{ikey}.index", f"is {index}", f"{dim} non-negative integers")
            entries[tuple(int(v) for v in index)] = reader.get(item, "value", ikey, "number")
        try:
            return MomentTableNoise(entries, dim)
        except ModelError as exc:
            reader.fail(f"{key}.moments", str(exc), "a consistent moment table")
    reader.fail(f"{key}.kind", f"is {kind!r}", "one of gaussian, uniform, moments")


def _build_type(reader, type_name, spec, overrides):
    key = f"types.{type_name}"
    reader.table(spec, key, TYPE_KEYS)
    states = reader.get(spec, "states", key, "names")
    inputs = reader.get(spec, "inputs", key, "names")
    internal = reader.get(spec, "internal_inputs", key, "names", [])
    s1 = reader.get(spec, "process_noise", key, "names", [])
    s2 = reader.get(spec, "measurement_noise", key, "names", [])
    if not states:
        reader.fail(f"{key}.states", "is empty", "at least one state")
    all_names = states + inputs + internal + s1 + s2
    if len(all_names) > MAX_VARIABLES:
        reader.fail(key, f"declares {len(all_names)} variables", f"at most {MAX_VARIABLES} (states, inputs, internal "
                    "inputs and noises together)")
    dup = sorted({n for n in all_names if all_names.count(n) > 1})
    if dup:
        reader.fail(key, f"variable names are used twice: {dup}", "distinct names across states, inputs, noises")
    params = dict(_parameters(reader, spec.get("parameters", {}), f"{key}.parameters"))
    unknown = [p for p in overrides if p not in params]
    if unknown:
        reader.fail(f"{key}.parameters", f"an instance overrides undeclared parameters {unknown}",
                    f"parameters declared in {key}.parameters")
    params.update(overrides)
    space = tuple(all_names)

    def exprs(name, count, allowed, label):
        texts = reader.get(spec, name, key, "strings")
        if count is not None and len(texts) != count:
            reader.fail(f"{key}.{name}", f"has {len(texts)} entries", f"{count} (one per {label})")
        out = []
        for k, text in enumerate(texts):
            try:
                out.append(parse_expression(text, allowed, params).embed(space))
            except ModelError as exc:
                reader.fail(f"{key}.{name}[{k}]", str(exc), f"an expression in {', '.join(allowed)}")
        return tuple(out)

    dynamics = exprs("dynamics", len(states), states + inputs + internal + s1, "state")
    h1 = exprs("internal_output", None, states, "internal output")
    raw_estimator = spec.get("estimator")
    exact = isinstance(raw_estimator, dict) and raw_estimator.get("kind") == "exact"
    h2 = () if exact and "measurement" not in spec else exprs("measurement", None, states + s2, "measurement")
    if exact and (h2 or s2):
        reader.fail(f"{key}.measurement", "a fully observed type (estimator kind exact) has no measurement",
                    "no measurement and no measurement_noise")
    sets = reader.table(reader.get(spec, "sets", key, "table-any"), f"{key}.sets", SET_KEYS)
    sk = f"{key}.sets"
    state_set = _box(reader, reader.get(sets, "state", sk, "table-any"), f"{sk}.state", states)
    input_set = _box(reader, reader.get(sets, "input", sk, "table-any"), f"{sk}.input", inputs)
    internal_set = _box(reader, reader.get(sets, "internal_input", sk, "table-any"), f"{sk}.internal_input",
                        internal) if internal else None
    if not internal and "internal_input" in sets:  # unused without internal inputs, but every box is validated
        raw = sets["internal_input"]
        given = raw.get("lower") if isinstance(raw, dict) else None
        _box(reader, raw, f"{sk}.internal_input",
             [f"internal_input[{k}]" for k in range(len(given) if isinstance(given, list) else 0)])
    initial = _box(reader, reader.get(sets, "initial", sk, "table-any"), f"{sk}.initial", states)
    unsafe_raw = reader.get(sets, "unsafe", sk, "table-any")
    unsafe_list = unsafe_raw if isinstance(unsafe_raw, list) else [unsafe_raw]
    if not unsafe_list:
        reader.fail(f"{sk}.unsafe", "is empty", "one box or a list of boxes")
    if len(unsafe_list) > MAX_LIST:
        reader.fail(f"{sk}.unsafe", f"has {len(unsafe_list)} boxes", f"at most {MAX_LIST}")
    unsafe = BoxUnion(tuple(_box(reader, b, f"{sk}.unsafe[{k}]", states) for k, b in enumerate(unsafe_list)))
    if not all(lo >= slo and hi <= shi for lo, hi, slo, shi in zip(initial.lower, initial.upper, state_set.lower,
                                                                  state_set.upper)):
        reader.fail(f"{sk}.initial", "X_a is not inside the state set X", "initial bounds within the state bounds")
    if unsafe.intersects(initial):
        reader.fail(f"{sk}.unsafe", "X_b intersects the initial set X_a", "unsafe boxes disjoint from X_a")
    target = None
    if "target" in sets:
        target_list = sets["target"] if isinstance(sets["target"], list) else [sets["target"]]
        if not target_list or len(target_list) > MAX_LIST:
            reader.fail(f"{sk}.target", f"has {len(target_list)} boxes", f"one box or a list of 1 to {MAX_LIST}")
        boxes = []
        for k, raw in enumerate(target_list):
            box = _box(reader, raw, f"{sk}.target[{k}]", states)
            if not all(lo >= slo and hi <= shi for lo, hi, slo, shi in zip(box.lower, box.upper, state_set.lower,
                                                                          state_set.upper)):
                reader.fail(f"{sk}.target[{k}]", "the target box is not inside the state set X",
                            "target bounds within the state bounds")
            if unsafe.intersects(box):
                reader.fail(f"{sk}.target[{k}]", "the target box meets the unsafe set X_b",
                            "target boxes disjoint from every unsafe box (closed boxes: no shared face)")
            boxes.append(box)
        target = BoxUnion(tuple(boxes))
    initial_estimate = _box(reader, sets["initial_estimate"], f"{sk}.initial_estimate", states) \
        if "initial_estimate" in sets else None
    if initial_estimate is not None and not all(lo >= slo and hi <= shi for lo, hi, slo, shi in zip(
            initial_estimate.lower, initial_estimate.upper, state_set.lower, state_set.upper)):
        reader.fail(f"{sk}.initial_estimate", "the initial-estimate box is not inside the state set X",
                    "bounds within the state bounds")
    initial_error = _box(reader, sets["initial_error"], f"{sk}.initial_error", states) \
        if "initial_error" in sets else None
    if initial_error is not None:
        try:
            InitialPairs(initial, initial_estimate or initial, initial_error)
        except SOSProgramError as exc:
            reader.fail(f"{sk}.initial_error", str(exc), "an error box that some pair of X_a x initial_estimate meets")
    unfed = None
    if "unfed_inputs" in spec:
        unfed = reader.get(spec, "unfed_inputs", key, "numbers")
        if len(unfed) != len(internal):
            reader.fail(f"{key}.unfed_inputs", f"has {len(unfed)} entries",
                        f"{len(internal)} (one per internal input {', '.join(internal) or '(none)'})")
    noise = reader.table(reader.get(spec, "noise", key, "table-any", {}), f"{key}.noise", ("process", "measurement"))
    zero = {"kind": "gaussian", "std": []}
    process = _noise(reader, noise.get("process", dict(zero, std=[0.0] * len(s1))), f"{key}.noise.process", len(s1),
                     params)
    measure = _noise(reader, noise.get("measurement", dict(zero, std=[0.0] * len(s2))), f"{key}.noise.measurement",
                     len(s2), params)
    if exact:
        for name in ("initial_estimate", "initial_error"):
            if name in sets:
                reader.fail(f"{sk}.{name}", "a fully observed type (estimator kind exact) starts with xh = x",
                            "no initial_estimate or initial_error for estimator kind exact")
        initial_error = Box(tuple(states), np.zeros(len(states)), np.zeros(len(states)))
    try:
        sub = Subsystem(type_name, tuple(states), tuple(inputs), tuple(internal), tuple(s1), tuple(s2), dynamics,
                        h1, h2, state_set, input_set, internal_set, initial, unsafe, process, measure,
                        initial_estimate, initial_error, None if unfed is None else tuple(unfed), target)
    except ModelError as exc:
        reader.fail(key, str(exc))
    boxes = _subsystem_boxes(sub)
    for name, exprs_, where in (("dynamics", dynamics, "X x U x W x the process noise's support"),
                                ("internal_output", h1, "X"),
                                ("measurement", h2, "X x the measurement noise's support")):
        for k, e in enumerate(exprs_):
            _domain(reader, e, boxes, f"{key}.{name}[{k}]", where)
    est = _estimator(reader, reader.get(spec, "estimator", key, "table-any"), f"{key}.estimator", sub, params)
    ctrls = {}
    raw_ctrls = reader.get(spec, "controllers", key, "table-any", {})
    if not isinstance(raw_ctrls, dict):
        reader.fail(f"{key}.controllers", f"is {_show(raw_ctrls)}", "a table of name = [law, ...]")
    allowed = tuple(hat(s) for s in states) + tuple(hat(w) for w in internal)
    for cname, texts in raw_ctrls.items():
        ckey = f"{key}.controllers.{cname}"
        texts = reader.check(texts, ckey, "strings")
        if len(texts) != len(inputs):
            reader.fail(ckey, f"has {len(texts)} laws", f"{len(inputs)} (one per input {', '.join(inputs)})")
        laws = []
        for k, text in enumerate(texts):
            try:
                laws.append(parse_expression(text, allowed, params).embed(est.space))
            except ModelError as exc:
                reader.fail(f"{ckey}[{k}]", str(exc), f"an expression in the estimates {', '.join(allowed)}")
            _domain(reader, laws[-1], _law_boxes(sub), f"{ckey}[{k}]", "X̂ x Ŵ (the state and internal-input sets)")
        try:
            ctrls[cname] = make_controller(sub, est, tuple(laws), cname)
        except (ValueError, ArithmeticError) as exc:
            reader.fail(ckey, str(exc), f"a polynomial in the estimates {', '.join(allowed)} per input")
    if not inputs and not ctrls:  # verification only: the empty law, under each approach's name
        ctrls = {name: make_controller(sub, est, (), name) for name in ("A", "B")}
    return sub, est, ctrls


def _noise_support(model, names):
    if isinstance(model, UniformNoise):
        return {n: (float(a), float(b)) for n, a, b in zip(names, model.lower, model.upper)}
    return {n: (-np.inf, np.inf) for n in names}


def _subsystem_boxes(sub) -> dict:
    """``name -> (lower, upper)`` of every variable of ``sub``: ``X``, ``U``, ``W`` and the noise supports."""
    boxes = {}
    for box in (sub.state_set, sub.input_set, sub.internal_input_set):
        if box is not None:
            boxes.update({n: (float(a), float(b)) for n, a, b in zip(box.variables, box.lower, box.upper)})
    boxes.update(_noise_support(sub.process_noise_model, sub.process_noise))
    boxes.update(_noise_support(sub.measurement_noise_model, sub.measurement_noise))
    return boxes


def _law_boxes(sub) -> dict:
    """The boxes of the estimates a law may read: ``X`` for ``xh``, ``W`` for ``wh``."""
    return {hat(n): v for n, v in _subsystem_boxes(sub).items() if n in sub.states + sub.internal_inputs}


def _domain(reader, expr, boxes, key, where):
    """Exit 2 (one line) when ``expr`` leaves a function's domain on the sets ``where`` names."""
    problem = check_domain(expr, boxes)
    if problem:
        ranges = ", ".join(f"{v} in [{boxes[v][0]:g}, {boxes[v][1]:g}]" for v in expr.used_variables() if v in boxes)
        reader.fail(key, f"{problem} on the set {ranges} ({where})", "an expression defined on the whole set")


def _estimator(reader, spec, key, sub, params):
    reader.table(spec, key, ("kind", "gain", "poles", "dynamics", "measurements"))
    kind = reader.get(spec, "kind", key, "str")
    if kind == "exact":
        extra = [k for k in spec if k != "kind"]
        if extra:
            reader.fail(f"{key}.{extra[0]}", "a fully observed type (estimator kind exact) has no estimator data",
                        "only kind = \"exact\"")
        return exact_estimator(sub)
    q = len(sub.measurement)
    measurements = tuple(reader.get(spec, "measurements", key, "names", [f"y{k + 1}" for k in range(q)]))
    if len(measurements) != q:
        reader.fail(f"{key}.measurements", f"has {len(measurements)} names", f"{q} (one per measurement)")
    try:
        if kind == "luenberger":
            gain = reader.get(spec, "gain", key, "matrix")
            if len(gain) != sub.n_states or len(gain[0]) != q:
                reader.fail(f"{key}.gain", f"is {len(gain)}x{len(gain[0])}",
                            f"a {sub.n_states}x{q} matrix (states x measurements)")
            return luenberger(sub, gain, measurements)
        if kind == "kalman":
            return luenberger(sub, kalman_gain(sub), measurements)
        if kind == "poles":
            poles = reader.get(spec, "poles", key, "numbers")
            if len(poles) != sub.n_states:
                reader.fail(f"{key}.poles", f"has {len(poles)} entries", f"{sub.n_states} (one per state)")
            return luenberger(sub, place_observer_gain(sub, poles), measurements)
        if kind == "polynomial":
            texts = reader.get(spec, "dynamics", key, "strings")
            from ..models.systems import estimator_space

            space = estimator_space(sub, measurements)
            if len(texts) != sub.n_states:
                reader.fail(f"{key}.dynamics", f"has {len(texts)} entries", f"{sub.n_states} (one per state)")
            polys = []
            for k, text in enumerate(texts):
                try:
                    polys.append(parse_expression(text, space, params))
                except ModelError as exc:
                    reader.fail(f"{key}.dynamics[{k}]", str(exc), f"an expression in {', '.join(space)}")
                boxes = dict(_law_boxes(sub))
                boxes.update({n: v for n, v in _subsystem_boxes(sub).items() if n in sub.inputs})
                _domain(reader, polys[-1], boxes, f"{key}.dynamics[{k}]", "X for the estimates, U, W; y unbounded")
            return make_estimator(sub, tuple(polys), measurements)
    except ModelFileError:
        raise
    except (ModelError, ValueError, ArithmeticError) as exc:
        reader.fail(key, f"cannot build the estimator: {exc}")
    reader.fail(f"{key}.kind", f"is {kind!r}", "one of luenberger, kalman, poles, polynomial, exact")


# the keys of [certificate] (the other options have no model-file key)
CERTIFICATE_KEYS = ("approaches", "degree", "multiplier_degree", "kappa", "rho_bound", "alpha", "domain", "epsilon",
                    "measurement_model", "solver", "rho", "input_bounds", "kinds", "solver_tolerance",
                    "solver_max_iterations", "grid_max_cells", "grid_time_budget_s", "time_budget_s",
                    "target_failure", "strategy_inputs")
# the TOML type of each key (the values are validated by CertificationOptions)
_CERTIFICATE_TYPES = {"approaches": "strings", "degree": "int", "multiplier_degree": "int", "rho_bound": "number",
                      "alpha": "number", "domain": "str", "epsilon": "number", "measurement_model": "str",
                      "solver": "str", "rho": "str", "kinds": "strings", "solver_tolerance": "number",
                      "solver_max_iterations": "int", "grid_max_cells": "int", "grid_time_budget_s": "number",
                      "time_budget_s": "number", "target_failure": "number",
                      "strategy_inputs": "int"}


def _certificate(reader, spec, horizon: int) -> CertificationOptions:
    key = "certificate"
    reader.table(spec, key, CERTIFICATE_KEYS)
    values = {name: reader.get(spec, name, key, kind) for name, kind in _CERTIFICATE_TYPES.items() if name in spec}
    if "kappa" in spec:
        values["kappa"] = tuple(reader.get(spec, "kappa", key, "numbers")) if isinstance(spec["kappa"], list) \
            else reader.get(spec, "kappa", key, "number")
    if "input_bounds" in spec:
        values["input_bounds"] = spec["input_bounds"]
    if "kinds" not in spec:  # SPEC 2.6: every kind that applies, cheapest first
        values.update(kinds=AUTOMATIC_KINDS, automatic_kinds=True)
    solver = values.get("solver")
    if solver is not None and solver not in SOLVERS:
        reader.fail(f"{key}.solver", f"is {_show(solver)}", f"one of {', '.join(SOLVERS)}")
    try:
        return CertificationOptions(horizon=horizon, **values)
    except OptionError as exc:
        reader.fail(f"{key}.{exc.field}", exc.shown, exc.expected)


def _simulation(reader, spec) -> SimulationOptions:
    key = "simulation"
    reader.table(spec, key, tuple(SimulationOptions.__dataclass_fields__))
    d = SimulationOptions()
    runs = reader.get(spec, "runs", key, "int", d.runs)
    if runs <= 0:
        reader.fail(f"{key}.runs", f"is {runs}", "an integer >= 1")
    if runs > MAX_RUNS:
        reader.fail(f"{key}.runs", f"is {runs}", f"an integer <= {MAX_RUNS}")
    seed = reader.int_in(spec, "seed", key, 0, MAX_SEED, d.seed, f"an integer in 0..{MAX_SEED} (0 <= seed < 2^63)")
    initial = reader.get(spec, "initial", key, "str", d.initial)
    if initial not in ("random", "corners"):
        reader.fail(f"{key}.initial", f"is {initial!r}", '"random" or "corners"')
    budget = reader.get(spec, "memory_budget_mb", key, "number", d.memory_budget_mb)
    if not 0 < budget <= MAX_MEMORY_BUDGET_MB:
        reader.fail(f"{key}.memory_budget_mb", f"is {budget}", f"a positive number <= {MAX_MEMORY_BUDGET_MB:g}")
    return SimulationOptions(runs, seed, initial, budget)

