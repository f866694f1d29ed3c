"""The figures of ``netbarrier run`` (PNG, matplotlib's Agg backend; edge layer: plotting only).

Every plot function takes data (a Monte Carlo result, a subsystem, numbers of the summary) and
returns the path of the PNG it saved:

* :func:`plot_trajectories`: each state and input against time, with the bounds of ``X`` and
  ``U``; the samples inside ``X_b``, the first exit from ``X`` and collisions are marked;
* :func:`plot_state_plane`: a 2-D subsystem's runs in its state plane, with ``X``, ``X_a`` and
  the boxes of ``X_b``;
* :func:`plot_bound_vs_n`: the sound union bound ``N (delta_i + theta_i)`` against ``N``, with
  the largest ``N`` whose bound is below 1;
* :func:`plot_brackets`: per event, the interval [witnessed lower bound, certified upper bound]
  on its failure probability;
* :func:`plot_barrier_levels`: the level sets of a barrier of two variables over ``X``.

:func:`report_figures` draws the summary figures of a finished run
(:class:`~netbarrier.orchestration.result.RunResult`) and :func:`run_figures` all of them.
"""

from __future__ import annotations

import math
from decimal import Decimal, localcontext
from fractions import Fraction
from pathlib import Path

import numpy as np

from ..enums import Approach, BoundSide, CertificateKind
from ..errors import ModelError
from ..math.rounding import format_bound
from ..analysis.simulate import MonteCarloResult
from ..models.systems import Subsystem, hat

# names a gap to the vehicle ahead goes by: below a lower bound of 0 on X it is a collision
GAP_NAMES = ("d", "gap", "distance", "headway", "spacing")

C_UNSAFE, C_INITIAL, C_EXIT, C_OUTSIDE = "#d62728", "#2ca02c", "#ff7f0e", "#7f7f7f"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path) -> Path:
    path = Path(path)
    fig.savefig(path, dpi=110)
    _pyplot().close(fig)
    return path


def collision_bounds(subsystem: Subsystem) -> dict:
    """``{state: 0.0}`` for each state named like a gap (``d``, ``gap``, ...) whose lower bound on
    ``X`` is 0: below it the vehicle has hit the one ahead.

    ``subsystem`` is the :class:`~netbarrier.models.systems.Subsystem` whose states are inspected.
    """
    out = {}
    for j, name in enumerate(subsystem.states):
        if name.lower() in GAP_NAMES and subsystem.state_set.lower[j] == 0.0:
            out[name] = 0.0
    return out


def _first_exits(states: np.ndarray, subsystem: Subsystem) -> np.ndarray:
    """Per run, the first time step outside ``X`` (``-1``: never)."""
    lo, hi = subsystem.state_set.lower, subsystem.state_set.upper
    outside = np.any((states < lo) | (states > hi), axis=2)  # (runs, T+1)
    return np.where(outside.any(axis=1), outside.argmax(axis=1), -1)


def _first_below(values: np.ndarray, bound: float) -> np.ndarray:
    """Per run, the first time step with ``values < bound`` (``-1``: never); ``values`` is ``(runs, T+1)``."""
    below = values < bound
    return np.where(below.any(axis=1), below.argmax(axis=1), -1)


def _in_unsafe(states: np.ndarray, subsystem: Subsystem) -> np.ndarray:
    """``(runs, T+1)`` True where the state is inside some box of ``X_b``."""
    inside = np.zeros(states.shape[:2], dtype=bool)
    for box in subsystem.unsafe_set.boxes:
        inside |= np.all((states >= box.lower) & (states <= box.upper), axis=2)
    return inside


def _check_recorded(result: MonteCarloResult):
    if result.states is None or result.inputs is None:
        raise ModelError("the Monte Carlo result has no recorded trajectories (pass record=... to simulate)")


