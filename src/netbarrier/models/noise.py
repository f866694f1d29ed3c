"""Noise models with exact moments and seeded sampling.

=======================  =====================================================================
model                    ``E[s^beta]``
=======================  =====================================================================
``GaussianNoise``        ``s = mean + L eta`` with ``L L^T = covariance``, ``eta ~ N(0, I)``;
                         the polynomial ``prod_j s_j^beta_j`` is expanded in ``eta`` and
                         ``E[eta^k] = (k-1)!!`` (even ``k``) is applied term by term
``UniformNoise``         independent coordinates, ``E[s^k] = (hi^{k+1} - lo^{k+1}) / ((k+1)(hi-lo))``
``MomentTableNoise``     the user's table; a missing multi-index is an error, never a guess
=======================  =====================================================================

Every model also offers :meth:`expectation`, which takes a polynomial in the
noise variables (and others) to its exact mean.  No module state, no global
random state: sampling takes a ``numpy.random.Generator`` (or a seed).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from ..errors import CannotSample, ModelError
from ..math import Polynomial, expectation, gaussian_moments, independent_moments


def _vector(values, name) -> np.ndarray:
    out = np.atleast_1d(np.asarray(values, dtype=float))
    if out.ndim != 1 or not np.all(np.isfinite(out)):
        raise ModelError(f"{name} must be a finite vector, got {values!r}")
    return out


@dataclass(frozen=True, eq=False)
class GaussianNoise:
    """``N(mean, covariance)`` (full covariance, possibly singular but PSD)."""

    mean: np.ndarray
    covariance: np.ndarray

    def __post_init__(self):
        mean = _vector(self.mean, "Gaussian mean")
        cov = np.atleast_2d(np.asarray(self.covariance, dtype=float))
        if cov.shape != (mean.size, mean.size):
            raise ModelError(f"covariance must be {mean.size}x{mean.size} to match the mean, got {cov.shape}")
        if not np.all(np.isfinite(cov)) or not np.allclose(cov, cov.T, rtol=0, atol=1e-12 * max(1, np.abs(cov).max(initial=0.0))):
            raise ModelError("covariance must be a finite symmetric matrix")
        eig = np.linalg.eigvalsh((cov + cov.T) / 2)
        if eig.size and eig[0] < -1e-12 * max(1.0, eig[-1]):
            raise ModelError(f"covariance must be positive semidefinite (smallest eigenvalue {eig[0]:.3g})")
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "covariance", (cov + cov.T) / 2)

    @classmethod
    def from_std(cls, std, mean=None) -> "GaussianNoise":
        """Independent coordinates of standard deviations ``std`` (``>= 0``) around ``mean`` (default 0): a diagonal covariance."""
        std = _vector(std, "Gaussian std")
        if np.any(std < 0):
            raise ModelError(f"Gaussian std must be >= 0, got {std.tolist()}")
        mean = np.zeros_like(std) if mean is None else _vector(mean, "Gaussian mean")
        return cls(mean, np.diag(std**2))

    @property
    def dim(self) -> int:
        """The number of noise coordinates."""
        return self.mean.size

    @property
    def factor(self) -> np.ndarray:
        """``L`` with ``L L^T = covariance`` (eigen-factor, so singular covariances work)."""
        eig, vec = np.linalg.eigh(self.covariance)
        return vec * np.sqrt(np.clip(eig, 0.0, None))

    def is_diagonal(self) -> bool:
        """Whether the covariance is diagonal (independent coordinates: the moments are products)."""
        return bool(np.all(self.covariance == np.diag(np.diag(self.covariance))))

    def support(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The smallest box holding every sample, or None when unbounded (any positive variance)."""
        if np.any(np.diag(self.covariance) > 0):
            return None
        return self.mean.copy(), self.mean.copy()

    @property
    def can_sample(self) -> bool:
        """Whether :meth:`sample` can draw from this model.  Always: a Gaussian is drawn with numpy."""
        return True

    def sample(self, shape, rng) -> np.ndarray:
        """``shape`` draws (an int or a tuple; each a vector of ``dim``) from ``N(mean, covariance)``, with the Generator or seed ``rng``."""
        rng = np.random.default_rng(rng)
        shape = (shape,) if np.isscalar(shape) else tuple(shape)
        eta = rng.standard_normal(shape + (self.dim,))
        if self.is_diagonal():
            return self.mean + eta * np.sqrt(np.diag(self.covariance))
        return self.mean + eta @ self.factor.T

    def expectation(self, poly, noise_variables):
        """``E_s[poly]``: the exact mean of ``poly`` over the noise.

        ``noise_variables`` name the noise coordinates of ``poly``, in the order of this model's
        coordinates; the other variables of ``poly`` stay symbolic.  Returns a
        polynomial of ``poly``'s kind (numeric or parametric) over those other variables.
        """
        noise_variables = tuple(noise_variables)
        if self.is_diagonal():
            return expectation(poly, noise_variables, gaussian_moments(self.mean, np.sqrt(np.diag(self.covariance))))
        eta_names = tuple(f"__eta{k}" for k in range(self.dim))
        space = tuple(v for v in poly.variables if v not in noise_variables) + eta_names
        factor = self.factor
        subs = {}
        for name in poly.variables:
            if name in noise_variables:
                j = noise_variables.index(name)
                s = Polynomial.constant(self.mean[j], space)
                for k in range(self.dim):
                    if factor[j, k] != 0:
                        s = s + factor[j, k] * Polynomial.variable(eta_names[k], space)
                subs[name] = s
            else:
                subs[name] = Polynomial.variable(name, space)
        return expectation(poly.compose(subs), eta_names, gaussian_moments(np.zeros(self.dim), np.ones(self.dim)))

    def moments(self, multi_indices) -> np.ndarray:
        """The moments ``E[s^beta]``, one per row ``beta`` of ``multi_indices`` (an integer array with one column per coordinate).

        Exact (the Gaussian moments, through :meth:`expectation`).
        """
        names = tuple(f"__s{k}" for k in range(self.dim))
        out = []
        for row in np.atleast_2d(np.asarray(multi_indices, dtype=np.int64)):
            mono = Polynomial(names, row.reshape(1, -1), [1.0])
            out.append(self.expectation(mono, names).constant_term())
        return np.array(out)


