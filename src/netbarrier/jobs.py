"""Distinct local problems: structural keys, an on-disk cache and parallel execution.

A :class:`LocalProblem` is everything one local certificate search reads: the
subsystem (dynamics, sets, noise model), its estimator and controller, the approach,
the options and the horizon.  :func:`problem_key` hashes a canonical serialisation of
it, so instances with identical content share one solve, and :class:`ResultCache`
stores results under that key.  :func:`solve_local_problems` runs the distinct
problems serially, in a process pool, or on a Dask cluster, streams results back as
they finish, and turns a job that raised into a ``solver-failure`` result that names
its instances, without losing the others.

Keys are exact: floats are serialised by their shortest round-trip text (``-0.0`` as
``0.0``), never rounded, because a certificate is only a certificate of the problem
it was computed for.  A key also covers netbarrier's own source code and the solver
and NumPy versions, so a changed program never reads a stale result.
"""

from __future__ import annotations

import enum
import hashlib
import json
import os
import time
from dataclasses import asdict, dataclass, fields, is_dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from .bounds import Bound
from .certificates import BarrierOptions, LocalBarrierResult, synthesize_local_barrier
from .composition import LocalConstants
from .errors import ModelError
from .poly import Polynomial
from .spsf import SPSFResult, polynomial_spsf, quadratic_spsf
from .systems import Controller, Estimator, Subsystem
from .verify import CertificateStatus, Verification

CACHE_FORMAT = 1
DASK_CONNECT_TIMEOUT_S = 20.0  # how long --cluster waits for the scheduler


@dataclass(frozen=True, eq=False)
class LocalProblem:
    """One local certificate search and the instances that share it."""

    instances: tuple[str, ...]
    type_name: str
    parameters: tuple
    subsystem: Subsystem
    estimator: Estimator
    controller: Controller
    approach: str
    options: BarrierOptions
    decays: tuple | None
    horizon: int

    @property
    def label(self) -> str:
        names = ", ".join(self.instances[:3]) + (f", ... ({len(self.instances)} instances)"
                                                  if len(self.instances) > 3 else "")
        return f"{self.type_name} [{names}]"


@dataclass(frozen=True, eq=False)
class LocalOutcome:
    """A solved problem: the barrier result, the SPSF (approach B) and whether it came from the cache."""

    result: LocalBarrierResult
    spsf: SPSFResult | None
    cached: bool = False


# ------------------------------------------------------------------ keys
def _canonical(obj):
    """A JSON-able, order-fixed image of ``obj`` (dataclasses, arrays, numbers, containers)."""
    if is_dataclass(obj) and not isinstance(obj, type):
        return {"__type__": type(obj).__name__, **{f.name: _canonical(getattr(obj, f.name)) for f in fields(obj)}}
    if isinstance(obj, enum.Enum):
        return obj.value
    if isinstance(obj, np.ndarray):
        return {"shape": list(obj.shape), "data": [_canonical(v) for v in obj.ravel().tolist()]}
    if isinstance(obj, (bool, str)) or obj is None:
        return obj
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        value = float(obj)
        return 0.0 if value == 0 else value
    if isinstance(obj, (list, tuple)):
        return [_canonical(v) for v in obj]
    if isinstance(obj, dict):
        return [[_canonical(k), _canonical(v)] for k, v in sorted(obj.items(), key=lambda kv: repr(kv[0]))]
    raise TypeError(f"cannot key an object of type {type(obj).__name__}")


@lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """SHA-256 of netbarrier's source files and the versions of the numerical libraries."""
    from importlib.metadata import PackageNotFoundError, version

    digest = hashlib.sha256()
    root = Path(__file__).resolve().parent
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode())
        digest.update(path.read_bytes())
    for package in ("numpy", "scipy", "clarabel", "scs"):
        try:
            digest.update(f"{package}=={version(package)}".encode())
        except PackageNotFoundError:
            digest.update(f"{package} absent".encode())
    return digest.hexdigest()