def plot_trajectories(result: MonteCarloResult, subsystem: Subsystem, path, title: str = "") -> Path:
    """One panel per state and per input against time, one line per recorded run.

    A state panel draws the bounds of ``X`` on that coordinate and greys what lies outside (a
    true exit, whatever the other coordinates are).  ``X_b`` is shaded only for a subsystem of
    one state; with more states its projection is not the unsafe set, so the samples that are
    inside ``X_b`` are marked instead.  Each run is solid up to its first exit from ``X`` and
    dotted after it (the certified event has happened); the exit and collisions (a gap below
    0, :func:`collision_bounds`) are marked.  The input panel greys the outside of ``U``.

    ``result`` is a Monte Carlo result with recorded runs of ``subsystem``; the PNG is written to
    ``path`` (returned) with ``title`` above the panels.
    """
    plt = _pyplot()
    _check_recorded(result)
    states, inputs = result.states, result.inputs
    names = list(subsystem.states) + list(subsystem.inputs)
    fig, axes = plt.subplots(1, len(names), figsize=(4.4 * len(names), 3.6), constrained_layout=True, squeeze=False)
    axes = axes[0]
    t_states, t_inputs = np.arange(states.shape[1]), np.arange(inputs.shape[1])
    exits = _first_exits(states, subsystem)
    estimates = result.estimates
    est_exits = _first_exits(estimates, subsystem) if estimates is not None else None
    unsafe = _in_unsafe(states, subsystem)
    collide = collision_bounds(subsystem)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    handles = {}
    for j, name in enumerate(subsystem.states):
        ax = axes[j]
        lo, hi = subsystem.state_set.lower[j], subsystem.state_set.upper[j]
        data = states[:, :, j]
        span = max(hi - lo, float(np.ptp(data)))
        bottom, top = min(lo, data.min()) - 0.08 * span, max(hi, data.max()) + 0.08 * span
        ax.axhspan(bottom, lo, color=C_OUTSIDE, alpha=0.15, lw=0)
        ax.axhspan(hi, top, color=C_OUTSIDE, alpha=0.15, lw=0)
        handles["X"] = ax.axhline(lo, color="k", ls="--", lw=1, label="bounds of X (outside: exit)")
        ax.axhline(hi, color="k", ls="--", lw=1)
        if len(subsystem.states) == 1:
            for box in subsystem.unsafe_set.boxes:
                handles["Xb"] = ax.axhspan(box.lower[0], box.upper[0], color=C_UNSAFE, alpha=0.2, lw=0,
                                           label="X_b (unsafe)")
        for r in range(data.shape[0]):
            c = colors[r % len(colors)]
            stop = exits[r] if exits[r] >= 0 else len(t_states) - 1
            ax.plot(t_states[:stop + 1], data[r, :stop + 1], color=c, lw=1.2)
            if exits[r] >= 0:
                ax.plot(t_states[stop:], data[r, stop:], color=c, lw=1, ls=":", alpha=0.7)
        k_runs, k_steps = np.nonzero(unsafe)
        if k_runs.size:
            handles["in Xb"] = ax.scatter(t_states[k_steps], data[k_runs, k_steps], s=26, color=C_UNSAFE,
                                          zorder=4, label="state in X_b")
        hit = exits >= 0
        if hit.any():
            handles["exit"] = ax.scatter(exits[hit], data[hit, exits[hit]], marker="x", s=40, color="k", zorder=5,
                                         label="first exit from X (after it: dotted)")
        if est_exits is not None and (est_exits >= 0).any():
            hit_e = est_exits >= 0
            handles["est exit"] = ax.scatter(est_exits[hit_e], estimates[hit_e, est_exits[hit_e], j], marker="s", s=28,
                                             facecolors="none", edgecolors="k", zorder=5,
                                             label="estimate leaves X (drawn at the estimate)")
        if name in collide:
            first = _first_below(data, collide[name])
            hit_c = first >= 0
            if hit_c.any():
                handles["collision"] = ax.scatter(first[hit_c], data[hit_c, first[hit_c]], marker="v", s=46,
                                                  color=C_UNSAFE, edgecolors="k", linewidths=0.5, zorder=6,
                                                  label=f"collision ({name} < 0)")
        ax.set_ylim(bottom, top)
        ax.set_xlabel("time step k")
        ax.set_ylabel(name)
        ax.set_title(f"state {name}")
    for j, name in enumerate(subsystem.inputs):
        ax = axes[len(subsystem.states) + j]
        lo, hi = subsystem.input_set.lower[j], subsystem.input_set.upper[j]
        values = inputs[:, :, j]
        span = max(hi - lo, float(np.ptp(values)) if values.size else 0.0)
        bottom = min(lo, values.min() if values.size else lo) - 0.1 * span
        top = max(hi, values.max() if values.size else hi) + 0.1 * span
        ax.axhspan(bottom, lo, color=C_OUTSIDE, alpha=0.15, lw=0)
        ax.axhspan(hi, top, color=C_OUTSIDE, alpha=0.15, lw=0)
        handles["U"] = ax.axhline(lo, color="k", ls="-.", lw=1, label="bounds of U")
        ax.axhline(hi, color="k", ls="-.", lw=1)
        for r in range(values.shape[0]):
            ax.step(t_inputs, values[r], where="post", lw=1, color=colors[r % len(colors)])
        ax.set_ylim(bottom, top)
        ax.set_xlabel("time step k")
        ax.set_ylabel(name)
        ax.set_title(f"input {name}")
    fig.suptitle(title or f"{result.recorded}: {states.shape[0]} noise realisations")
    fig.legend(handles=list(handles.values()), loc="outside lower center", ncol=min(5, len(handles)),
               fontsize=8, frameon=False)
    return _save(fig, path)


