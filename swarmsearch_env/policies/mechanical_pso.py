"""Mechanical PSO (Tang & Eberhard 2013, Sec. 3.2, eqs. 20-30): the reference search policy.

Each robot is a point mass ``m_i`` (translation only, ``l_i = 0``, 2 dimensions)
pulled by three forces (eq. 28): a spring toward its own best position, a spring
toward the swarm (or neighbourhood) best, and a damper on its velocity,

    f1 = -h_f1 (x - x_self_best),  f2 = -h_f2 (x - x_swarm_best),  f3 = -h_f3 xdot,

with force factor matrices ``h_f1 = h1 diag(r1)``, ``h_f2 = h2 diag(r2)`` whose
random factors are drawn independently every iteration (like r of eq. 19), and
``h_f3 = h3 I``. Newton (eq. 25) and Euler forward (eq. 21) over one iteration
period ``dt`` give eq. 29,

    xdot^{s+1} = (I - dt M^-1 h_f3) xdot^s + dt M^-1 h_f1 (x_self - x^s)
                 + dt M^-1 h_f2 (x_swarm - x^s),
    x^{s+1}    = x^s + dt xdot^s        ("euler", eq. 29 as printed)
    x^{s+1}    = x^s + dt xdot^{s+1}    ("semi-implicit", as classic PSO's eq. 17).

The mechanical view lets the generated trajectory respect the robot: the
acceleration (force / mass) is capped at what the drive and traction deliver and
the velocity at the speed cap. With ``dt = 1 s`` and the mapping of eq. 30
(``dt M^-1 h_f1 <-> c1 r1``, ``dt M^-1 h_f2 <-> c2 r2``, ``I - dt M^-1 h_f3 <->
omega``) it is classic PSO exactly (see :func:`force_factors_from_classic`).

The robot tracks the trajectory segment by segment (position control), under
the avoidance layer; see :mod:`.base`. ``x^s`` is the robot's own position
estimate (the robot is the particle), the bests come from its observation.
Two additions to the paper: the leader, whose own best is the swarm best, feels
no force in eq. 28 and would stop, so it gets a random force
(:func:`leader_exploration`); and a robot told of no better swarm best for a
long time (the best is out of reach, e.g. where a failed robot stands, or a local
optimum behind a wall) drops the pulls and walks straight legs in random directions,
following the boundary of a wall or box it meets (the way out of a trap leads along
it), until the swarm best improves by more than a small share of itself.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .base import MotionConfig, ObservationBatch, WaypointPolicy, exponential_legs, leg_directions
from .position_control import limit_speed

INTEGRATORS = ("euler", "semi-implicit")
VELOCITY_SOURCES = ("trajectory", "measured", "odometry")
FITNESS_SAMPLING = ("step", "iteration")
STAGNATION_WALKS = ("walk", "wander", "wall")
WALL_RANGE = 0.25  # m, a walker ("wall") meeting a wall or box this near (gap) follows it
WALL_GAP = 0.1  # m, the gap a walker following a boundary holds from it
# m, a point seen this near the arena's edge is taken for the arena wall, not followed (IR
# points inferred between two rays lie up to about 0.1 m nearer than the wall itself)
ARENA_MARGIN = 0.15
WALL_REST = 2.0  # s, after a follow, a straight leg before the next boundary is followed


def force_factors_from_classic(omega: float, c1: float, c2: float, mass: np.ndarray,
                               dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Force factors (h1 N/m, h2 N/m, h3 N s/m), each (N,), equivalent to classic PSO, eq. 30.

    Classic PSO moves a particle by the displacement ``Delta x = h xdot`` per
    iteration (h = dt here). Matching eq. 29 to eqs. 16-17 in those terms gives
    ``dt M^-1 h1 = c1 / dt``, ``dt M^-1 h2 = c2 / dt`` (dt in seconds) and
    ``I - dt M^-1 h3 = omega``; at ``dt = 1 s`` this is eq. 30 as printed.

    Args:
        omega: classic PSO's inertia weight.
        c1: classic PSO's weight of the pull to ``self_best``.
        c2: classic PSO's weight of the pull to ``swarm_best``.
        mass: (N,) or scalar robot masses, kg.
        dt: the iteration period, s.

    Returns:
        ``(h1, h2, h3)``: the ``force_factor`` arrays, N/m, N/m and N s/m, each shaped as
        ``mass``.
    """
    m = np.asarray(mass, dtype=float)
    return m * c1 / dt**2, m * c2 / dt**2, m * (1.0 - omega) / dt


