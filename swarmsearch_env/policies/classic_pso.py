"""Classic PSO (eqs. 16-18) as a robot policy: the baseline mechanical PSO improves on.

The particle "velocity" is used directly as the displacement of one iteration
(h = 1 iteration): the next waypoint is ``x^s + Delta x^{s+1}``. Nothing in the
update knows the robot's mass, drive or speed; the robot drives to the waypoint
as fast as its speed cap allows, with the same position control and obstacle
avoidance as mechanical PSO but no acceleration cap. By default the particle
is the textbook one (``anchor="particle"``): ``x^s`` is its previous waypoint,
wherever the robot got to; ``anchor="robot"`` re-anchors it at the robot, which
makes it mechanical PSO without the robot's limits (eq. 30).

The leader (own best = swarm best) gets the same random step as in mechanical
PSO (``explore_radius``), and stagnating particles explore as there, so that
the two differ only in the mechanics.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .base import MotionConfig, ObservationBatch, WaypointPolicy
from .mechanical_pso import leader_exploration, uniform_pairs
from .position_control import limit_speed


def classic_pso_update(x: np.ndarray, v: np.ndarray, x_self: np.ndarray, x_swarm: np.ndarray,
                       omega: float, c1: float, c2: float, r1: np.ndarray,
                       r2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One classic PSO iteration for N particles: returns (x^{s+1}, Delta x^{s+1}), (N, 2).

    ``v`` is the "velocity" Delta x^s (a displacement per iteration); ``r1, r2``
    are (N, 2) or (N, 1) uniform random factors (eq. 19).

    Args:
        x: (N, 2) particle positions x^s, m.
        v: (N, 2) displacements Delta x^s, m per iteration.
        x_self: (N, 2) each particle's own best position (``self_best``), m.
        x_swarm: (N, 2) the swarm best position (``swarm_best``) each particle knows, m.
        omega: the inertia weight.
        c1: the weight of the pull to ``self_best``.
        c2: the weight of the pull to ``swarm_best``.
        r1: (N, 2) or (N, 1) uniform random factors of the ``self_best`` term.
        r2: (N, 2) or (N, 1) uniform random factors of the ``swarm_best`` term.

    Returns:
        ``(x_next, v_next)``: (N, 2) positions x^{s+1} and displacements Delta x^{s+1}, m.
    """
    v_next = omega * v + c1 * r1 * (x_self - x) + c2 * r2 * (x_swarm - x)  # eq. 16
    x_next = x + v_next  # eq. 17
    return x_next, v_next


@dataclass(frozen=True)
class ClassicPSOConfig(MotionConfig):
    """Parameters of the classic PSO policy (SI units where physical); limits inherited."""

    dt: float = 1.0  # s, iteration period: the robot has this long to reach each waypoint
    omega: float = 0.729
    c1: float = 1.494
    c2: float = 1.494
    max_step: float | None = None  # m, optional clamp of |Delta x| (classic "v_max")
    random_per_dimension: bool = True
    initial_step: float = 0.0  # m, initial |Delta x| drawn uniformly up to this
    explore_radius: float = 0.3  # m, the leader's random step (as in mechanical PSO); 0 = off
    # s (None = never); every improvement counts and robots get a random force (mechanical
    # PSO: 10 s, a 5 % tolerance and straight legs that follow the walls they meet)
    stagnation_time: float | None = 20.0
    stagnation_radius: float = 1.0  # m, random step of a stagnating particle, per axis
    tracking_gain: float = 2.0  # 1/s
    max_accel: float | None = None  # no acceleration cap: nothing in classic PSO knows one
    # x^s of eq. 16-17: "particle", the previous waypoint (the textbook particle, which the
    # robot chases), or "robot", the robot's measured position
    anchor: str = "particle"


class ClassicPSOPolicy(WaypointPolicy):
    """Classic PSO waypoints (eqs. 16-17), driven to at full speed under obstacle avoidance."""

    name = "classic-pso"

    def __init__(self, env: Any, config: ClassicPSOConfig = ClassicPSOConfig()) -> None:
        """The classic PSO policy of the robots of ``env``.

        Args:
            env: a :class:`~.base.SwarmSpec` or anything :meth:`~.base.SwarmSpec.of` takes.
            config: the PSO, limits and avoidance parameters.

        Raises:
            ValueError: for a ``config.dt`` that is not a multiple of the control period,
                or a bad ``anchor`` or ``heading_mode``.
        """
        super().__init__(env, config, config.dt, config.tracking_gain, config.anchor)
        self.config = config
        self.displacement = np.zeros((self.n, 2))  # Delta x^s, m per iteration

    def reset_iterations(self, rows: np.ndarray) -> None:
        """Draw the initial displacements of ``rows``: random directions, lengths uniform up
        to ``initial_step``.

        Args:
            rows: int rows of the state arrays.
        """
        step = self.config.initial_step * self.draw(rows, lambda g, n: g.random(n))
        angle = self.draw(rows, lambda g, n: g.uniform(-np.pi, np.pi, n))
        self.displacement[rows] = step[:, None] * np.column_stack([np.cos(angle),
                                                                   np.sin(angle)])

    def iterate(self, batch: ObservationBatch, x: np.ndarray) -> np.ndarray:
        """One classic PSO iteration (eqs. 16-17), with the leader's and the stagnating
        particles' random steps.

        Args:
            batch: the observations of the N robots that iterate.
            x: (N, 2) particle positions x^s, m.

        Returns:
            (N, 2) the next waypoints x^s + Delta x^{s+1}, m.
        """
        idx, cfg = batch.index, self.config
        width = 2 if cfg.random_per_dimension else 1
        r = self.draw(idx, lambda g, n: g.random((2, n, width)), axis=1)
        explore = leader_exploration(self.draw(idx, uniform_pairs), batch, cfg.explore_radius,
                                     1.0)
        wander = self.draw(idx, uniform_pairs)
        if cfg.stagnation_time is not None:
            leader = batch.self_best_value <= batch.swarm_best_value  # explores anyway
            stuck = self.stagnating(batch, cfg.stagnation_time) & ~leader
            r = np.where(stuck[None, :, None], 0.0, r)
            explore = np.where(stuck[:, None], cfg.stagnation_radius * wander, explore)
        _, v_next = classic_pso_update(x, self.displacement[idx], batch.self_best,
                                       batch.swarm_best, cfg.omega, cfg.c1, cfg.c2, r[0], r[1])
        v_next = v_next + explore  # displacement of up to explore_radius per axis
        if cfg.max_step is not None:
            v_next = limit_speed(v_next, cfg.max_step)
        self.displacement[idx] = v_next
        return x + v_next  # eq. 17
