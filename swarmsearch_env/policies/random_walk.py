"""Random walk and Levy walk: uninformed search baselines with the same avoidance.

A robot drives straight legs at its speed cap in uniformly random directions.
Leg lengths are exponential (random walk) or power-law, ``p(l) ~ l^-mu`` for
``l >= min_leg`` (Levy walk, mu in (1, 3]), cut at ``max_leg``. A robot that is
blocked by an obstacle for ``turn_after`` seconds starts a new leg. Fitness and
the shared bests are ignored.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .base import MotionConfig, ObservationBatch, SwarmPolicy, exponential_legs, leg_directions

LEG_DISTRIBUTIONS = ("exponential", "levy")


@dataclass(frozen=True)
class RandomWalkConfig(MotionConfig):
    """Parameters of the random / Levy walk (SI units); limits and avoidance inherited."""

    legs: str = "exponential"  # or "levy"
    mean_leg: float = 0.6  # m, mean of the exponential leg length
    levy_mu: float = 2.0  # power-law exponent of the Levy walk
    min_leg: float = 0.2  # m, shortest Levy leg
    max_leg: float = 3.0  # m, longest leg
    turn_after: float = 1.0  # s blocked before a new leg starts


class RandomWalkPolicy(SwarmPolicy):
    """Straight legs in random directions with exponential or power-law lengths."""

    name = "random-walk"

    def __init__(self, env: Any, config: RandomWalkConfig = RandomWalkConfig()) -> None:
        """The random walk of the robots of ``env``.

        Args:
            env: a :class:`~.base.SwarmSpec` or anything :meth:`~.base.SwarmSpec.of` takes.
            config: the leg, limits and avoidance parameters.

        Raises:
            ValueError: for ``legs`` not in ``LEG_DISTRIBUTIONS``, ``levy_mu`` <= 1, or a bad
                ``heading_mode``.
        """
        if config.legs not in LEG_DISTRIBUTIONS:
            raise ValueError(f"legs must be one of {LEG_DISTRIBUTIONS}, got {config.legs!r}")
        if not config.levy_mu > 1.0:
            raise ValueError(f"levy_mu must be > 1, got {config.levy_mu}")
        super().__init__(env, config)
        self.config = config
        self.direction = np.zeros((self.n, 2))
        self.remaining = np.zeros(self.n)  # m left on the current leg
        self.blocked_time = np.zeros(self.n)

    def reset_search(self, rows: np.ndarray) -> None:
        """Drop the current legs of ``rows`` (a new one starts at their next step).

        Args:
            rows: int rows of the state arrays.
        """
        self.direction[rows] = 0.0
        self.remaining[rows] = 0.0
        self.blocked_time[rows] = 0.0

    def _leg_lengths(self, u: np.ndarray) -> np.ndarray:
        cfg = self.config
        if cfg.legs == "levy":  # inverse CDF of the Pareto law with exponent mu
            length = cfg.min_leg * (1.0 - u) ** (-1.0 / (cfg.levy_mu - 1.0))
            return np.minimum(length, cfg.max_leg)
        return exponential_legs(u, cfg.mean_leg, cfg.max_leg)

    def desired_velocity(self, batch: ObservationBatch) -> np.ndarray:
        """The current leg at the speed cap; a new leg when it is used up or blocked for
        ``turn_after`` s.

        Args:
            batch: the observations of the N robots that act now.

        Returns:
            (N, 2) arena-frame velocities, m/s, of length ``max_speed``.
        """
        idx, cfg = batch.index, self.config
        draws = self.draw(idx, lambda g, n: g.random((2, n)), axis=1)  # each robot its own
        blocked = self.avoidance.blocked[idx]
        self.blocked_time[idx] = np.where(blocked, self.blocked_time[idx] + self.control_dt, 0.0)
        new_leg = (self.remaining[idx] <= 0.0) | (self.blocked_time[idx] >= cfg.turn_after)
        fresh = leg_directions(draws[0])
        self.direction[idx] = np.where(new_leg[:, None], fresh, self.direction[idx])
        self.remaining[idx] = np.where(new_leg, self._leg_lengths(draws[1]), self.remaining[idx])
        self.blocked_time[idx] = np.where(new_leg, 0.0, self.blocked_time[idx])
        self.remaining[idx] -= cfg.max_speed * self.control_dt
        return cfg.max_speed * self.direction[idx]


class LevyWalkPolicy(RandomWalkPolicy):
    """The random walk with power-law leg lengths (``legs="levy"``)."""

    name = "levy-walk"

    def __init__(self, env: Any, config: RandomWalkConfig = RandomWalkConfig(legs="levy")) -> (
        None
    ):
        """The Levy walk of the robots of ``env``.

        Args:
            env: a :class:`~.base.SwarmSpec` or anything :meth:`~.base.SwarmSpec.of` takes.
            config: the leg, limits and avoidance parameters (``legs="levy"`` by default).

        Raises:
            ValueError: as :class:`RandomWalkPolicy`.
        """
        super().__init__(env, config)
