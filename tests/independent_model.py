"""An independent reading of a model file and an independent condition checker (issue 11).

Nothing here imports ``netbarrier``.  The model side (dynamics, outputs, measurement,
controller, estimator, sets, noise) is read from the TOML text with ``tomllib`` and the
expression strings are evaluated by a tiny whitelisted ``ast`` evaluator on numpy arrays.
The barrier under test is given as plain arrays (variable names, exponent matrix,
coefficients) and evaluated here with numpy.  The expectation ``E[B(successor)]`` is a
tensor Gauss quadrature over the noise (Gauss-Hermite for Gaussian noise along the
eigen-directions of its covariance, Gauss-Legendre for uniform noise, one node for a
zero-variance direction) with enough nodes to be exact for the polynomial degree.

The conditions are those of SPEC 2.1 (sum form, ``u = l(xh, wh)`` substituted), as listed in
the table at the top of ``src/netbarrier/certificates.py``:

=========  ================================================  ===================================
A1 / B1    ``B - alpha |[h1(x); h1(xh)]|^2``                  everywhere (sampled on a large box)
A2 / B2    ``gamma - B``                                      ``I0`` / its projection on ``xh``
A3 / B3    ``B - lambda``                                     ``X_b,k x X`` / ``X_b,k`` grown by eps
exits      ``B - lambda`` (strict domain mode)                each half-space ``z_j >= hi``, ``<= lo``
inputs     ``B - lambda`` (input_bounds only)                 ``{l_j >= hi_j}``, ``{l_j <= lo_j}``
A4         ``kappa B + rho |[w; wh]|^2/(2p) + psi - E[B+]``   ``X x X x W x W``
B4         ``kappa B + rho |wh|^2/p + psi - E[B(xh+)]``       ``X x W x E_eps``, ``y2 = h2(xh+e, s2)``
=========  ================================================  ===================================

``I0 = {(x, xh) : x in X_a, xh in Xh_a, xh - x in E0}`` (SPEC 1; ``Xh_a`` = ``sets.initial_estimate``,
default ``X_a``; ``E0`` = ``sets.initial_error``, default unbounded).

Luenberger estimator (SPEC 1): ``xh+ = f(xh, u, wh, 0) + K (y2 - h2(xh, 0))`` (noise set to 0).
"""

from __future__ import annotations

import ast
import itertools
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.polynomial.hermite_e import hermegauss
from numpy.polynomial.legendre import leggauss

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover
    import tomli as tomllib

#: relative tolerance of every condition: a point fails when ``value < -TOL * (1 + scale)``
#: where ``scale`` is the sum of the absolute values of the terms that make up ``value``.
TOL = 1e-9

KNOWN_SET_KEYS = {"state", "input", "internal_input", "initial", "initial_estimate", "initial_error", "unsafe"}


class Unsupported(Exception):
    """A model feature this checker cannot reproduce independently (the test skips it by name)."""


def hat(name: str) -> str:
    return f"{name}_hat"


# ------------------------------------------------------------------ expressions
_BINARY = {ast.Add: np.add, ast.Sub: np.subtract, ast.Mult: np.multiply, ast.Div: np.divide}