def problem_key(problem: LocalProblem) -> str:
    """Content address of a local problem (instance names and parameter labels excluded)."""
    content = [CACHE_FORMAT, code_fingerprint(), problem.approach, problem.subsystem, problem.estimator,
               problem.controller, problem.options, problem.decays, problem.horizon]
    text = json.dumps(_canonical(content), separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()


# ------------------------------------------------------------------ serialisation
def result_to_json(r: LocalBarrierResult) -> dict:
    """Everything needed to rebuild ``r`` exactly (the verification keeps status, reason, decisions)."""
    decisions = None if r.verification is None or r.verification.decisions is None else \
        [float(v) for v in r.verification.decisions]
    return {"approach": r.approach, "subsystem": r.subsystem, "status": r.status.value, "reason": r.reason,
            "options": asdict(r.options), "barrier": None if r.barrier is None else r.barrier.to_json(),
            "constants": None if r.constants is None else asdict(r.constants),
            "infeasible_condition": r.infeasible_condition, "build_s": r.build_s, "solve_s": r.solve_s,
            "verify_s": r.verify_s, "solver": r.solver, "gram_margin": r.gram_margin,
            "verification": None if r.verification is None else
            {"status": r.verification.status.value, "reason": r.verification.reason, "decisions": decisions}}


def result_from_json(d: dict) -> LocalBarrierResult:
    v = d["verification"]
    verification = None if v is None else Verification(
        CertificateStatus(v["status"]), v["reason"], (),
        None if v["decisions"] is None else np.asarray(v["decisions"], dtype=float))
    b = d["barrier"]
    return LocalBarrierResult(
        approach=d["approach"], subsystem=d["subsystem"], status=CertificateStatus(d["status"]), reason=d["reason"],
        options=BarrierOptions(**d["options"]),
        barrier=None if b is None else Polynomial.from_json(b),
        constants=None if d["constants"] is None else LocalConstants(**d["constants"]),
        verification=verification, infeasible_condition=d["infeasible_condition"], build_s=d["build_s"],
        solve_s=d["solve_s"], verify_s=d["verify_s"], solver=d["solver"], gram_margin=d["gram_margin"])


def spsf_to_json(s: SPSFResult | None):
    if s is None:
        return None
    out = {f.name: getattr(s, f.name) for f in fields(s)}
    out["matrix"] = None if s.matrix is None else s.matrix.tolist()
    out["theta"] = None if s.theta is None else asdict(s.theta)
    out["candidates"] = list(s.candidates)
    return out


def spsf_from_json(d):
    if d is None:
        return None
    return SPSFResult(**dict(d, matrix=None if d["matrix"] is None else np.asarray(d["matrix"], dtype=float),
                             theta=None if d["theta"] is None else Bound(**d["theta"]),
                             candidates=tuple(d["candidates"])))


# ------------------------------------------------------------------ cache
def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/netbarrier`` (``~/.cache/netbarrier`` when unset)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "netbarrier"


class ResultCache:
    """Content-addressed JSON files ``DIR/ab/abcdef....json``; writes are atomic (rename)."""

    def __init__(self, directory):
        self.directory = Path(directory)
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ModelError(f"cache directory {self.directory}: cannot be created ({exc.strerror})") from None

    def _path(self, key: str) -> Path:
        return self.directory / key[:2] / f"{key}.json"

    def get(self, key: str) -> LocalOutcome | None:
        """The stored outcome, or None when absent or unreadable (then it is solved again)."""
        try:
            data = json.loads(self._path(key).read_text())
            if data.get("key") != key or data.get("format") != CACHE_FORMAT:
                return None
            return LocalOutcome(result_from_json(data["result"]), spsf_from_json(data["spsf"]), cached=True)
        except (OSError, ValueError, KeyError, TypeError):
            return None

    def put(self, key: str, outcome: LocalOutcome) -> None:
        path = self._path(key)
        path.parent.mkdir(parents=True, exist_ok=True)
        data = {"format": CACHE_FORMAT, "key": key, "result": result_to_json(outcome.result),
                "spsf": spsf_to_json(outcome.spsf)}
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(data))
        os.replace(tmp, path)


# ------------------------------------------------------------------ execution
def solve_local_problem(problem: LocalProblem) -> LocalOutcome:
    """One local problem: the barrier search and, for approach B, the best verified SPSF."""
    p, opts = problem, problem.options
    result = synthesize_local_barrier(p.subsystem, p.estimator, p.controller, p.approach, opts, decays=p.decays)
    spsf = None
    if p.approach == "B":
        candidates = [polynomial_spsf(p.subsystem, p.estimator, p.controller, opts.epsilon, p.horizon, degree=2)]
        try:
            candidates.append(quadratic_spsf(p.subsystem, p.estimator, opts.epsilon, p.horizon))
        except ModelError as exc:  # not linear, or not Luenberger: the polynomial SPSF alone
            candidates.append(SPSFResult("unavailable", str(exc), opts.epsilon))
        verified = [c for c in candidates if c.status == "verified"]
        spsf = min(verified, key=lambda c: c.theta.value) if verified else candidates[0]
    return LocalOutcome(result, spsf)