def _box_patch(box, dims, **kwargs):
    from matplotlib.patches import Rectangle

    (i, j) = dims
    return Rectangle((box.lower[i], box.lower[j]), box.upper[i] - box.lower[i], box.upper[j] - box.lower[j],
                     **kwargs)


def _draw_sets(ax, subsystem: Subsystem, initial=None, inflate: float | None = None, estimates: bool = False):
    """``X`` (outline), ``X_a`` (green) and the boxes of ``X_b`` (red) in a 2-D state plane;
    ``inflate`` adds the boxes of ``X_b`` grown by it (dashed: approach B's ``X_b^eps``)."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    X = subsystem.state_set
    ax.add_patch(_box_patch(X, (0, 1), fill=False, ec="k", lw=1.5, ls="--"))
    ax.add_patch(_box_patch(initial or subsystem.initial_set, (0, 1), fc=C_INITIAL, alpha=0.3, lw=0))
    ax.add_patch(_box_patch(initial or subsystem.initial_set, (0, 1), fill=False, ec=C_INITIAL, lw=2))
    for box in subsystem.unsafe_set.boxes:
        ax.add_patch(_box_patch(box, (0, 1), fc=C_UNSAFE, alpha=0.25, ec=C_UNSAFE, lw=1.5, hatch="//"))
    handles = [Line2D([], [], color="k", ls="--", lw=1.5, label="X (state set)"),
               Patch(fc=C_INITIAL, alpha=0.4, ec=C_INITIAL,
                     label="X̂_a (initial estimates)" if estimates else "X_a (initial)"),
               Patch(fc=C_UNSAFE, alpha=0.4, ec=C_UNSAFE, hatch="//", label="X_b (unsafe)")]
    if inflate:
        for box in subsystem.unsafe_set.inflate(inflate, X).boxes:
            ax.add_patch(_box_patch(box, (0, 1), fill=False, ec=C_UNSAFE, lw=1, ls=":"))
        handles.append(Line2D([], [], color=C_UNSAFE, ls=":", lw=1, label=f"X_b^eps (eps = {inflate:g})"))
    return handles


def plot_state_plane(result: MonteCarloResult, subsystem: Subsystem, path, title: str = "") -> Path:
    """The recorded runs of a subsystem of two states in its state plane.

    ``X`` is the dashed outline, ``X_a`` the green box and each box of ``X_b`` a red hatched
    box; each run starts at a dot, is solid up to its first exit from ``X`` (a black cross) and
    dotted after it; states in ``X_b`` are red dots and collisions (:func:`collision_bounds`)
    red triangles.

    ``result`` is a Monte Carlo result with recorded runs of ``subsystem`` (two states); the PNG is
    written to ``path`` (returned) with ``title`` above it.
    """
    from matplotlib.lines import Line2D

    plt = _pyplot()
    _check_recorded(result)
    if len(subsystem.states) != 2:
        raise ModelError(f"a state plane needs 2 states, {subsystem.name!r} has {len(subsystem.states)}")
    states, estimates = result.states, result.estimates
    exits = _first_exits(states, subsystem)
    unsafe = _in_unsafe(states, subsystem)
    collide = collision_bounds(subsystem)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fig, ax = plt.subplots(figsize=(9.0, 5.4), constrained_layout=True)
    handles = _draw_sets(ax, subsystem)
    for r in range(states.shape[0]):
        c = colors[r % len(colors)]
        stop = exits[r] if exits[r] >= 0 else states.shape[1] - 1
        ax.plot(states[r, :stop + 1, 0], states[r, :stop + 1, 1], color=c, lw=1.3, marker=".", ms=4)
        if exits[r] >= 0:
            ax.plot(states[r, stop:, 0], states[r, stop:, 1], color=c, lw=1, ls=":", alpha=0.7)
        ax.plot(states[r, 0, 0], states[r, 0, 1], "o", color=c, ms=5, mec="k", mew=0.5)
    handles.append(Line2D([], [], color="0.3", marker="o", ms=5, mec="k", lw=1.3,
                          label="run (dot: start; dotted after its exit)"))
    k_runs, k_steps = np.nonzero(unsafe)
    if k_runs.size:
        handles.append(ax.scatter(states[k_runs, k_steps, 0], states[k_runs, k_steps, 1], s=30, color=C_UNSAFE,
                                  zorder=4, label="state in X_b"))
    hit = exits >= 0
    if hit.any():
        handles.append(ax.scatter(states[hit, exits[hit], 0], states[hit, exits[hit], 1], marker="x", s=50,
                                  color="k", zorder=5, label=f"first exit from X ({int(hit.sum())} of "
                                                             f"{len(exits)} runs)"))
    if estimates is not None:
        est_exits = _first_exits(estimates, subsystem)
        hit_e = est_exits >= 0
        if hit_e.any():
            handles.append(ax.scatter(estimates[hit_e, est_exits[hit_e], 0], estimates[hit_e, est_exits[hit_e], 1],
                                      marker="s", s=34, facecolors="none", edgecolors="k", zorder=5,
                                      label=f"estimate leaves X, drawn at the estimate ({int(hit_e.sum())} runs)"))
    for name, bound in collide.items():
        j = subsystem.states.index(name)
        first = _first_below(states[:, :, j], bound)
        hit_c = first >= 0
        if hit_c.any():
            handles.append(ax.scatter(states[hit_c, first[hit_c], 0], states[hit_c, first[hit_c], 1], marker="v", s=56,
                                      color=C_UNSAFE, edgecolors="k", linewidths=0.5, zorder=6,
                                      label=f"collision: {name} < {bound:g} ({int(hit_c.sum())} runs)"))
    X = subsystem.state_set
    lo = np.minimum(X.lower, states.reshape(-1, 2).min(axis=0))
    hi = np.maximum(X.upper, states.reshape(-1, 2).max(axis=0))
    if estimates is not None and (est_exits >= 0).any():
        shown = estimates[hit_e, est_exits[hit_e]]
        lo, hi = np.minimum(lo, shown.min(axis=0)), np.maximum(hi, shown.max(axis=0))
    pad = 0.05 * (hi - lo)
    ax.set_xlim(lo[0] - pad[0], hi[0] + pad[0])
    ax.set_ylim(lo[1] - pad[1], hi[1] + pad[1])
    ax.set_xlabel(subsystem.states[0])
    ax.set_ylabel(subsystem.states[1])
    ax.set_title(title or f"{result.recorded}: {states.shape[0]} runs in the state plane")
    ax.legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    return _save(fig, path)


def largest_useful_n(per_instance: float) -> int | None:
    """The largest ``N`` with ``N * per_instance < 1`` in exact arithmetic (None: every ``N``, or no ``N``)."""
    if per_instance <= 0:
        return None
    n = math.ceil(1 / Fraction(per_instance)) - 1
    return n if n >= 1 else 0


def _up(value, digits: int = 3) -> str:
    """A failure bound in a label, rounded up (SPEC 5, :func:`~netbarrier.math.rounding.format_bound`)."""
    return format_bound(value, BoundSide.UPPER, digits)


def _down(value, digits: int = 3) -> str:
    """A lower bound in a label (a witnessed failure probability), rounded down."""
    return format_bound(value, BoundSide.LOWER, digits)


def _union_text(n: int, delta: float, theta: float, digits: int = 3, below_one: bool = False) -> str:
    """``n (delta + theta)`` computed exactly and rounded up; with ``below_one`` (the value is < 1)
    more digits are shown until the text is not ``1``."""
    with localcontext() as exactly:
        exactly.prec = 2000
        exact = Decimal(int(n)) * (Decimal(float(delta)) + Decimal(float(theta)))
    text = format_bound(exact, BoundSide.UPPER, digits)
    while below_one and text == "1" and digits < 17:
        digits += 1
        text = format_bound(exact, BoundSide.UPPER, digits)
    return text


def plot_bound_vs_n(series: dict, path, title: str = "") -> Path:
    """The sound union bound against the number of instances ``N``.

    ``series`` maps a label (an approach) to ``(n_model, delta_i, theta_i)``: the instances of the
    model and the mean per-instance ``delta_i`` and ``theta_i`` (0 for approach A).  The failure
    bound of ``N`` such instances is ``N (delta_i + theta_i)`` (the union bound, SPEC 4.2), drawn
    unclipped so that its growth shows; above 1 (grey) it says nothing.  The largest ``N`` whose
    bound stays below 1 (dotted) and the model's own ``N`` (square) are marked.  With ``theta``,
    the barrier part ``N delta_i`` is drawn dashed.

    The PNG is written to ``path`` (returned) with ``title`` above it.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.6, 4.6), constrained_layout=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    top_n = max([10] + [10 * n for n, _, _ in series.values()])
    for n_model, delta, theta in series.values():
        useful = largest_useful_n(Fraction(delta) + Fraction(theta))
        if useful:
            top_n = max(top_n, 10 * useful)
    top_n = min(top_n, 10**15)  # a bound as small as 1e-300 is useful up to N beyond any integer array
    ns = np.unique(np.round(np.logspace(0, math.log10(top_n), 400)).astype(np.int64))
    floor, ceiling = 1.0, 2.0
    for k, (label, (n_model, delta, theta)) in enumerate(series.items()):
        c = colors[k % len(colors)]
        p = delta + theta
        if p <= 0:
            ax.plot([], [], color=c, label=f"{label}: bound 0 for every N")
            continue
        floor, ceiling = min(floor, p), max(ceiling, 4 * n_model * p)
        useful = largest_useful_n(Fraction(delta) + Fraction(theta))  # exact: the label says N (δ_i + θ_i) < 1
        text = (f"{label}: N × ({_up(delta)} + θ_i {_up(theta)})" if theta
                else f"{label}: N × δ_i, δ_i = {_up(delta)}")
        ax.plot(ns, ns * p, color=c, lw=2, label=text + ("" if useful else "; no N has a bound < 1"))
        if theta and delta > 0:
            ax.plot(ns, ns * delta, color=c, lw=1, ls="--", label=f"{label}: barrier part N × δ_i alone")
            floor = min(floor, delta)
        if useful:
            ax.axvline(useful, color=c, ls=":", lw=1.2)
            ax.plot([useful], [useful * p], "o", color=c)
            ax.annotate(f"largest useful N = {useful}\n(bound {_union_text(useful, delta, theta, below_one=True)} < 1)",
                        (useful, useful * p),
                        textcoords="offset points", xytext=(7, -8), ha="left", va="top", fontsize=8, color=c)
        ax.plot([n_model], [n_model * p], marker="s", color=c, mec="k", ms=7, zorder=5)
        ax.annotate(f"this model: N = {n_model}, bound {_union_text(n_model, delta, theta)}", (n_model, n_model * p),
                    textcoords="offset points", xytext=(8, -4), ha="left", va="top", fontsize=8, color=c)
    ceiling = min(ceiling, 1e6)
    ax.axhspan(1.0, ceiling * 10, color=C_OUTSIDE, alpha=0.18, lw=0)
    ax.axhline(1.0, color="k", lw=1)
    ax.text(0.015, 0.975, "grey: bound ≥ 1, says nothing", fontsize=8, ha="left", va="top", transform=ax.transAxes,
            bbox={"fc": "white", "ec": "none", "alpha": 0.8, "pad": 2})
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(1, top_n)
    ax.set_ylim(max(1e-12, floor / 3), ceiling)
    ax.set_xlabel("number of instances N (same mix of subsystems)")
    ax.set_ylabel("certified failure bound N (δ_i + θ_i)")
    ax.set_title(title or "Sound union bound against N")
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(fontsize=8, loc="lower right", framealpha=0.95)
    return _save(fig, path)