class Expr:
    """A polynomial expression string (``^`` or ``**``, + - * /, names, numbers, parentheses)."""

    def __init__(self, text: str, variables, parameters):
        self.text = text
        self.variables = tuple(variables)
        self.parameters = {k: float(v) for k, v in parameters.items()}
        tree = ast.parse(text.replace("^", "**"), mode="eval")
        self.tree = tree.body
        self._check(self.tree)

    def _check(self, node):
        if isinstance(node, ast.BinOp):
            if type(node.op) not in _BINARY and not isinstance(node.op, ast.Pow):
                raise ValueError(f"operator {type(node.op).__name__} not allowed in {self.text!r}")
            self._check(node.left)
            if isinstance(node.op, ast.Pow):
                self._exponent(node.right)
            else:
                self._check(node.right)
            if isinstance(node.op, ast.Div) and self._degree(node.right, set(self.variables)) > 0:
                raise ValueError(f"division by a variable in {self.text!r}")
        elif isinstance(node, ast.UnaryOp):
            if not isinstance(node.op, (ast.UAdd, ast.USub)):
                raise ValueError(f"unary {type(node.op).__name__} not allowed in {self.text!r}")
            self._check(node.operand)
        elif isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
                raise ValueError(f"constant {node.value!r} not allowed in {self.text!r}")
        elif isinstance(node, ast.Name):
            if node.id not in self.variables and node.id not in self.parameters:
                raise ValueError(f"unknown name {node.id!r} in {self.text!r}")
        else:
            raise ValueError(f"{type(node).__name__} not allowed in {self.text!r}")

    def _exponent(self, node) -> int:
        if not isinstance(node, ast.Constant) or isinstance(node.value, bool) or \
                not isinstance(node.value, (int, float)) or node.value != int(node.value) or node.value < 0:
            raise ValueError(f"exponent must be a non-negative integer literal in {self.text!r}")
        return int(node.value)

    def __call__(self, env):
        return self._eval(self.tree, env)

    def _eval(self, node, env):
        if isinstance(node, ast.BinOp):
            left = self._eval(node.left, env)
            if isinstance(node.op, ast.Pow):
                return left ** self._exponent(node.right)
            return _BINARY[type(node.op)](left, self._eval(node.right, env))
        if isinstance(node, ast.UnaryOp):
            value = self._eval(node.operand, env)
            return -value if isinstance(node.op, ast.USub) else value
        if isinstance(node, ast.Constant):
            return float(node.value)
        if node.id in self.variables:  # a variable shadows a parameter of the same name
            return env[node.id]
        return self.parameters[node.id]

    def degree(self, names) -> int:
        """Total degree in ``names`` (the others are constants)."""
        return self._degree(self.tree, set(names))

    def _degree(self, node, names) -> int:
        if isinstance(node, ast.BinOp):
            if isinstance(node.op, ast.Pow):
                return self._degree(node.left, names) * self._exponent(node.right)
            left, right = self._degree(node.left, names), self._degree(node.right, names)
            if isinstance(node.op, ast.Mult):
                return left + right
            if isinstance(node.op, ast.Div):
                return left
            return max(left, right)
        if isinstance(node, ast.UnaryOp):
            return self._degree(node.operand, names)
        if isinstance(node, ast.Name):
            return 1 if node.id in names and node.id in self.variables else 0
        return 0


# ------------------------------------------------------------------ noise rules
def gauss_rule(spec: dict | None, dim: int, params: dict, nodes: int):
    """``(points (Q, dim), weights (Q,))`` of a tensor quadrature for the noise ``spec``."""
    if dim == 0:
        return np.zeros((1, 0)), np.ones(1)
    if spec is None:  # a type without this noise: zero noise (README)
        return np.zeros((1, dim)), np.ones(1)
    kind = spec.get("kind")

    def number(v):
        return float(params[v]) if isinstance(v, str) else float(v)

    if kind == "gaussian":
        mean = np.array([number(v) for v in spec.get("mean", [0.0] * dim)], dtype=float)
        if "covariance" in spec:
            cov = np.array([[number(v) for v in row] for row in spec["covariance"]], dtype=float)
        else:
            cov = np.diag(np.array([number(v) for v in spec["std"]], dtype=float) ** 2)
        lam, vec = np.linalg.eigh((cov + cov.T) / 2)
        lam = np.clip(lam, 0.0, None)
        t, w = hermegauss(nodes)
        w = w / math.sqrt(2 * math.pi)
        axes = [(t, w) if lam[k] > 0 else (np.zeros(1), np.ones(1)) for k in range(dim)]
        eta, weights = _tensor(axes)
        return mean + eta @ (vec * np.sqrt(lam)).T, weights
    if kind == "uniform":
        lo = np.array([number(v) for v in spec["lower"]], dtype=float)
        hi = np.array([number(v) for v in spec["upper"]], dtype=float)
        t, w = leggauss(nodes)
        axes = [((lo[k] + hi[k]) / 2 + (hi[k] - lo[k]) / 2 * t, w / 2) if hi[k] > lo[k]
                else (np.array([lo[k]]), np.ones(1)) for k in range(dim)]
        return _tensor(axes)
    raise Unsupported(f"noise kind {kind!r} (only gaussian and uniform are reproduced independently)")


