"""Scalar probability distributions a Monte Carlo campaign draws its uncertain quantities from.

Each is a frozen dataclass with ``sample(rng)`` (one float from an injected
:class:`numpy.random.Generator`) and ``support`` (the closed interval every draw lies in):

- :class:`Uniform` ``U(low, high)``: ``low + (high - low) u``, u ~ U[0, 1);
- :class:`Normal` ``N(mean, std^2)``, clipped to ``[low, high]`` when given (a clipped, not truncated,
  normal: the mass beyond a bound sits on the bound);
- :class:`LogUniform`: ``exp(U(ln low, ln high))``, for scale quantities (0 < low < high);
- :class:`Choice`: one of ``values`` with probabilities ``weights`` (default equal);
- :class:`Fixed`: always ``value``.

Pure arithmetic; no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Protocol

import numpy as np

__all__ = ["Distribution", "Uniform", "Normal", "LogUniform", "Choice", "Fixed"]


class Distribution(Protocol):
    """What a campaign needs of a distribution."""

    def sample(self, rng: np.random.Generator) -> float: ...

    @property
    def support(self) -> tuple[float, float]: ...


@dataclass(frozen=True)
class Uniform:
    """U(low, high)."""

    low: float
    high: float

    def sample(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.low, self.high))

    @property
    def support(self) -> tuple[float, float]:
        return (self.low, self.high)


@dataclass(frozen=True)
class Normal:
    """N(mean, std^2), clipped to [low, high] (None: unbounded on that side)."""

    mean: float
    std: float
    low: Optional[float] = None
    high: Optional[float] = None

    def sample(self, rng: np.random.Generator) -> float:
        x = float(rng.normal(self.mean, self.std))
        if self.low is not None:
            x = max(x, self.low)
        if self.high is not None:
            x = min(x, self.high)
        return x

    @property
    def support(self) -> tuple[float, float]:
        return (-math.inf if self.low is None else self.low, math.inf if self.high is None else self.high)


@dataclass(frozen=True)
class LogUniform:
    """exp(U(ln low, ln high)), 0 < low < high."""

    low: float
    high: float

    def sample(self, rng: np.random.Generator) -> float:
        return float(math.exp(rng.uniform(math.log(self.low), math.log(self.high))))

    @property
    def support(self) -> tuple[float, float]:
        return (self.low, self.high)


@dataclass(frozen=True)
class Choice:
    """One of ``values``, with probabilities ``weights`` (normalised; None: equal)."""

    values: tuple[float, ...]
    weights: Optional[tuple[float, ...]] = None

    def sample(self, rng: np.random.Generator) -> float:
        p = None
        if self.weights is not None:
            w = np.asarray(self.weights, dtype=float)
            p = w / w.sum()
        return float(self.values[int(rng.choice(len(self.values), p=p))])

    @property
    def support(self) -> tuple[float, float]:
        return (min(self.values), max(self.values))


@dataclass(frozen=True)
class Fixed:
    """Always ``value`` (draws nothing from the generator)."""

    value: float

    def sample(self, rng: np.random.Generator) -> float:
        return float(self.value)

    @property
    def support(self) -> tuple[float, float]:
        return (self.value, self.value)