def plot_brackets(rows: list, path, title: str = "") -> Path:
    """One interval per event: its failure probability lies in ``[lower, upper]``.

    ``rows`` holds ``(label, lower, upper, certified, frequency)``: the witnessed (statistical)
    lower bound, the certified upper bound (1 when nothing is certified; ``certified`` False),
    and the Monte Carlo frequency of the event from random initial pairs (or None).  The x axis
    is logarithmic when some end point is small.

    The PNG is written to ``path`` (returned) with ``title`` above it.
    """
    from matplotlib.lines import Line2D

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.6, 1.9 + 0.75 * len(rows)), constrained_layout=True)
    ends = [v for _, lo, hi, _, f in rows for v in (lo, hi, f) if v is not None and v > 0]
    log = bool(ends) and min(ends) < 0.02
    left = 10 ** math.floor(math.log10(min(ends) / 3)) if log else 0.0
    for y, (label, lo, hi, certified, freq) in enumerate(rows):
        lo_plot = max(lo, left) if log else lo
        color = "#1f77b4" if certified else C_OUTSIDE
        ax.plot([lo_plot, hi], [y, y], color=color, lw=9, alpha=0.55, solid_capstyle="butt")
        ax.plot([lo_plot], [y], marker="|", ms=20, mew=2.5, color="k")
        ax.plot([hi], [y], marker="|", ms=20, mew=2.5, color="#1f77b4" if certified else "k")
        upper = f"certified ≤ {_up(hi)}" if certified else "nothing certified (1)"
        narrow = (math.log10(hi / lo_plot) < 0.4) if log else (hi - lo_plot < 0.2)
        if narrow:  # one label beside the interval
            right = not log and hi < 0.6
            ax.annotate(f"witnessed ≥ {_down(lo)}, {upper}", (hi if right else lo_plot, y),
                        textcoords="offset points",
                        xytext=(8, 0) if right else (-8, 0), ha="left" if right else "right", va="center", fontsize=8)
        else:
            ax.annotate(f"witnessed ≥ {_down(lo)}", (lo_plot, y), textcoords="offset points", xytext=(3, 12),
                        ha="left", fontsize=8)
            ax.annotate(upper, (hi, y), textcoords="offset points", xytext=(-3, -19), ha="right", fontsize=8)
        if freq is not None:
            ax.plot([max(freq, left) if log else freq], [y], marker="D", ms=7, color="#9467bd", mec="k", mew=0.6,
                    zorder=5)
    ax.set_yticks(range(len(rows)), [r[0] for r in rows], fontsize=9)
    ax.set_ylim(len(rows) - 0.4, -0.7)
    if log:
        ax.set_xscale("log")
        ax.set_xlim(left, 1.6)
    else:
        ax.set_xlim(-0.03, 1.03)
    ax.set_xlabel("failure probability of the event" + (" (log scale; 0 drawn at the left edge)" if log else ""))
    ax.grid(True, axis="x", alpha=0.3)
    fig.legend(handles=[Line2D([], [], color="#1f77b4", lw=9, alpha=0.55, label="[witnessed, certified]"),
                        Line2D([], [], color=C_OUTSIDE, lw=9, alpha=0.55, label="[witnessed, 1]: no certificate"),
                        Line2D([], [], ls="", marker="D", color="#9467bd", mec="k",
                               label="Monte Carlo frequency (random I0 draws)")],
               fontsize=8, loc="outside lower center", ncol=3, frameon=False)
    ax.set_title(title or "Where each failure probability lies")
    return _save(fig, path)


