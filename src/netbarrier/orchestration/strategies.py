"""Grid strategies of a model (SPEC 6.5), composed and simulated: :func:`synthesize_strategies`,
:func:`certify_strategies`, :func:`judge_strategies`, :class:`StrategyReport`.

Each distinct subsystem's strategy is synthesized (or, for a saved table, certified) against its
internal-input box ``W`` (the grid encloses the mean over ``w, ŵ ∈ W``), so, as for every local
certificate, it holds while every neighbour stays in its state set, which the edge range check
(``h1(X_j) ⊆ W_i``) turns into the sound union of SPEC 4.2: ``P(some subsystem fails within T) ≤
Σ_instances δ_i`` (strict mode: entering ``X_b`` or leaving ``X``; assumed: entering ``X_b`` before any
exit).  The Monte Carlo applies the written tables exactly (:class:`~netbarrier.models.table_law.TableController`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from ..certificates.grid.strategy import certify_table_law, synthesize_strategy
from ..enums import DomainMode
from ..models.table_law import TableController

__all__ = ["StrategyReport", "synthesize_strategies", "certify_strategies", "judge_strategies", "table_controllers"]


@dataclass(frozen=True, eq=False)
class StrategyReport:
    """The strategies of a model, their union bound and the Monte Carlo of the written tables.

    Attributes
    ----------
    model : str
        The model's name.
    results : dict
        ``{(type, parameters): StrategyResult}``.
    counts : dict
        ``{(type, parameters): instances}``.
    bound : float or None
        ``Σ_instances δ_i`` (clipped to 1) when every distinct subsystem's strategy is verified, else None.
    reason : str
        Why there is no bound (empty when there is one).
    event : str
        The event the bound and the frequency are about (an :class:`~netbarrier.theory.events.Event` value).
    monte_carlo : MonteCarloResult or None
        The runs of the written tables (None: none asked).
    extra : dict
        More JSON-ready entries of :meth:`to_dict` (e.g. the affine law judged beside the strategy).
    """

    model: str
    results: dict
    counts: dict
    bound: float | None
    reason: str
    event: str
    monte_carlo: object = None
    extra: dict = field(default_factory=dict)

    @property
    def frequency(self):
        """The Monte Carlo's :class:`~netbarrier.analysis.simulate.EventFrequency` of :attr:`event`, or None."""
        return None if self.monte_carlo is None else self.monte_carlo.events[self.event]

    @property
    def contradicted(self) -> bool:
        """Whether the runs' 95 % lower confidence bound lies above the certified bound (a bug)."""
        f = self.frequency
        if f is None or self.bound is None:
            return False
        from ..analysis.simulate import clopper_pearson_interval

        return clopper_pearson_interval(f.count, f.runs, 0.999)[0] > self.bound

    def to_dict(self) -> dict:
        """JSON-ready summary (no tables)."""
        return {"model": self.model, "bound": self.bound, "reason": self.reason, "event": self.event,
                "subsystems": [dict(r.to_dict(), type=k[0], parameters={a: b for a, b in k[1]}, instances=self.counts[k])
                               for k, r in self.results.items()],
                "monte_carlo": None if self.monte_carlo is None else self.monte_carlo.to_dict(),
                "contradicted": self.contradicted, **self.extra}


def _options(model, domain):
    opts = model.certificate
    return opts if domain is None else replace(opts, domain=DomainMode(domain))


def _synthesize_one(sub, est, opts, count):
    """:func:`~netbarrier.certificates.grid.strategy.synthesize_strategy` (a picklable top-level call for a worker)."""
    return synthesize_strategy(sub, est, opts, count)


def synthesize_strategies(model, count: int, domain=None, progress=None, jobs: int = 1) -> dict:
    """``{(type, parameters): StrategyResult}``: every distinct subsystem's strategy over ``U_f`` of ``count``
    values per input coordinate (:func:`~netbarrier.certificates.grid.strategy.synthesize_strategy`), in the
    domain mode ``domain`` (default the model's); ``progress`` (optional) is called with a line per subsystem;
    ``jobs > 1`` solves the distinct subsystems in a spawned process pool
    (:func:`~netbarrier.orchestration.jobs.spawn_pool`) of at most that many workers."""
    opts = _options(model, domain)
    keys = list(model.distinct_keys())
    out = {}
    if jobs > 1 and len(keys) > 1:
        from .jobs import spawn_pool

        with spawn_pool(min(jobs, len(keys))) as pool:
            futures = {key: pool.submit(_synthesize_one, *model.subsystem(*key), opts, count) for key in keys}
            out = {key: future.result() for key, future in futures.items()}
    else:
        out = {key: synthesize_strategy(*model.subsystem(*key), opts, count) for key in keys}
    if progress:
        for key, r in out.items():
            progress("strategy", f"{key[0]}: {r.status.value}, bound {r.bound}")
    return out


def certify_strategies(model, saved, domain=None) -> dict:
    """``{(type, parameters): StrategyResult}``: the recomputed certificate, on ``model`` in the domain mode ``domain``
    (default the model's), of every table of ``saved`` (``laws`` and ``partitions`` by key, as
    :class:`~netbarrier.interfaces.strategy_file.SavedStrategy` holds them)."""
    opts = _options(model, domain)
    out = {}
    for key, law in saved.laws.items():
        sub, est = model.subsystem(*key)
        out[key] = certify_table_law(sub, est, law, saved.partitions[key], opts)
    return out


def table_controllers(results: dict, name: str = "strategy") -> dict:
    """``{(type, parameters): TableController}`` called ``name`` of the tables of ``results`` (``{key: StrategyResult}``)."""
    return {key: TableController((), name, True, table=r.law) for key, r in results.items() if r.law is not None}


def judge_strategies(model, results: dict, runs: int, seed=None, domain=None) -> StrategyReport:
    """The union bound of ``results`` over the instances of ``model`` and ``runs`` Monte Carlo runs of the written
    tables (seeded by ``seed``, default the model's; ``runs = 0``: none), in the domain mode ``domain``."""
    from ..analysis.simulate import simulate

    opts = _options(model, domain)
    event = "unsafe_or_exit" if opts.domain == DomainMode.STRICT else "unsafe_before_exit"
    counts = {(t, p): c for t, p, c in model.distinct_subsystems()}
    bad = [k for k in counts if k not in results or not results[k].verified]
    problems = model.range_problems()
    if bad:
        r = results.get(bad[0])
        bound, reason = None, f"type {bad[0][0]!r}: " + (r.reason if r is not None else "no strategy")
    elif problems:
        bound, reason = None, f"the union needs every edge's range inside W: {problems[0]}"
    else:
        bound, reason = min(1.0, sum(counts[k] * results[k].bound for k in counts)), ""
    mc = None
    if runs and all(k in results and results[k].law is not None for k in counts):
        network = model.with_controllers("strategy", table_controllers(results)).network("strategy")
        mc = simulate(network, runs, model.horizon, rng=model.simulation.seed if seed is None else seed,
                      initial=model.simulation.initial, progress=False)
    return StrategyReport(model.name, results, counts, bound, reason, event, mc)