def mechanical_pso_forces(x: np.ndarray, xdot: np.ndarray, x_self_best: np.ndarray,
                          x_swarm_best: np.ndarray, h1: np.ndarray | float,
                          h2: np.ndarray | float, h3: np.ndarray | float, r1: np.ndarray,
                          r2: np.ndarray, r3: np.ndarray | float = 1.0) -> tuple[
                              np.ndarray, np.ndarray, np.ndarray]:
    """The three forces of eq. 28, each (N, 2), N: f1 (self best), f2 (swarm best), f3 (inertia).

    ``h1, h2, h3`` are scalars or (N,) per robot; ``r1, r2`` (and ``r3``, 1 by
    default: no random effect in the inertia) are (N, 2) (a random factor per
    dimension) or (N, 1) (one per robot, eq. 19 literally).

    Args:
        x: (N, 2) positions x^s, m.
        xdot: (N, 2) the velocities the inertia force acts on, m/s.
        x_self_best: (N, 2) each robot's ``self_best`` position, m.
        x_swarm_best: (N, 2) the ``swarm_best`` position each robot knows, m.
        h1: ``force_factor`` of the ``self_best`` spring, N/m.
        h2: ``force_factor`` of the ``swarm_best`` spring, N/m.
        h3: ``force_factor`` of the damper, N s/m.
        r1: random factors of ``h1``.
        r2: random factors of ``h2``.
        r3: random factors of ``h3``.

    Returns:
        ``(f1, f2, f3)``: (N, 2) forces, N.
    """
    h1 = np.reshape(np.asarray(h1, dtype=float), (-1, 1))
    h2 = np.reshape(np.asarray(h2, dtype=float), (-1, 1))
    h3 = np.reshape(np.asarray(h3, dtype=float), (-1, 1))
    f1 = -(h1 * r1) * (x - x_self_best)  # eq. 28, h_f1 = h1 diag(r1)
    f2 = -(h2 * r2) * (x - x_swarm_best)  # eq. 28, h_f2 = h2 diag(r2)
    f3 = -(h3 * r3) * xdot  # eq. 28, h_f3 = h3 diag(r3)
    return f1, f2, f3