def barrier_plane(barrier, subsystem: Subsystem) -> tuple | None:
    """``(names, over estimates)`` when ``barrier`` depends only on the two states of
    ``subsystem`` or only on their two estimates (None otherwise: not drawable over ``X``)."""
    if barrier is None or len(subsystem.states) != 2:
        return None
    used = set(barrier.used_variables())
    states = tuple(subsystem.states)
    estimates = tuple(hat(s) for s in states)
    for names, is_hat in ((states, False), (estimates, True)):
        if used <= set(names):
            return names, is_hat
    return None


def plot_barrier_levels(barrier, subsystem: Subsystem, path, gamma: float, lam: float = 1.0,
                        epsilon: float | None = None, title: str = "") -> Path:
    """Level sets of ``barrier`` (a Polynomial of the two states, or of their two estimates)
    over ``X``, with ``X_a``, ``X_b`` (and ``X_b^eps`` when ``epsilon`` is given) and the levels
    ``gamma`` (the initial level, green) and ``lam`` (the unsafe level, red) drawn.

    ``subsystem`` gives ``X``, ``X_a`` and ``X_b``; the PNG is written to ``path`` (returned) with
    ``title`` above it.
    """
    plt = _pyplot()
    plane = barrier_plane(barrier, subsystem)
    if plane is None:
        raise ModelError(f"the barrier of {subsystem.name!r} is not a function of two states or two estimates")
    names, is_hat = plane
    X = subsystem.state_set
    gx = np.linspace(X.lower[0], X.upper[0], 241)
    gy = np.linspace(X.lower[1], X.upper[1], 241)
    xx, yy = np.meshgrid(gx, gy)
    points = {v: 0.0 for v in barrier.variables}
    points[names[0]], points[names[1]] = xx, yy
    values = np.asarray(barrier.evaluate(points), dtype=float)
    fig, ax = plt.subplots(figsize=(7.6, 6.0), constrained_layout=True)
    vmin = float(values.min())
    top = max(lam * 1.5, gamma * 1.5)
    levels = np.unique(np.concatenate([np.linspace(min(vmin, 0.0), lam, 11), np.linspace(lam, top, 4)]))
    filled = ax.contourf(xx, yy, np.minimum(values, top), levels=levels, cmap="viridis", extend="max")
    cbar = fig.colorbar(filled, ax=ax)
    cbar.set_label("B" + ("(x̂)" if is_hat else "(x)") + f"  (clipped at {top:.3g})")
    ax.contour(xx, yy, values, levels=[gamma], colors=[C_INITIAL], linewidths=2)
    ax.contour(xx, yy, values, levels=[lam], colors=[C_UNSAFE], linewidths=2)
    from matplotlib.lines import Line2D

    handles = _draw_sets(ax, subsystem, subsystem.initial_estimate_set if is_hat else None, epsilon, is_hat)
    handles += [Line2D([], [], color=C_INITIAL, lw=2, label=f"B = γ = {gamma:.4g}"),
                Line2D([], [], color=C_UNSAFE, lw=2, label=f"B = λ = {lam:.4g}")]
    pad = 0.03 * (X.upper - X.lower)
    ax.set_xlim(X.lower[0] - pad[0], X.upper[0] + pad[0])
    ax.set_ylim(X.lower[1] - pad[1], X.upper[1] + pad[1])
    ax.set_xlabel(names[0])
    ax.set_ylabel(names[1])
    ax.set_title(title or f"Barrier level sets over X: {subsystem.name}")
    fig.legend(handles=handles, fontsize=8, loc="outside lower center", ncol=4, frameon=False)
    return _save(fig, path)