@dataclass(frozen=True, eq=False)
class UniformNoise:
    """Independent uniform coordinates on the box ``[lower, upper]``."""

    lower: np.ndarray
    upper: np.ndarray

    def __post_init__(self):
        lower, upper = _vector(self.lower, "uniform lower bound"), _vector(self.upper, "uniform upper bound")
        if lower.shape != upper.shape:
            raise ModelError(f"uniform bounds have {lower.size} and {upper.size} entries; they must match")
        if np.any(lower > upper):
            raise ModelError(f"uniform box is empty: lower {lower.tolist()} exceeds upper {upper.tolist()}")
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)

    @property
    def dim(self) -> int:
        """The number of noise coordinates."""
        return self.lower.size

    def _univariate(self, j):
        lo, hi = self.lower[j], self.upper[j]

        def moment(k: int) -> float:
            if hi == lo:
                return lo**k
            return (hi ** (k + 1) - lo ** (k + 1)) / ((k + 1) * (hi - lo))

        return moment

    def moments(self, multi_indices) -> np.ndarray:
        """The moments ``E[s^beta]``, one per row ``beta`` of ``multi_indices`` (an integer array with one column per coordinate).

        Products of the univariate moments ``(hi^(k+1) - lo^(k+1)) / ((k+1)(hi - lo))``.
        """
        return independent_moments([self._univariate(j) for j in range(self.dim)])(np.atleast_2d(multi_indices))

    def expectation(self, poly, noise_variables):
        """``E_s[poly]``: the exact mean of ``poly`` over the noise.

        ``noise_variables`` name the noise coordinates of ``poly``, in the order of this model's
        coordinates; the other variables of ``poly`` stay symbolic.  Returns a
        polynomial of ``poly``'s kind (numeric or parametric) over those other variables.
        """
        return expectation(poly, tuple(noise_variables), self.moments)

    def support(self) -> tuple[np.ndarray, np.ndarray]:
        """The box ``[lower, upper]`` itself."""
        return np.array(self.lower, dtype=float), np.array(self.upper, dtype=float)

    @property
    def can_sample(self) -> bool:
        """Whether :meth:`sample` can draw from this model.  Always: a uniform box is drawn with numpy."""
        return True

    def sample(self, shape, rng) -> np.ndarray:
        """``shape`` draws (an int or a tuple; each a vector of ``dim``) uniform on ``[lower, upper]``, with the Generator or seed ``rng``."""
        rng = np.random.default_rng(rng)
        shape = (shape,) if np.isscalar(shape) else tuple(shape)
        return self.lower + (self.upper - self.lower) * rng.random(shape + (self.dim,))