def mechanical_pso_update(
    x: np.ndarray,
    xdot: np.ndarray,
    x_self_best: np.ndarray,
    x_swarm_best: np.ndarray,
    mass: np.ndarray | float,
    h1: np.ndarray | float,
    h2: np.ndarray | float,
    h3: np.ndarray | float,
    dt: float,
    r1: np.ndarray,
    r2: np.ndarray,
    integrator: str = "euler",
    max_accel: float | None = None,
    max_speed: float | None = None,
    extra_force: np.ndarray | None = None,
    r3: np.ndarray | float = 1.0,
    damped_velocity: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """One mechanical PSO iteration for N robots, eq. 29: returns (x^{s+1}, xdot^{s+1}), (N, 2).

    ``mass`` is a scalar or (N,) (M = diag(m_i, m_i), eq. 26 without the yaw
    row, l_i = 0). With ``max_accel`` the acceleration M^-1 F is capped in norm
    (the force the drive can deliver), with ``max_speed`` the new velocity;
    ``extra_force`` (N, 2) is added to F (the leader's exploration); ``r3`` is the
    random factor of the inertia force (eq. 28); ``damped_velocity`` (N, 2) is the velocity
    that force acts on (the robot's measured one; default ``xdot``, the particle's). Without
    them this is eq. 29 exactly.

    Args:
        x: (N, 2) positions x^s, m.
        xdot: (N, 2) velocities xdot^s, m/s.
        x_self_best: (N, 2) each robot's ``self_best`` position, m.
        x_swarm_best: (N, 2) the ``swarm_best`` position each robot knows, m.
        mass: scalar or (N,) masses, kg.
        h1: ``force_factor`` of the ``self_best`` spring, N/m (scalar or (N,)).
        h2: ``force_factor`` of the ``swarm_best`` spring, N/m (scalar or (N,)).
        h3: ``force_factor`` of the damper, N s/m (scalar or (N,)).
        dt: the iteration period, s.
        r1: (N, 2) or (N, 1) uniform random factors of ``h1``.
        r2: (N, 2) or (N, 1) uniform random factors of ``h2``.
        integrator: "euler" (eq. 29 as printed) or "semi-implicit" (as eq. 17).
        max_accel: cap on the norm of the acceleration, m/s^2, or None.
        max_speed: cap on the norm of the new velocity, m/s, or None.
        extra_force: (N, 2) force added to F, N, or None.
        r3: random factor of ``h3`` (scalar, (N, 2) or (N, 1)).
        damped_velocity: (N, 2) velocity the damper acts on, m/s; None: ``xdot``.

    Returns:
        ``(x_next, xdot_next)``: (N, 2) positions x^{s+1}, m, and velocities xdot^{s+1}, m/s.

    Raises:
        ValueError: if ``integrator`` is not one of ``INTEGRATORS``.
    """
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
    f1, f2, f3 = mechanical_pso_forces(x, xdot if damped_velocity is None else damped_velocity,
                                       x_self_best, x_swarm_best, h1, h2, h3, r1, r2, r3)
    m = np.reshape(np.asarray(mass, dtype=float), (-1, 1))
    force = f1 + f2 + f3 if extra_force is None else f1 + f2 + f3 + extra_force
    accel = force / m  # eq. 25, xddot = M^-1 F
    if max_accel is not None:
        accel = limit_speed(accel, max_accel)
    xdot_next = xdot + dt * accel  # eq. 29 (velocity rows)
    if max_speed is not None:
        xdot_next = limit_speed(xdot_next, max_speed)
    if integrator == "euler":
        x_next = x + dt * xdot  # eq. 29 (position rows), eq. 21
    else:
        x_next = x + dt * xdot_next  # as eq. 17
    return x_next, xdot_next


def uniform_pairs(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 2) uniform numbers in [-1, 1) (the leader's and a stagnating robot's random force)."""
    return rng.uniform(-1.0, 1.0, (n, 2))


def leader_exploration(draw: np.ndarray, batch: ObservationBatch, radius: float,
                       dt: float) -> np.ndarray:
    """(N, 2) random acceleration of the leaders, zero for the others.

    A robot whose own best is the swarm best (from its own observation) is
    pulled by nothing in eq. 28 and would stop for good; a uniform random
    acceleration of up to ``radius / dt^2`` per axis makes it search around the
    best, like the best particle of guaranteed-convergence PSO. ``draw`` (N, 2):
    the robots' uniform numbers in [-1, 1) (see :meth:`~.base.SwarmPolicy.draw`).
    """
    leader = batch.self_best_value <= batch.swarm_best_value
    return np.where(leader[:, None], radius / dt**2 * draw, 0.0)


@dataclass(frozen=True)
class MechanicalPSOConfig(MotionConfig):
    """Parameters of the mechanical PSO policy (SI units); limits and avoidance inherited.

    ``max_speed`` (m/s) and ``max_accel`` (m/s^2, traction allows about
    mu g = 5.9) cap the generated trajectory as well as the commands.

    Force factors: give ``h1, h2, h3`` directly (the same for every robot, so a
    heavier robot reacts more slowly), or leave them None to map the classic
    ``omega, c1, c2`` through eq. 30 with each robot's own mass
    (``mass_reference=None``) or with one reference mass for all.
    """

    dt: float = 1.0  # s, PSO iteration period, a multiple of the env's control_dt
    omega: float = 0.729  # inertia weight (Clerc's constriction values)
    c1: float = 1.494  # cognitive factor, per iteration
    c2: float = 1.494  # social factor, per iteration
    h1: float | None = None  # N/m, self-best force factor
    h2: float | None = None  # N/m, swarm-best force factor
    h3: float | None = None  # N s/m, inertia (damping) force factor
    mass_reference: float | None = None  # kg, mass used in the eq. 30 mapping; None = own
    # "euler": eq. 29 as printed, the segment runs with xdot^s (searched best: paper-arena,
    # seeds 300-399, median 10.7 s vs 13.1 s, 0.09 vs 0.31 contacts per episode);
    # "semi-implicit": the segment runs with xdot^{s+1}, as classic PSO's eq. 17
    integrator: str = "euler"
    random_per_dimension: bool = True  # r per dimension; False: one r per robot (eq. 19)
    initial_speed: float = 0.0  # m/s, initial PSO velocities drawn uniformly up to this
    # m; the leader (own best = swarm best) feels no pull, so it gets a random force of up to
    # this displacement per iteration and searches around the best (as GCPSO); 0 = off
    explore_radius: float = 0.3
    # s; a robot (not the leader) told of no better swarm best for stagnation_time explores
    # on its own (stagnation_walk) until the swarm best improves again (None = never). 10 s
    # and a 5 % tolerance: on the hard suite's traps (hard-pocket, hard-u-trap, hard-room; 10
    # seeds each) 90, 80 and 50 % success against 60, 40 and 40 % at 20 s without tolerance
    stagnation_time: float | None = 10.0
    stagnation_radius: float = 1.0  # m per iteration, the random force of "wander"
    # how a stagnating robot explores: "walk" drives straight legs at the speed cap in random
    # directions (exponential lengths of mean stagnation_leg m, at most 3 m, a new leg when
    # one ends or the robot is blocked), so that it leaves a trap the swarm best sits in, as
    # the random walk does; "wall" (the default): those legs, but a robot that meets a box or
    # wall (not the arena's own; the IR sees it within 0.25 m) follows its boundary at the
    # speed cap, on a side drawn at random, round convex corners and along concave ones,
    # for stagnation_follow s or once round (:meth:`MechanicalPSOPolicy.follow_walls`): the
    # way out of a trap, round a wall or into a room, leads along the walls, which random
    # legs rarely keep to (hard suite, 30 seeds, 120 s, "walk" -> "wall": hard-room 60 -> 80 %,
    # hard-u-trap 63 -> 100 %, hard-pocket 90 -> 100 %, medians 87, 96, 64 s -> 63, 67, 39 s);
    # "wander": the random force of stagnation_radius, drawn anew at every iteration (a slow
    # diffusion around where the robot is)
    stagnation_walk: str = "wall"
    # s, the longest a "wall" walker follows one boundary before a straight leg again (8 s is
    # too short to get round hard-room's room: 20 % on seeds 0-9; 30 and 60 s, tried with a
    # rule that ends a follow once the box is out of sight for 1 s, were no better)
    stagnation_follow: float = 15.0
    # an improvement of the swarm best by less than this share of it does not count as one
    # (robots jostling at a local optimum better it by millimetres, which held stagnation off)
    stagnation_tolerance: float = 0.05
    stagnation_leg: float = 1.0
    tracking_gain: float = 2.0  # 1/s, position control P gain on the segment reference
    # "trajectory": xdot^s is the generated trajectory's velocity; "measured": the robot's own
    # mean velocity over the last segment (avoidance detours then carry into the next one);
    # "odometry": the inertia force f3 of eq. 28 acts on the robot's velocity as it measures
    # it at the iteration (the particle's velocity carries over and moves it, eq. 29)
    velocity_source: str = "trajectory"
    anchor: str = "robot"  # x^s: the robot's position (it is the particle), or "particle"
    # random effect in the inertia force too (eq. 28: "random effects are included in h_f1,
    # h_f2 and h_f3"): h_f3 = h3 r3 with r3 uniform in [1 - inertia_random, 1 + inertia_random]
    # (mean 1, so that the mean inertia weight stays the omega of eq. 30); 0 = no random effect
    inertia_random: float = 0.0
    # "step": the bests as the env's evaluation centre keeps them, from every control step's
    # fitness; "iteration": each robot's fitness is sampled once per iteration and the
    # evaluation centre (here, in the policy: it serves every robot it drives, real and
    # simulated) keeps the personal and the swarm bests of those samples
    fitness_sampling: str = "step"


class MechanicalPSOPolicy(WaypointPolicy):
    """Mechanical PSO trajectories (eq. 29), tracked segment-wise under obstacle avoidance."""

    name = "mechanical-pso"

    def __init__(self, env: Any, config: MechanicalPSOConfig = MechanicalPSOConfig()) -> None:
        """The mechanical PSO policy of the robots of ``env``; the force factors h1, h2, h3
        are the config's, or eq. 30's from the classic ``omega, c1, c2``.

        Args:
            env: a :class:`~.base.SwarmSpec` or anything :meth:`~.base.SwarmSpec.of` takes.
            config: the PSO, stagnation, limits and avoidance parameters.

        Raises:
            ValueError: for a config option outside its choices or range (``integrator``,
                ``velocity_source``, ``fitness_sampling``, ``stagnation_*``,
                ``inertia_random``), ``max_accel`` None, or a ``dt`` that is not a multiple
                of the control period.
        """
        if config.integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {INTEGRATORS}, got {config.integrator!r}")
        if config.velocity_source not in VELOCITY_SOURCES:
            raise ValueError(f"velocity_source must be one of {VELOCITY_SOURCES}, "
                             f"got {config.velocity_source!r}")
        if config.fitness_sampling not in FITNESS_SAMPLING:
            raise ValueError(f"fitness_sampling must be one of {FITNESS_SAMPLING}, "
                             f"got {config.fitness_sampling!r}")
        if config.stagnation_walk not in STAGNATION_WALKS:
            raise ValueError(f"stagnation_walk must be one of {STAGNATION_WALKS}, "
                             f"got {config.stagnation_walk!r}")
        if not config.stagnation_follow > 0.0:
            raise ValueError(f"stagnation_follow must be > 0 s, got {config.stagnation_follow}")
        if not config.stagnation_leg > 0.0:
            raise ValueError(f"stagnation_leg must be > 0 m, got {config.stagnation_leg}")
        if config.stagnation_time is not None and not config.stagnation_time > 0.0:
            raise ValueError(f"stagnation_time must be None or > 0 s, got {config.stagnation_time}")
        if not 0.0 <= config.stagnation_tolerance < 1.0:
            raise ValueError("stagnation_tolerance must be in [0, 1) (a share of the swarm "
                             f"best), got {config.stagnation_tolerance}")
        if not 0.0 <= config.inertia_random <= 1.0:
            raise ValueError(f"inertia_random must be in [0, 1], got {config.inertia_random}")
        if config.max_accel is None:
            raise ValueError("mechanical PSO needs an acceleration cap max_accel (m/s^2)")
        super().__init__(env, config, config.dt, config.tracking_gain, config.anchor)
        self.config = config
        mass = self.mass if config.mass_reference is None else np.full(self.n,
                                                                        config.mass_reference)
        h1, h2, h3 = force_factors_from_classic(config.omega, config.c1, config.c2, mass,
                                                self.period)
        self.h1 = h1 if config.h1 is None else np.full(self.n, float(config.h1))
        self.h2 = h2 if config.h2 is None else np.full(self.n, float(config.h2))
        self.h3 = h3 if config.h3 is None else np.full(self.n, float(config.h3))
        self.pso_velocity = np.zeros((self.n, 2))  # xdot^s, m/s, the trajectory's velocity
        self.last_accel = np.zeros((self.n, 2))  # generated acceleration M^-1 F, m/s^2
        # fitness_sampling="iteration": the sampled personal bests (the centre's record)
        self.sampled_best_value = np.full(self.n, np.inf)
        self.sampled_best = np.zeros((self.n, 2))
        self.sampled_step = np.zeros(self.n, dtype=np.int64)  # arena step of the last report
        # stagnation_walk="walk" or "wall": each robot's leg direction and the metres left on it
        self.leg_direction = np.zeros((self.n, 2))
        self.leg_left = np.zeros(self.n)
        self.walking = np.zeros(self.n, dtype=bool)  # on a leg at the last iteration
        # stagnation_walk="wall": the side each walker follows a boundary on (+1: the boundary
        # on its right; 0: not following), until when, and the point of it last seen
        self.follow_side = np.zeros(self.n)
        self.follow_until = np.full(self.n, -np.inf)
        self.follow_turn = np.zeros(self.n)  # rad, how far the boundary has turned round it
        self.wall_point = np.zeros((self.n, 2))

    def reset_iterations(self, rows: np.ndarray) -> None:
        """Clear the legs, follows and sampled bests of ``rows`` and draw their initial PSO
        velocities (random directions, speeds uniform up to ``initial_speed``).

        Args:
            rows: int rows of the state arrays.
        """
        self.leg_direction[rows] = 0.0
        self.leg_left[rows] = 0.0
        self.walking[rows] = False
        self.follow_side[rows] = 0.0
        self.follow_until[rows] = -np.inf
        self.follow_turn[rows] = 0.0
        self.wall_point[rows] = 0.0
        speed = self.config.initial_speed * self.draw(rows, lambda g, n: g.random(n))
        angle = self.draw(rows, lambda g, n: g.uniform(-np.pi, np.pi, n))
        self.pso_velocity[rows] = speed[:, None] * np.column_stack([np.cos(angle),
                                                                    np.sin(angle)])
        self.last_accel[rows] = 0.0
        self.sampled_best_value[rows] = np.inf
        self.sampled_best[rows] = 0.0
        self.sampled_step[rows] = 0

    def sampled_bests(self, batch: ObservationBatch) -> tuple[np.ndarray, np.ndarray]:
        """Personal (N, 2) and swarm (N, 2) bests of the fitness sampled at this iteration.

        Each present robot reports its fitness where it stands; the evaluation centre keeps
        each robot's best report and tells every robot the best of all in its arena. A robot
        that has dropped out reports no more: its best is kept, forgotten or dropped as the
        env's centre does (the scenario's ``comms.failed_bests``).

        Args:
            batch: the observations of the N robots that iterate (their fitness and position
                are the samples).

        Returns:
            ``(self_best, swarm_best)``: (N, 2) positions, m, arena frame.
        """
        idx = batch.index
        better = batch.fitness < self.sampled_best_value[idx]
        self.sampled_best_value[idx] = np.where(better, batch.fitness,
                                                self.sampled_best_value[idx])
        self.sampled_best[idx] = np.where(better[:, None], batch.position, self.sampled_best[idx])
        N = self.robots_per_arena
        values = self.sampled_best_value
        comms = self.spec.comms
        if comms.failed_bests != "keep":  # only the reports of the last forget_after s count
            self.sampled_step[idx] = self.arena_steps[self.arena_of[idx]]
            age = (self.arena_steps[self.arena_of] - self.sampled_step) * self.control_dt
            limit = comms.forget_after if comms.failed_bests == "forget" else 0.0
            values = np.where(age <= limit + 1e-9, values, np.inf)
        best = np.argmin(values.reshape(self.n_arenas, N), axis=1)
        best_row = (np.arange(self.n_arenas) * N + best)[self.arena_of[idx]]
        return self.sampled_best[idx], self.sampled_best[best_row]

    def iterate(self, batch: ObservationBatch, x: np.ndarray) -> np.ndarray:
        """One mechanical PSO iteration (eq. 29, capped), with the leader's exploration and
        the stagnating robots' legs or random force.

        Args:
            batch: the observations of the N robots that iterate.
            x: (N, 2) particle positions x^s, m.

        Returns:
            (N, 2) the next waypoints x^{s+1}, m.
        """
        idx, cfg = batch.index, self.config
        width = 2 if cfg.random_per_dimension else 1
        # random factors for every robot (present or not), so a robot's draw is its own
        r = self.draw(idx, lambda g, n: g.random((2, n, width)), axis=1)
        r3: np.ndarray | float = 1.0
        if cfg.inertia_random > 0.0:
            r3 = 1.0 + cfg.inertia_random * self.draw(
                idx, lambda g, n: g.uniform(-1.0, 1.0, (n, width)))
        self_best, swarm_best = batch.self_best, batch.swarm_best
        if cfg.fitness_sampling == "iteration":
            self_best, swarm_best = self.sampled_bests(batch)
        explore = leader_exploration(self.draw(idx, uniform_pairs), batch, cfg.explore_radius,
                                     self.period)
        wander = self.draw(idx, uniform_pairs)
        walking = None  # (n,) the stagnating robots on legs ("walk" and "wall")
        if cfg.stagnation_time is not None:
            # stagnating robots search on their own: no pull, a large random force
            leader = batch.self_best_value <= batch.swarm_best_value  # explores anyway
            stuck = self.stagnating(batch, cfg.stagnation_time,
                                    cfg.stagnation_tolerance) & ~leader
            r = np.where(stuck[None, :, None], 0.0, r)
            explore = np.where(stuck[:, None], cfg.stagnation_radius / self.period**2 * wander,
                               explore)
            if cfg.stagnation_walk != "wander":  # "walk" and "wall": straight legs
                walking = stuck
                self.leg_walk(batch, stuck)
        xdot = self.pso_velocity[idx]
        if cfg.velocity_source == "measured":
            # the robot is the particle: its velocity is what it did over the last segment
            later = self.iterations[self.arena_of[idx]] > 0
            xdot = np.where(later[:, None], (batch.position - self.segment_start[idx])
                            / self.period, xdot)
        # "odometry": the inertia force of eq. 28 acts on the velocity the robot measures; the
        # particle's own velocity still carries over and moves it (eq. 29)
        damped = batch.velocity if cfg.velocity_source == "odometry" else None
        x_next, xdot_next = mechanical_pso_update(
            x, xdot, self_best, swarm_best, self.mass[idx], self.h1[idx],
            self.h2[idx], self.h3[idx], self.period, r[0], r[1], cfg.integrator,
            max_accel=cfg.max_accel, max_speed=cfg.max_speed,
            extra_force=self.mass[idx, None] * explore, r3=r3, damped_velocity=damped,
        )
        if walking is not None:
            # a walking robot's particle follows its leg at the speed cap
            leg_velocity = cfg.max_speed * self.leg_direction[idx]
            x_next = np.where(walking[:, None], x + leg_velocity * self.period, x_next)
            xdot_next = np.where(walking[:, None], leg_velocity, xdot_next)
        self.last_accel[idx] = (xdot_next - xdot) / self.period
        self.pso_velocity[idx] = xdot_next
        return x_next

    def leg_walk(self, batch: ObservationBatch, stuck: np.ndarray) -> None:
        """Put the stagnating robots ``stuck`` (n,) each on a straight leg (a new one where
        due), as the random walk's legs with mean ``stagnation_leg``, at most 3 m.

        Args:
            batch: the observations of the n robots that iterate.
            stuck: (n,) bool, the stagnating ones (the others' legs are dropped).
        """
        idx, cfg = batch.index, self.config
        draws = self.draw(idx, lambda g, n: g.random((2, n)), axis=1)  # each robot its own
        blocked = self.avoidance.blocked[idx]
        new_leg = stuck & ((self.leg_left[idx] <= 0.0) | blocked)
        fresh = leg_directions(draws[0])
        length = exponential_legs(draws[1], cfg.stagnation_leg, 3.0)
        self.leg_direction[idx] = np.where(new_leg[:, None], fresh, self.leg_direction[idx])
        self.leg_left[idx] = np.where(new_leg, length, self.leg_left[idx])
        self.leg_left[idx] = np.where(stuck, self.leg_left[idx] - cfg.max_speed * self.period,
                                      0.0)
        self.walking[idx] = stuck

    def desired_velocity(self, batch: ObservationBatch) -> np.ndarray:
        """The tracked trajectory's velocity; with ``stagnation_walk="wall"``, walkers near a
        box follow its boundary (:meth:`follow_walls`).

        Args:
            batch: the observations of the N robots that act now.

        Returns:
            (N, 2) desired arena-frame velocities, m/s.
        """
        v = super().desired_velocity(batch)
        if self.config.stagnation_walk != "wall" or self.config.stagnation_time is None:
            return v
        return self.follow_walls(batch, v)

    def follow_walls(self, batch: ObservationBatch, v: np.ndarray) -> np.ndarray:
        """Velocities (n, 2): ``v``, but a walker near a wall or box follows its boundary.

        A walker (a stagnating robot, :meth:`leg_walk`) that comes within ``WALL_RANGE`` of a
        static obstacle (the nearest IR point not on a neighbour) follows it for
        ``stagnation_follow`` s, on a random side, at the speed cap: along the tangent, steered
        to hold ``WALL_GAP``; where the boundary drops out of view (a convex corner passed) it
        turns toward where it last was. Then a straight leg, for at least ``WALL_REST`` s.

        Args:
            batch: the observations of the n robots that act now.
            v: (n, 2) their velocities before the wall following, m/s.

        Returns:
            (n, 2) arena-frame velocities, m/s.
        """
        idx, cfg = batch.index, self.config
        now = self.row_time(idx)
        walking = self.walking[idx]
        gap = self.avoidance.static_gap[idx]
        wall = self.avoidance.static_direction[idx]
        radius = self.body_radius[idx]
        point = batch.position + np.where(np.isfinite(gap), gap + radius, 0.0)[:, None] * wall
        bounds = self.bounds[idx]
        on_arena = ((np.minimum(np.abs(point[:, 0] - bounds[:, 0]),
                                np.abs(point[:, 0] - bounds[:, 1])) < ARENA_MARGIN)
                    | (np.minimum(np.abs(point[:, 1] - bounds[:, 2]),
                                  np.abs(point[:, 1] - bounds[:, 3])) < ARENA_MARGIN))
        # the arena's own walls lead round the arena, not into a trap's way out: only a box
        # is followed, round the point of it last seen (so that it turns round its corners)
        near = (gap < WALL_RANGE) & ~on_arena
        following = self.follow_side[idx] != 0.0
        start = walking & near & ~following & (now > self.follow_until[idx] + WALL_REST)
        if start.any():  # the side, drawn only then (until a robot follows, nothing changes)
            side = self.draw(idx[start], lambda g, n: g.random(n)) < 0.5
            self.follow_side[idx[start]] = np.where(side, 1.0, -1.0)
        self.follow_until[idx] = np.where(start, now + cfg.stagnation_follow,
                                          self.follow_until[idx])
        self.follow_turn[idx] = np.where(start, 0.0, self.follow_turn[idx])
        # done: walking over, the time up, or once round the boundary (a lone box: more
        # rounds would find nothing new)
        done = ~walking | (now > self.follow_until[idx]) | (
            np.abs(self.follow_turn[idx]) >= 2.0 * np.pi)
        # a follow that ends: a new straight leg at the next iteration
        self.leg_left[idx] = np.where(done & following, 0.0, self.leg_left[idx])
        self.follow_side[idx] = np.where(done, 0.0, self.follow_side[idx])
        following = self.follow_side[idx] != 0.0
        # the point followed: the nearest box point seen, but not one on the robot's other
        # side (more than 90 degrees from the one followed: the other post of a door the
        # robot is rounding into, the far wall of a passage)
        wall_old, _ = self.boundary(batch.position, self.wall_point[idx])
        same_side = np.einsum("nj,nj->n", wall, wall_old) > 0.0
        take = near & (start | ~following | same_side)
        self.wall_point[idx] = np.where(take[:, None], point, self.wall_point[idx])
        wall, distance = self.boundary(batch.position, self.wall_point[idx])
        turn = np.arctan2(wall_old[:, 0] * wall[:, 1] - wall_old[:, 1] * wall[:, 0],
                          np.einsum("nj,nj->n", wall_old, wall))
        self.follow_turn[idx] += np.where(following & ~start, turn, 0.0)
        tangent = self.tangent(wall, idx)
        hold = np.clip((distance - radius - WALL_GAP) / WALL_GAP, -1.0, 1.0)
        direction = tangent + hold[:, None] * wall
        direction /= np.maximum(np.linalg.norm(direction, axis=1), 1e-9)[:, None]
        return np.where(following[:, None], cfg.max_speed * direction, v)

    @staticmethod
    def boundary(position: np.ndarray, point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unit vectors (n, 2) from ``position`` toward the boundary ``point``, and distances."""
        toward = point - position
        distance = np.maximum(np.linalg.norm(toward, axis=1), 1e-9)
        return toward / distance[:, None], distance

    def tangent(self, wall: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """(n, 2) the boundary's tangent on each follower's side (+1: the boundary on its
        right) from the unit vectors ``wall`` toward it.

        Args:
            wall: (n, 2) unit vectors from the robots toward the boundary.
            idx: (n,) int rows of the robots.

        Returns:
            (n, 2) tangents (zero for robots not following).
        """
        return self.follow_side[idx, None] * np.column_stack([-wall[:, 1], wall[:, 0]])