def _slug(text: str) -> str:
    out = "".join(ch if ch.isalnum() else "_" for ch in str(text))[:40].strip("_")
    return out or "subsystem"


def bracket_rows(result) -> list:
    """The rows of :func:`plot_brackets` from a run: one per sound guarantee with a bracket.

    ``result`` is the run's :class:`~netbarrier.orchestration.result.RunResult`.
    """
    rows = []
    for g in result.guarantees:
        if not g.sound or not g.bracket:
            continue
        lo, hi = g.bracket
        block = result.monte_carlo.get(g.approach)
        mc = None if block is None else block.events.get(g.event_id)
        rows.append((f"{g.approach}: {g.event_id}", float(lo), float(hi), g.verified,
                     None if mc is None else float(mc.frequency)))
    return rows


def bound_series(result) -> dict:
    """``{approach: (N, mean delta_i, mean theta_i)}`` of the approaches whose local certificates
    all verified (the input of :func:`plot_bound_vs_n`).

    ``result`` is the run's :class:`~netbarrier.orchestration.result.RunResult` (its local
    certificates and estimation-error bounds).
    """
    def key(entry):
        return entry.type_name, tuple(entry.parameters.items())

    series = {}
    for approach in dict.fromkeys(result.approaches):
        locs = [c for c in result.local_certificates if c.approach is approach]
        if not locs or not all(c.verified for c in locs):
            continue
        thetas = {key(s): (s.theta.value if s.verified else 1.0) for s in result.estimation_errors
                  if s.approach is approach}
        n = sum(c.instances for c in locs)
        delta = sum(c.instances * c.delta_i for c in locs) / n
        theta = sum(c.instances * thetas.get(key(c), 0.0) for c in locs) / n
        series[f"approach {approach}"] = (n, delta, theta)
    return series


