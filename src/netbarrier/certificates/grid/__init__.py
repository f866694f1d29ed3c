"""Grid (interval-MDP) certificates of one subsystem (SPEC 2.5).

==============================  ===========================================================================
step                            module
==============================  ===========================================================================
the closed loop in grid form    :mod:`.model`: ``z+ = m(z, w, wh) + noise``, independent coordinates
one-dimensional probabilities   :mod:`.probability`: Gaussian / uniform slab probabilities over a mean
                                range, outward rounded (quasi-concavity of log-concave convolutions)
the interval Markov chain       :mod:`.abstraction`: rectilinear partition, sparse interval rows, exits
factored transitions            :mod:`.factored`: per-coordinate marginal intervals, the nested step (SPEC 2.5.1)
robust value iteration          :mod:`.value`: sorted-greedy pivot, the LP dual as the sound value
refinement and the result       :mod:`.certify`: :func:`certify_grid`, :class:`GridResult`
independent check               :mod:`.validate`: exact rationals and ``arb`` balls on sampled rows
==============================  ===========================================================================
"""

from .abstraction import Partition, abstraction, uniform_partition
from .certify import GRID_THEOREM, GridResult, certify_grid, describe_grid, grid_unavailable
from .model import GridModel, GridUnavailable, grid_model
from .probability import slab_probability_bounds
from .validate import validate_grid
from .value import IntervalRows, bellman_upper, robust_value_iteration

__all__ = ["GRID_THEOREM", "GridResult", "certify_grid", "describe_grid", "grid_unavailable", "GridModel", "GridUnavailable",
           "grid_model", "Partition", "abstraction", "uniform_partition", "slab_probability_bounds",
           "validate_grid", "IntervalRows", "bellman_upper", "robust_value_iteration"]