@dataclass(frozen=True, eq=False)
class MomentTableNoise:
    """User-given moments ``{multi-index: E[s^beta]}`` and, optionally, samples to draw from.

    ``E[s^0] = 1`` is implied.  Sampling draws rows of ``samples`` with replacement.

    Attributes
    ----------
    table : mapping of tuple to float
        ``{beta: E[s^beta]}``, one multi-index (a tuple of ``dim`` exponents) per moment.
    dim : int
        The number of noise coordinates.
    samples : ndarray or None
        Rows to draw from when simulating (``(n, dim)``); None: the noise cannot be sampled.
    """

    table: Mapping[tuple, float]
    dim: int
    samples: np.ndarray | None = field(default=None)

    def __post_init__(self):
        table = {}
        for key, value in dict(self.table).items():
            key = tuple(int(k) for k in key)
            if len(key) != self.dim or min(key, default=0) < 0:
                raise ModelError(f"moment table key {key} must be {self.dim} non-negative integers")
            if not np.isfinite(value):
                raise ModelError(f"moment table value for {key} must be finite")
            table[key] = float(value)
        table.setdefault((0,) * self.dim, 1.0)
        object.__setattr__(self, "table", table)
        if self.samples is not None:
            samples = np.atleast_2d(np.asarray(self.samples, dtype=float))
            if samples.shape[1] != self.dim:
                raise ModelError(f"noise samples must have {self.dim} columns, got {samples.shape[1]}")
            object.__setattr__(self, "samples", samples)

    def moments(self, multi_indices) -> np.ndarray:
        """The moments ``E[s^beta]``, one per row ``beta`` of ``multi_indices`` (an integer array with one column per coordinate).

        Read from the table; a missing multi-index is a ModelError naming it, never a guess.
        """
        out = []
        for row in np.atleast_2d(np.asarray(multi_indices, dtype=np.int64)).tolist():
            key = tuple(row)
            if key not in self.table:
                raise ModelError(f"the moment table has no entry for E[s^{key}], which the condition needs")
            out.append(self.table[key])
        return np.array(out)

    def expectation(self, poly, noise_variables):
        """``E_s[poly]``: the exact mean of ``poly`` over the noise.

        ``noise_variables`` name the noise coordinates of ``poly``, in the order of this model's
        coordinates; the other variables of ``poly`` stay symbolic.  Returns a
        polynomial of ``poly``'s kind (numeric or parametric) over those other variables.

        Every moment the expansion needs must be in the table.
        """
        return expectation(poly, tuple(noise_variables), self.moments)

    def support(self) -> None:
        """Unknown: a moment table does not bound the samples."""
        return None

    @property
    def can_sample(self) -> bool:
        """Whether :meth:`sample` can draw from this model.  Only with ``samples`` (rows drawn with replacement); the moments alone do not define a sampler."""
        return self.samples is not None

    def sample(self, shape, rng) -> np.ndarray:
        """``shape`` draws (an int or a tuple) of rows of ``samples``, with replacement, with the Generator or seed ``rng``; ModelError without samples."""
        if self.samples is None:
            raise CannotSample("this moment-table noise has no samples to simulate with (its moments define no "
                               "sampler)")
        rng = np.random.default_rng(rng)
        shape = (shape,) if np.isscalar(shape) else tuple(shape)
        return self.samples[rng.integers(0, self.samples.shape[0], size=shape)]


Noise = GaussianNoise | UniformNoise | MomentTableNoise