def _tensor(axes):
    points = np.array(list(itertools.product(*[a[0] for a in axes])), dtype=float).reshape(-1, len(axes))
    weights = np.array([np.prod(c) for c in itertools.product(*[a[1] for a in axes])], dtype=float)
    return points, weights


def gauss_sample(spec: dict | None, dim: int, params: dict, count: int, rng) -> np.ndarray:
    """Monte Carlo draws of the noise (used only to sanity-check the quadrature)."""
    if dim == 0 or spec is None:
        return np.zeros((count, dim))
    number = (lambda v: float(params[v]) if isinstance(v, str) else float(v))
    if spec["kind"] == "gaussian":
        mean = np.array([number(v) for v in spec.get("mean", [0.0] * dim)])
        cov = (np.array([[number(v) for v in r] for r in spec["covariance"]]) if "covariance" in spec
               else np.diag(np.array([number(v) for v in spec["std"]]) ** 2))
        return rng.multivariate_normal(mean, cov, size=count)
    lo = np.array([number(v) for v in spec["lower"]])
    hi = np.array([number(v) for v in spec["upper"]])
    return rng.uniform(lo, hi, size=(count, dim))


# ------------------------------------------------------------------ the model
@dataclass
class Box:
    lower: np.ndarray
    upper: np.ndarray

    @classmethod
    def read(cls, spec):
        return cls(np.asarray(spec["lower"], dtype=float), np.asarray(spec["upper"], dtype=float))

    def grown(self, eps):
        return Box(self.lower - eps, self.upper + eps)