def report_figures(result, out) -> tuple[dict, list]:
    """The summary figures of a run in ``out``: the brackets, the bound against N and the barrier
    level sets of each 2-D subsystem.  Returns ``({title: path}, errors)``: a figure that fails
    is left out and its error is listed (a figure never costs the run its certificates).

    ``result`` is the run's :class:`~netbarrier.orchestration.result.RunResult` and ``out`` the
    output directory.  The level sets need the barrier polynomials, which only the runtime fields
    (``reports``, ``networks``, ``model``) carry: a result read back from JSON gets the brackets and
    the bound against N only.
    """
    out = Path(out)
    figures, errors = {}, []

    def attempt(title, make):
        try:
            figures[title] = make()
        except Exception as exc:  # noqa: BLE001 - reported in the report's warnings
            errors.append(f"figure {title!r} failed: {type(exc).__name__}: {exc}")

    rows = bracket_rows(result)
    if rows:
        attempt("Failure-probability bracket per event", lambda: plot_brackets(rows, out / "brackets.png"))
    series = bound_series(result)
    if series:
        attempt("Sound bound against N", lambda: plot_bound_vs_n(series, out / "bound_vs_n.png"))
    for rep in result.reports:
        network, approach = result.networks[rep.approach], Approach.parse(rep.approach, "approach")
        first = {}
        for name, type_name, params in result.model.instances:
            first.setdefault((type_name, params), name)
        for type_name, params, count, r in rep.locals:
            if not r.verified or (type_name, params) not in first:
                continue
            sub = network.instances[network.index(first[(type_name, params)])].subsystem
            if barrier_plane(r.barrier, sub) is None:
                continue
            label = type_name + ("" if not params else " " + ", ".join(f"{k}={v:g}" if isinstance(v, float)
                                                                         else f"{k}={v}" for k, v in params))
            c = r.constants
            eps = r.options.epsilon if approach is Approach.B else None
            path = out / f"barrier_{approach}_{_slug(label)}.png"
            if any(p == path for p in figures.values()):
                continue
            varying = CertificateKind.parse(r.options.kind, "kind") is CertificateKind.TIME_VARYING
            attempt(f"Approach {approach}: barrier level sets, {label}",
                    lambda r=r, sub=sub, c=c, eps=eps, path=path, label=label, varying=varying: plot_barrier_levels(
                        r.barrier, sub, path, c.initial_level, c.unsafe_level, eps,
                        f"Approach {approach} barrier over X: {label}"
                        + (" (B_0 of the time-varying kind)" if varying else "")))
            if sum(1 for k in figures if k.startswith(f"Approach {approach}: barrier")) >= 4:
                break  # a heterogeneous network draws the first few only
    return figures, errors