def _failed(problem: LocalProblem, exc: BaseException) -> LocalOutcome:
    reason = f"the local search raised {type(exc).__name__}: {exc} (instances {problem.label})"
    result = LocalBarrierResult(problem.approach, problem.subsystem.name, CertificateStatus.SOLVER_FAILURE, reason,
                                problem.options)
    return LocalOutcome(result, SPSFResult("unavailable", reason, problem.options.epsilon)
                        if problem.approach == "B" else None)


def _executor(jobs: int, cluster: str | None):
    """``(executor, close)`` for a Dask scheduler address, a process pool, or None (serial)."""
    if cluster is not None:
        try:
            from distributed import Client
        except ImportError:
            raise ModelError("--cluster needs Dask: pip install 'netbarrier[dask]'") from None
        try:
            client = Client(cluster, timeout=DASK_CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError, ValueError) as exc:
            raise ModelError(f"cannot connect to the Dask scheduler at {cluster!r}: {exc}") from None
        return client.get_executor(pure=False), client.close
    if jobs > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        # "spawn": forking a process whose BLAS/solver threads are running can deadlock the children
        pool = ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn"))
        return pool, pool.shutdown
    return None, None


@dataclass(frozen=True)
class RunStats:
    """What :func:`solve_local_problems` did: problems, distinct keys, cache hits, solves, jobs that raised."""

    problems: int
    distinct: int
    cache_hits: int
    solved: int
    raised: tuple[str, ...]
    seconds: float


def solve_local_problems(problems, jobs: int = 1, cluster: str | None = None, cache: ResultCache | None = None,
                         progress=None) -> tuple[list[LocalOutcome], RunStats]:
    """Solve every distinct problem once; one outcome per input problem, in input order.

    Parameters
    ----------
    problems : sequence of LocalProblem
    jobs : int
        Worker processes of the local pool (default 1: serial, in this process).
    cluster : str, optional
        Address of a Dask scheduler (``tcp://HOST:PORT``); overrides ``jobs``.
    cache : ResultCache, optional
        Read before solving, written after each solve that did not raise.
    progress : object with ``update(n)``, optional
        Advanced once per input problem as its outcome arrives.
    """
    if int(jobs) != jobs or jobs < 1:
        raise ModelError(f"jobs must be a positive integer, got {jobs!r}")
    start = time.perf_counter()
    keys = [problem_key(p) for p in problems]
    members: dict[str, list[int]] = {}
    for k, key in enumerate(keys):
        members.setdefault(key, []).append(k)
    done: dict[str, LocalOutcome] = {}
    raised = []

    def finish(key, outcome):
        done[key] = outcome
        if progress is not None:
            progress.update(len(members[key]))

    hits = 0
    for key in members:
        found = cache.get(key) if cache is not None else None
        if found is not None:
            hits += 1
            finish(key, found)
    todo = [key for key in members if key not in done]
    executor, close = _executor(int(jobs), cluster) if todo and (len(todo) > 1 or cluster) else (None, None)
    try:
        if executor is None:
            arrivals = ((key, lambda key=key: solve_local_problem(problems[members[key][0]])) for key in todo)
        else:
            from concurrent.futures import as_completed

            futures = {executor.submit(solve_local_problem, problems[members[key][0]]): key for key in todo}
            arrivals = ((futures[f], f.result) for f in as_completed(futures))
        for key, get in arrivals:
            problem = problems[members[key][0]]
            try:
                outcome = get()
            except Exception as exc:  # noqa: BLE001 - one failed subsystem must not lose the others
                raised.append(problem.label)
                finish(key, _failed(problem, exc))
                continue
            if cache is not None:
                cache.put(key, outcome)
            finish(key, outcome)
    finally:
        if close is not None:
            close()
    stats = RunStats(len(problems), len(members), hits, len(todo), tuple(raised), time.perf_counter() - start)
    return [done[key] for key in keys], stats