class ModelType:
    """One subsystem type of a model file, with one controller, read and evaluated independently."""

    def __init__(self, source, type_name: str, controller: str, overrides=None):
        """``source``: a model file's path or its TOML text (a ``str`` that contains a newline)."""
        if isinstance(source, str) and "\n" in source:
            self.doc = tomllib.loads(source)
        else:
            with open(source, "rb") as fh:
                self.doc = tomllib.load(fh)
        spec = self.doc["types"][type_name]
        self.type_name = type_name
        self.states = list(spec["states"])
        self.inputs = list(spec["inputs"])
        self.internal = list(spec.get("internal_inputs", []))
        self.s1 = list(spec.get("process_noise", []))
        self.s2 = list(spec.get("measurement_noise", []))
        params = dict(spec.get("parameters", {}))
        params.update(dict(overrides or {}))
        self.params = params
        self.f = [Expr(t, self.states + self.inputs + self.internal + self.s1, params) for t in spec["dynamics"]]
        self.h1 = [Expr(t, self.states, params) for t in spec.get("internal_output", [])]
        self.h2 = [Expr(t, self.states + self.s2, params) for t in spec.get("measurement", [])]
        sets = spec["sets"]
        unknown = set(sets) - KNOWN_SET_KEYS
        if unknown:  # e.g. a separate initial estimate set: A2's set would change; update this checker
            raise ValueError(f"the independent checker does not know the set keys {sorted(unknown)}")
        self.X = Box.read(sets["state"])
        self.U = Box.read(sets["input"])
        self.W = Box.read(sets["internal_input"]) if self.internal else Box(np.zeros(0), np.zeros(0))
        self.Xa = Box.read(sets["initial"])
        self.Xh_a = Box.read(sets["initial_estimate"]) if "initial_estimate" in sets else self.Xa
        self.E0 = Box.read(sets["initial_error"]) if "initial_error" in sets else \
            Box(np.full(len(self.states), -np.inf), np.full(len(self.states), np.inf))
        unsafe = sets["unsafe"]
        self.Xb = [Box.read(b) for b in (unsafe if isinstance(unsafe, list) else [unsafe])]
        noise = spec.get("noise", {})
        self.process_spec, self.measurement_spec = noise.get("process"), noise.get("measurement")
        est = spec["estimator"]
        self.estimator_kind = est["kind"]
        q = len(self.h2)
        self.measurement_names = list(est.get("measurements", [f"y{k + 1}" for k in range(q)]))
        if est["kind"] == "luenberger":
            self.K = np.asarray(est["gain"], dtype=float).reshape(len(self.states), q)
            self.fh = None
        elif est["kind"] == "polynomial":
            space = [hat(s) for s in self.states] + self.inputs + [hat(w) for w in self.internal] + \
                self.measurement_names
            self.fh = [Expr(t, space, params) for t in est["dynamics"]]
            self.K = None
        else:
            raise Unsupported(f"estimator kind {est['kind']!r} (its gain is computed by the library; "
                              "only 'luenberger' with a given gain and 'polynomial' are reproduced)")
        laws = spec.get("controllers", {})[controller]
        allowed = [hat(s) for s in self.states] + [hat(w) for w in self.internal]
        self.law = [Expr(t, allowed, params) for t in laws]
        self.certificate = dict(self.doc.get("certificate", {}))

    # ---- the initial pairs I0: the constraints decouple per component j into a polygon
    #      {a <= x_j <= b, c <= xh_j <= d, e <= xh_j - x_j <= f}
    def _component(self, j):
        return (self.Xa.lower[j], self.Xa.upper[j], self.Xh_a.lower[j], self.Xh_a.upper[j],
                self.E0.lower[j], self.E0.upper[j])

    def initial_polygon(self, j) -> np.ndarray:
        """Vertices ``(x_j, xh_j)`` of the component-``j`` polygon of ``I0``, in cyclic order."""
        a, b, c, d, e, f = self._component(j)
        lines = [(1, 0, a), (1, 0, b), (0, 1, c), (0, 1, d)]  # p*x + q*y = r
        lines += [(-1, 1, v) for v in (e, f) if np.isfinite(v)]
        verts = []
        for (p1, q1, r1), (p2, q2, r2) in itertools.combinations(lines, 2):
            det = p1 * q2 - p2 * q1
            if det == 0:
                continue
            x, y = (r1 * q2 - r2 * q1) / det, (p1 * r2 - p2 * r1) / det
            tol = 1e-12 * (1 + abs(x) + abs(y))
            if a - tol <= x <= b + tol and c - tol <= y <= d + tol and e - tol <= y - x <= f + tol:
                verts.append((x, y))
        verts = np.unique(np.round(np.array(verts), 14), axis=0)
        if verts.shape[0] == 0:
            raise ValueError(f"the initial set of pairs is empty in component {self.states[j]}")
        centre = verts.mean(axis=0)
        return verts[np.argsort(np.arctan2(verts[:, 1] - centre[1], verts[:, 0] - centre[0]))]

    def initial_estimate_box(self) -> Box:
        """The projection of ``I0`` on ``xh``."""
        lo = np.maximum(self.Xh_a.lower, self.Xa.lower + self.E0.lower)
        hi = np.minimum(self.Xh_a.upper, self.Xa.upper + self.E0.upper)
        return Box(lo, hi)

    def initial_pairs(self, rng, count: int) -> np.ndarray:
        """Points ``[x, xh]`` of ``I0``: inside, on the polygon edges and at all vertex combinations."""
        n = len(self.states)
        inside = np.zeros((count, 2 * n))
        for j in range(n):
            a, b, c, d, e, f = self._component(j)
            xlo, xhi = max(a, c - f), min(b, d - e)
            x = xlo + (xhi - xlo) * rng.random(count)
            ylo, yhi = np.maximum(c, x + e), np.minimum(d, x + f)
            inside[:, j], inside[:, n + j] = x, ylo + (yhi - ylo) * rng.random(count)
        edges = inside[: count // 5].copy()
        polys = [self.initial_polygon(j) for j in range(n)]
        for k in range(edges.shape[0]):
            for j in rng.choice(n, size=rng.integers(1, n + 1), replace=False):
                verts = polys[j]
                i = rng.integers(verts.shape[0])
                t = rng.random()
                edges[k, j], edges[k, n + j] = (1 - t) * verts[i] + t * verts[(i + 1) % verts.shape[0]]
        combos = list(itertools.islice(itertools.product(*[range(v.shape[0]) for v in polys]), 4096))
        vertices = np.array([[polys[j][i[j]][0] for j in range(n)] + [polys[j][i[j]][1] for j in range(n)]
                             for i in combos])
        return np.vstack([inside, edges, vertices])

    # ---- closed loop, vectorised over any broadcastable arrays
    def control(self, xh, wh):
        env = {hat(s): xh[k] for k, s in enumerate(self.states)}
        env.update({hat(w): wh[k] for k, w in enumerate(self.internal)})
        return [self.law[j](env) for j in range(len(self.inputs))]

    def true_next(self, x, u, w, s1):
        env = dict(zip(self.states, x))
        env.update(zip(self.inputs, u))
        env.update(zip(self.internal, w))
        env.update(zip(self.s1, s1))
        return [f(env) for f in self.f]

    def measure(self, x, s2):
        env = dict(zip(self.states, x))
        env.update(zip(self.s2, s2))
        return [h(env) for h in self.h2]

    def internal_output(self, x):
        env = dict(zip(self.states, x))
        return [h(env) for h in self.h1]

    def estimate_next(self, xh, u, wh, y2):
        if self.fh is not None:
            env = {hat(s): xh[k] for k, s in enumerate(self.states)}
            env.update(zip(self.inputs, u))
            env.update({hat(w): wh[k] for k, w in enumerate(self.internal)})
            env.update(zip(self.measurement_names, y2))
            return [f(env) for f in self.fh]
        zeros1 = [0.0] * len(self.s1)
        predicted = self.true_next(xh, u, wh, zeros1)         # f(xh, u, wh, 0)
        innovation = [y - h for y, h in zip(y2, self.measure(xh, [0.0] * len(self.s2)))]  # y2 - h2(xh, 0)
        return [predicted[i] + sum(self.K[i, j] * innovation[j] for j in range(len(innovation)))
                for i in range(len(self.states))]

    def noise_degree(self) -> int:
        """Total degree of the closed-loop successor in the noise variables (for the node count)."""
        q_process = max([f.degree(self.s1) for f in self.f] + [0])
        q_measure = max([h.degree(self.s2) for h in self.h2] + [0])
        if self.fh is not None:
            q_measure *= max([f.degree(self.measurement_names) for f in self.fh] + [1])
        return max(q_process, q_measure, 1)


# ------------------------------------------------------------------ the barrier
@dataclass
class Barrier:
    """``sum_t coefficients[t] prod_j variables[j] ** exponents[t, j]``, evaluated with numpy only."""

    variables: tuple
    exponents: np.ndarray
    coefficients: np.ndarray

    @property
    def degree(self) -> int:
        return int(self.exponents.sum(axis=1).max(initial=0))

    def scaled(self, factor: float) -> "Barrier":
        return Barrier(self.variables, self.exponents, self.coefficients * factor)

    def __call__(self, env):
        """``(value, absolute)``: the value and ``sum_t |c_t m_t(z)|`` (the rounding scale)."""
        used = [j for j in range(len(self.variables)) if self.exponents[:, j].any()]
        missing = [self.variables[j] for j in used if self.variables[j] not in env]
        if missing:
            raise KeyError(f"the barrier uses {missing}, which this condition does not define")
        shape = np.broadcast(*[np.asarray(env[self.variables[j]]) for j in used]).shape if used else ()
        powers = {}
        for j in used:
            base = np.broadcast_to(np.asarray(env[self.variables[j]], dtype=float), shape)
            top = int(self.exponents[:, j].max())
            table = [np.ones(shape), base]
            for _ in range(2, top + 1):
                table.append(table[-1] * base)
            powers[j] = table
        value, absolute = np.zeros(shape), np.zeros(shape)
        for t in range(self.exponents.shape[0]):
            term = np.full(shape, self.coefficients[t])
            for j in used:
                e = int(self.exponents[t, j])
                if e:
                    term = term * powers[j][e]
            value += term
            absolute += np.abs(term)
        return value, absolute


@dataclass
class Certificate:
    approach: str
    barrier: Barrier
    gamma: float
    lam: float
    kappa: float
    rho: float
    psi: float
    alpha: float
    domain: str
    epsilon: float = 0.0
    input_bounds: bool = False


@dataclass
class ConditionReport:
    name: str
    points: int
    worst: float            # smallest value / (1 + scale)
    value: float            # the condition's value there
    scale: float
    point: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.worst >= -TOL

    def __str__(self):
        where = ", ".join(f"{k}={v:.6g}" for k, v in self.point.items())
        return (f"{self.name}: {'ok' if self.ok else 'VIOLATED'} on {self.points} points, worst value "
                f"{self.value:.6g} (scale {self.scale:.3g}, relative {self.worst:.3g}) at {where}")


# ------------------------------------------------------------------ sampling
def _uniform(rng, lower, upper, count):
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    return lower + (upper - lower) * rng.random((count, lower.size))


def _corners(lower, upper, limit=4096):
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    if lower.size == 0 or 2 ** lower.size > limit:
        return np.zeros((0, lower.size))
    return np.array(list(itertools.product(*zip(lower, upper))), dtype=float)


def _box_points(rng, lower, upper, count):
    """Uniform points, the corners, and points on random faces of ``[lower, upper]``."""
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    inner = _uniform(rng, lower, upper, count)
    faces = _uniform(rng, lower, upper, count // 10)
    if lower.size:
        axis = rng.integers(0, lower.size, faces.shape[0])
        side = rng.integers(0, 2, faces.shape[0])
        faces[np.arange(faces.shape[0]), axis] = np.where(side == 1, upper[axis], lower[axis])
    return np.vstack([inner, faces, _corners(lower, upper)])


def _report(name, values, scale, points, names):
    rel = values / (1.0 + scale)
    k = int(np.argmin(rel))
    return ConditionReport(name, int(values.size), float(rel[k]), float(values[k]), float(scale[k]),
                           {n: float(points[k, j]) for j, n in enumerate(names)})


# ------------------------------------------------------------------ the checker
class Checker:
    """Checks every condition of ``cert`` for ``model`` on sampled points (see module doc)."""

    def __init__(self, model: ModelType, cert: Certificate, samples: int = 20000, decrease_samples: int = 8000,
                 seed: int = 20261213, nodes: int | None = None):
        self.m, self.c = model, cert
        self.samples, self.decrease_samples = samples, decrease_samples
        self.rng = np.random.default_rng(seed)
        need = cert.barrier.degree * model.noise_degree()  # degree of B(successor) in the noise
        self.nodes = nodes or (need + 1) // 2 + 1            # n Gauss nodes are exact to degree 2n - 1
        self.xs = list(model.states)
        self.xh = [hat(s) for s in model.states]
        self.ws = list(model.internal)
        self.wh = [hat(w) for w in model.internal]
        self.p = max(1, len(self.ws))

    # ---- helpers
    def _env(self, names, points):
        return {n: points[:, j] for j, n in enumerate(names)}

    def _B(self, names, points, barrier=None):
        return (barrier or self.c.barrier)(self._env(names, points))

    def barrier_names(self):
        return self.xs + self.xh if self.c.approach == "A" else self.xh

    def check_all(self) -> list[ConditionReport]:
        reports = [self.positivity(), self.initial()] + self.unsafe()
        if self.c.domain == "strict":
            reports += self.exits()
        if self.c.input_bounds:
            reports += self.input_conditions()
        reports.append(self.decrease())
        return reports

    # ---- (1) positivity with the alpha term, everywhere
    def positivity(self):
        names = self.barrier_names()
        lo, hi = self.m.X.lower, self.m.X.upper
        mid, half = (lo + hi) / 2, (hi - lo) / 2
        n = len(names) // len(self.xs)
        blocks = []
        for radius in (1.0, 3.0, 30.0):  # X, a neighbourhood, far away
            blocks.append(_uniform(self.rng, np.tile(mid - radius * half, n), np.tile(mid + radius * half, n),
                                   self.samples // 3))
        pts = np.vstack(blocks + [_corners(np.tile(lo, n), np.tile(hi, n))])
        b, ab = self._B(names, pts)
        energy = np.zeros(pts.shape[0])
        groups = [self.xs, self.xh] if self.c.approach == "A" else [self.xh]
        for g, group in enumerate(groups):
            x = [pts[:, g * len(self.xs) + k] for k in range(len(self.xs))]
            for h in self.m.internal_output(x):
                energy = energy + np.broadcast_to(h, energy.shape) ** 2
        values = b - self.c.alpha * energy
        return _report(f"{self.c.approach}1", values, ab + self.c.alpha * energy, pts, names)

    # ---- (2) initial set: I0 (A), its projection on xh (B)
    def initial(self):
        names = self.barrier_names()
        if self.c.approach == "A":
            pts = self.m.initial_pairs(self.rng, self.samples)
        else:
            box = self.m.initial_estimate_box()
            pts = _box_points(self.rng, box.lower, box.upper, self.samples)
        b, ab = self._B(names, pts)
        return _report(f"{self.c.approach}2", self.c.gamma - b, ab + abs(self.c.gamma), pts, names)

    # ---- (3) unsafe set pieces
    def unsafe(self):
        names = self.barrier_names()
        out = []
        for k, piece in enumerate(self.m.Xb):
            if self.c.approach == "A":
                lo = np.concatenate([piece.lower, self.m.X.lower])
                hi = np.concatenate([piece.upper, self.m.X.upper])
            else:
                grown = piece.grown(self.c.epsilon)
                lo, hi = grown.lower, grown.upper
            pts = _box_points(self.rng, lo, hi, self.samples)
            b, ab = self._B(names, pts)
            out.append(_report(f"{self.c.approach}3.{k}", b - self.c.lam, ab + self.c.lam, pts, names))
        return out

    # ---- exits (strict mode): B >= lambda on each half-space outside X
    def exits(self):
        names = self.barrier_names()
        lo, hi = self.m.X.lower, self.m.X.upper
        width = hi - lo
        n = len(names) // len(self.xs)
        glo, ghi = np.tile(lo - 2 * width, n), np.tile(hi + 2 * width, n)
        out = []
        for j, name in enumerate(names):
            s = j % len(self.xs)
            for side in ("hi", "lo"):
                count = self.samples // 4
                pts = _uniform(self.rng, glo, ghi, count)
                # a third just outside (within 1e-3 of the face), a third within one width, a third far
                scale = np.repeat([1e-3, 1.0, 10.0], -(-count // 3))[:count] * width[s]
                offset = self.rng.random(count) * scale
                offset[: count // 20] = 0.0  # on the face itself
                pts[:, j] = hi[s] + offset if side == "hi" else lo[s] - offset
                # plus the face's corners with the other coordinates at the corners of X
                corner = _corners(np.tile(lo, n), np.tile(hi, n))
                corner[:, j] = hi[s] if side == "hi" else lo[s]
                pts = np.vstack([pts, corner])
                b, ab = self._B(names, pts)
                out.append(_report(f"exit.{name}.{side}", b - self.c.lam, ab + self.c.lam, pts, names))
        return out

    # ---- inputs (input_bounds): B >= lambda where the law leaves U, on X^ (x X) x W^
    def input_conditions(self):
        X, W = self.m.X, self.m.W
        if self.c.approach == "A":
            all_names = self.xs + self.xh + self.wh
            lo = np.concatenate([X.lower, X.lower, W.lower])
            hi = np.concatenate([X.upper, X.upper, W.upper])
        else:
            all_names = self.xh + self.wh
            lo, hi = np.concatenate([X.lower, W.lower]), np.concatenate([X.upper, W.upper])
        pts = _box_points(self.rng, lo, hi, 5 * self.samples)
        env = self._env(all_names, pts)
        law = self.m.control([env[n] for n in self.xh], [env[n] for n in self.wh])
        out = []
        for j, u in enumerate(self.m.inputs):
            lj = np.broadcast_to(law[j], (pts.shape[0],))
            for side, mask in (("hi", lj >= self.m.U.upper[j]), ("lo", lj <= self.m.U.lower[j])):
                if not mask.any():
                    continue
                sub = pts[mask]
                b, ab = self.c.barrier(self._env(all_names, sub))
                out.append(_report(f"input.{u}.{side}", b - self.c.lam, ab + self.c.lam, sub, all_names))
        return out

    # ---- (4) decrease, with the expectation by Gauss quadrature
    def decrease_points(self):
        X, W = self.m.X, self.m.W
        if self.c.approach == "A":
            names = self.xs + self.xh + self.ws + self.wh
            lo = np.concatenate([X.lower, X.lower, W.lower, W.lower])
            hi = np.concatenate([X.upper, X.upper, W.upper, W.upper])
        else:
            e = self.c.epsilon * np.ones(len(self.xs))
            names = self.xh + self.wh + [f"e_{s}" for s in self.xs]
            lo = np.concatenate([X.lower, W.lower, -e])
            hi = np.concatenate([X.upper, W.upper, e])
        return names, _box_points(self.rng, lo, hi, self.decrease_samples)

    def successor(self, names, pts, s1, s2):
        """The barrier's arguments at the successor, for points ``pts`` (P, .) and noise (P, Q, .)."""
        env = {n: pts[:, j][:, None] for j, n in enumerate(names)}
        xh = [env[n] for n in self.xh]
        wh = [env[n] for n in self.wh]
        u = self.m.control(xh, wh)
        y_noise = [s2[..., k] for k in range(s2.shape[-1])]
        if self.c.approach == "A":
            x = [env[n] for n in self.xs]
            w = [env[n] for n in self.ws]
            x_next = self.m.true_next(x, u, w, [s1[..., k] for k in range(s1.shape[-1])])
            y2 = self.m.measure(x, y_noise)
            xh_next = self.m.estimate_next(xh, u, wh, y2)
            return dict(zip(self.xs + self.xh, x_next + xh_next))
        x = [xh[k] + env[f"e_{s}"] for k, s in enumerate(self.xs)]  # the true state xh + e
        y2 = self.m.measure(x, y_noise)
        xh_next = self.m.estimate_next(xh, u, wh, y2)
        return dict(zip(self.xh, xh_next))

    def expectation(self, names, pts, nodes=None, barrier=None):
        """``(E[B+], E[|B+|-terms])`` per point, by tensor Gauss quadrature."""
        nodes = nodes or self.nodes
        params = self.m.params
        d1, d2 = len(self.m.s1), len(self.m.s2)
        if self.c.approach == "A":
            q1, w1 = gauss_rule(self.m.process_spec, d1, params, nodes)
        else:  # the estimator sees no process noise (f(xh, u, wh, 0))
            q1, w1 = np.zeros((1, d1)), np.ones(1)
        q2, w2 = gauss_rule(self.m.measurement_spec, d2, params, nodes)
        i1, i2 = np.meshgrid(np.arange(len(w1)), np.arange(len(w2)), indexing="ij")
        s1, s2, weights = q1[i1.ravel()], q2[i2.ravel()], w1[i1.ravel()] * w2[i2.ravel()]
        total = np.zeros(pts.shape[0])
        total_abs = np.zeros(pts.shape[0])
        chunk = max(1, 400000 // len(weights))
        for start in range(0, pts.shape[0], chunk):
            part = pts[start:start + chunk]
            P = part.shape[0]
            nxt = self.successor(names, part, np.broadcast_to(s1, (P,) + s1.shape),
                                 np.broadcast_to(s2, (P,) + s2.shape))
            value, absolute = (barrier or self.c.barrier)(nxt)
            value = np.broadcast_to(value, (P, len(weights)))
            absolute = np.broadcast_to(absolute, (P, len(weights)))
            total[start:start + P] = value @ weights
            total_abs[start:start + P] = absolute @ weights
        return total, total_abs

    def monte_carlo(self, names, pts, count, rng):
        """Sample means of ``B+`` at each point (sanity check of :meth:`expectation` only)."""
        params = self.m.params
        out = []
        for k in range(pts.shape[0]):
            s1 = gauss_sample(self.m.process_spec, len(self.m.s1), params, count, rng)
            s2 = gauss_sample(self.m.measurement_spec, len(self.m.s2), params, count, rng)
            if self.c.approach == "B":
                s1 = np.zeros_like(s1)
            nxt = self.successor(names, pts[k:k + 1], s1[None], s2[None])
            value, _ = self.c.barrier(nxt)
            value = np.broadcast_to(value, (1, count))[0]
            out.append((value.mean(), value.std() / math.sqrt(count)))
        return np.array(out)

    def decrease(self):
        names, pts = self.decrease_points()
        env = self._env(names, pts)
        b, ab = self.c.barrier(env)
        expected, expected_abs = self.expectation(names, pts)
        inputs = self.ws + self.wh if self.c.approach == "A" else self.wh
        divisor = 2 * self.p if self.c.approach == "A" else self.p
        energy = sum((env[n] ** 2 for n in inputs), np.zeros(pts.shape[0])) / divisor
        values = self.c.kappa * b + self.c.rho * energy + self.c.psi - expected
        scale = self.c.kappa * ab + self.c.rho * energy + abs(self.c.psi) + expected_abs
        return _report(f"{self.c.approach}4", values, scale, pts, names)