def run_figures(result, out, lanes=None) -> tuple[dict, list]:
    """Every figure of a run in ``out``: the summary figures (:func:`report_figures`) first, then
    each controller's recorded runs (:func:`trajectory_figures`); ``({title: path}, errors)``.

    ``result`` is the run's :class:`~netbarrier.orchestration.result.RunResult`; the runs come from
    its runtime ``simulations`` and ``networks`` (none after ``from_json``).  ``lanes`` (a
    :class:`~netbarrier.orchestration.lanes.Lanes`, default None: here) draws the controllers' runs side by side.
    """
    from ..orchestration.lanes import Call, Lanes

    out = Path(out)
    trajectories, errors = {}, []
    calls = []
    for approach, simulation in result.simulations.items():
        network = result.networks[approach]
        inst = network.instances[network.index(simulation.recorded)]
        calls.append(Call(trajectory_figures, (simulation, inst.subsystem, out, approach)))
    for drawn, failed in (lanes or Lanes(1)).map(calls):
        trajectories.update(drawn)
        errors += failed
    figures, failed = report_figures(result, out)
    figures.update(trajectories)
    return figures, errors + failed


def trajectory_figures(result: MonteCarloResult, subsystem: Subsystem, out, approach: str) -> tuple[dict, list]:
    """The recorded runs of controller ``approach``: against time (``trajectories_<approach>.png``)
    and, for two states, in the state plane (``state_plane_<approach>.png``); ``({title: path},
    errors)`` like :func:`report_figures`.

    ``result`` is the Monte Carlo result of that controller with recorded runs of ``subsystem``
    (the one whose runs were recorded); the PNGs are written in the directory ``out``.
    """
    out = Path(out)
    runs = 0 if result.states is None else result.states.shape[0]
    who = f"controller {approach}, {result.recorded}: {runs} noise realisations"
    figures, errors = {}, []
    makers = [(f"Controller {approach}: trajectories against time",
               lambda: plot_trajectories(result, subsystem, out / f"trajectories_{approach}.png", who))]
    if len(subsystem.states) == 2:
        makers.insert(0, (f"Controller {approach}: runs in the state plane",
                          lambda: plot_state_plane(result, subsystem, out / f"state_plane_{approach}.png", who)))
    for title, make in makers:
        try:
            figures[title] = make()
        except Exception as exc:  # noqa: BLE001 - reported in the report's warnings
            errors.append(f"figure {title!r} failed: {type(exc).__name__}: {exc}")
    return figures, errors
