"""Trajectory figures in the style of the paper's Figs. 1-2 (PNG, matplotlib's Agg backend)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import ModelError
from .simulate import MonteCarloResult
from .systems import Subsystem


def plot_trajectories(result: MonteCarloResult, subsystem: Subsystem, path, title: str = "") -> Path:
    """One panel per state and per input over time, one line per recorded run, unsafe bands shaded.

    The shaded band of a state panel is the projection of each unsafe box on that
    coordinate; the input panel shades the complement of ``U``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if result.states is None or result.inputs is None:
        raise ModelError("the Monte Carlo result has no recorded trajectories (pass record=... to simulate)")
    names = list(subsystem.states) + list(subsystem.inputs)
    fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 3.4), constrained_layout=True)
    axes = np.atleast_1d(axes)
    t_states = np.arange(result.states.shape[1])
    t_inputs = np.arange(result.inputs.shape[1])
    for j, name in enumerate(subsystem.states):
        ax = axes[j]
        for box in subsystem.unsafe_set.boxes:
            ax.axhspan(box.lower[j], box.upper[j], color="tab:red", alpha=0.15, lw=0)
        ax.plot(t_states, result.states[:, :, j].T, lw=1)
        ax.set_xlabel("k")
        ax.set_ylabel(name)
        data = result.states[:, :, j]
        ax.set_ylim(min(subsystem.state_set.lower[j], data.min()), max(subsystem.state_set.upper[j], data.max()))
    for j, name in enumerate(subsystem.inputs):
        ax = axes[len(subsystem.states) + j]
        lo, hi = subsystem.input_set.lower[j], subsystem.input_set.upper[j]
        values = result.inputs[:, :, j]
        span = max(hi - lo, float(np.ptp(values)) if values.size else 0.0)
        ax.axhspan(lo - span, lo, color="tab:red", alpha=0.15, lw=0)
        ax.axhspan(hi, hi + span, color="tab:red", alpha=0.15, lw=0)
        ax.step(t_inputs, values.T, where="post", lw=1)
        ax.set_xlabel("k")
        ax.set_ylabel(name)
        ax.set_ylim(min(lo, values.min()) - 0.1 * span, max(hi, values.max()) + 0.1 * span)
    fig.suptitle((title or f"{result.recorded}: {result.states.shape[0]} noise realisations") +
                 "  (shaded: projections of X_b; outside U)")
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
