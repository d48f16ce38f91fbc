"""The policy interface and the pipeline shared by the hand-written swarm policies.

A policy maps the observations of the live robots to their omnidrive commands.
It is decentralised: a robot's action depends only on its own observation and
its own internal state (its PSO waypoint, its memory of IR hits, its random
numbers), never on the simulator's truth. Internal state is kept in arrays
with a row per robot, so observations for any subset of robots (dropped robots
vanish from the dict) are handled.

A hand-written policy drives one arena (built for a PettingZoo env: ``act`` on
dicts of agents) or A arenas of N robots at once (built for a batched env:
``act_array`` on (A, N, obs) arrays, see :func:`~swarmsearch_env.policies.make_array_policy`);
it knows the robots through a :class:`SwarmSpec`. Arena ``a``'s robots are rows
``a N .. a N + N - 1``; each arena has its own clock (its episode's time and
iteration count) and its own random generator, and restarts on its own
(``reset(seed, arenas=[a])``), so that an arena's actions do not depend on how
many arenas run beside it or when they restarted.

Every hand-written policy runs the same layers, as in the paper's Section 4:

    search layer (PSO, random walk) + position control  ->  desired velocity
    speed and acceleration caps on it
    obstacle avoidance (higher priority, IR + neighbours)  ->  safe velocity
    arena -> body frame through the heading, heading control (Fig. 9(a) mode)
    ->  omnidrive command [vx, vy, omega]
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from ..observation import layout_size
from ..scenario import CommsSpec
from .avoidance import AvoidanceConfig, ObstacleAvoidance
from .position_control import (
    heading_rate,
    limit_acceleration,
    limit_speed,
    omnidrive_command,
    straddle_heading,
    track_segment,
)

HEADING_MODES = ("hold", "straddle", "scan")
ROBOTINO_DRIVER_SPEED = 0.2  # m/s, the usual speed cap of the Robotino driver software


class Policy(ABC):
    """A swarm policy: ``reset(seed)`` at the start of an episode, then ``act(obs)`` each step."""

    name: ClassVar[str] = "policy"

    @abstractmethod
    def reset(self, seed: int | None = None) -> None:
        """Start a new episode (call after ``env.reset``); the same seed gives the same actions.

        Args:
            seed: None (fresh entropy) or an integer seed of the policy's random numbers.
        """

    @abstractmethod
    def act(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Omnidrive commands for exactly the agents present in ``observations``.

        Args:
            observations: agent name -> its observation (the env's observation layout).

        Returns:
            Agent name -> its (3,) command ``[vx, vy, omega]`` (body frame, m/s, rad/s).
        """


@dataclass
class ObservationBatch:
    """The observations of the robots present this step, unpacked into (N, ...) arrays.

    Each array field is the observation field of the same name
    (:data:`~swarmsearch_env.observation.OBSERVATION_FIELDS`), unpacked: the heading as
    the angle phi, the velocity without omega, the bests made absolute (arena frame)
    from the relative values in the observation with the robot's own position estimate,
    the neighbours as (k, 5) records.
    """

    agents: list[str]
    index: np.ndarray  # (N,) int, rows of the policy's per-robot state arrays
    position: np.ndarray  # (N, 2) m, own estimate
    heading: np.ndarray  # (N,) rad, phi
    velocity: np.ndarray  # (N, 2) m/s, arena frame
    ir: np.ndarray  # (N, 9) m from the body surface
    fitness: np.ndarray  # (N,)
    self_best: np.ndarray  # (N, 2) m, absolute
    self_best_value: np.ndarray  # (N,)
    swarm_best: np.ndarray  # (N, 2) m, absolute
    swarm_best_value: np.ndarray  # (N,)
    neighbours: np.ndarray  # (N, k, 5): dx, dy, dvx, dvy, valid (relative, arena frame)

    @classmethod
    def from_dict(cls, observations: Mapping[str, np.ndarray], layout: Mapping[str, slice],
                  agent_index: Mapping[str, int]) -> ObservationBatch:
        """The batch of a dict agent -> observation (the agents present, in its order)."""
        agents = list(observations)
        if agents:
            obs = np.stack([np.asarray(observations[a], dtype=float) for a in agents])
        else:
            obs = np.zeros((0, layout_size(layout)))
        return cls.from_array(obs, layout, np.array([agent_index[a] for a in agents],
                                                    dtype=int), agents)

    def take(self, which: np.ndarray) -> ObservationBatch:
        """The batch of some of these robots.

        Args:
            which: a boolean mask over the batch's robots, or their positions in the batch.

        Returns:
            A new ObservationBatch of those robots, in the order ``which`` gives (batch
                order for a mask).
        """
        positions = np.arange(self.index.size)[np.asarray(which)]
        agents = [self.agents[k] for k in positions] if self.agents else []
        return ObservationBatch(agents=agents, **{
            f.name: getattr(self, f.name)[positions] for f in dataclasses.fields(self)
            if f.name != "agents"})

    @classmethod
    def from_array(cls, obs: np.ndarray, layout: Mapping[str, slice], index: np.ndarray,
                   agents: list[str] | None = None) -> ObservationBatch:
        """The batch of (N, obs_size) observations of the robots in rows ``index``
        (``agents``: their names, if the caller has them)."""
        fields = {name: obs[:, where] for name, where in layout.items()}
        position = fields["position"]
        heading = fields["heading"]
        index = np.asarray(index, dtype=int)
        return cls(
            agents=list(agents or []),
            index=index,
            position=position,
            heading=np.arctan2(heading[:, 1], heading[:, 0]),
            velocity=fields["velocity"][:, :2],
            ir=fields["ir"],
            fitness=fields["fitness"][:, 0],
            self_best=position + fields["self_best"],
            self_best_value=fields["self_best_value"][:, 0],
            swarm_best=position + fields["swarm_best"],
            swarm_best_value=fields["swarm_best_value"][:, 0],
            neighbours=fields["neighbours"].reshape(len(obs), -1, 5),
        )


@dataclass(frozen=True)
class MotionConfig:
    """Limits, heading control and avoidance shared by every hand-written policy.

    The policies' config dataclasses extend this one with their own fields.
    """

    max_speed: float = 0.5  # m/s, speed cap (ROBOTINO_DRIVER_SPEED = 0.2 is the driver's)
    # m/s^2, cap on the change of the search layer's velocity; None = no cap (classic PSO)
    max_accel: float | None = 1.0
    # "hold": keep the start heading (Fig. 9(a) mode). "straddle": turn slowly (at most half
    # the sensor spacing) so that the motion runs midway between two IR sensors. "scan": as
    # straddle, but while moving along an obstacle (blocked) nearer than scan_range (IR
    # points not on a neighbour) turn at scan_rate, so that the rays sweep the 40 degree
    # gaps between them (the IR memory then covers every direction; corners cannot hide)
    heading_mode: str = "straddle"
    scan_rate: float = 0.7  # rad/s
    scan_range: float = 0.3  # m, obstacle gap below which the scan runs
    heading_gain: float = 1.0  # 1/s, P gain of the heading control
    max_turn_rate: float = 0.5  # rad/s
    avoidance: AvoidanceConfig = field(default_factory=AvoidanceConfig)


@dataclass(frozen=True, eq=False)
class SwarmSpec:
    """What a hand-written policy knows of the robots it drives: A arenas of the same N robots.

    Built from an env by :meth:`of` (a PettingZoo env or an env-like view: one arena; a
    batched env: its A arenas), so that a policy needs no env object to act.
    """

    names: tuple[str, ...]  # the N robots of an arena
    n_arenas: int
    layout: Mapping[str, slice]  # the observation layout
    control_dt: float  # s
    mass: np.ndarray  # (N,) kg
    body_radius: np.ndarray  # (N,) m
    action_low: np.ndarray  # (N, 3), the action space's bounds
    action_high: np.ndarray  # (N, 3)
    bounds: np.ndarray  # (A, 4) each arena's walls: xmin, xmax, ymin, ymax, m
    # how bests are shared (a policy that keeps its own evaluation centre, as mechanical
    # PSO's fitness_sampling="iteration" does, treats a silent robot as this says)
    comms: CommsSpec = CommsSpec()

    @property
    def n_robots(self) -> int:
        return len(self.names)

    @classmethod
    def of(cls, env: Any) -> SwarmSpec:
        """The spec of ``env``: a SwarmSpec, a batched env (``n_arenas``, ``scenarios``) or an
        env-like object (``possible_agents``, ``layout``, ``control_dt``, ``robot_params``,
        ``action_space``, ``scenario``), whose robots are one arena."""
        if isinstance(env, SwarmSpec):
            return env
        if hasattr(env, "n_arenas") and hasattr(env, "scenarios"):  # a SwarmCore
            params = list(env.params)
            return cls(names=tuple(env.names), n_arenas=int(env.n_arenas),
                       layout=dict(env.layout), control_dt=float(env.control_dt),
                       mass=np.array([p.mass for p in params], dtype=float),
                       body_radius=np.array([p.body_radius for p in params], dtype=float),
                       action_low=np.asarray(env.low, dtype=float),
                       action_high=np.asarray(env.high, dtype=float),
                       bounds=np.array([s.arena.bounds() for s in env.scenarios], dtype=float),
                       comms=env.scenarios[0].comms)
        names = list(env.possible_agents)
        params = [env.robot_params[a] for a in names]
        return cls(names=tuple(names), n_arenas=1, layout=dict(env.layout),
                   control_dt=float(env.control_dt),
                   mass=np.array([p.mass for p in params], dtype=float),
                   body_radius=np.array([p.body_radius for p in params], dtype=float),
                   action_low=np.stack([env.action_space(a).low for a in names]).astype(float),
                   action_high=np.stack([env.action_space(a).high for a in names]).astype(float),
                   bounds=np.array([env.scenario.arena.bounds()], dtype=float),
                   comms=env.scenario.comms)


Sample = Callable[[np.random.Generator, int], np.ndarray]
SeedArg = int | Sequence[int | None] | None


def leg_directions(u: np.ndarray) -> np.ndarray:
    """(n, 2) unit vectors at angles 2 pi u: the directions of random-walk legs."""
    angle = 2.0 * np.pi * u
    return np.column_stack([np.cos(angle), np.sin(angle)])


def exponential_legs(u: np.ndarray, mean: float, max_leg: float) -> np.ndarray:
    """(n,) leg lengths, exponential of ``mean`` (inverse CDF at u), at most ``max_leg``."""
    return np.minimum(-mean * np.log1p(-u), max_leg)


class SwarmPolicy(Policy):
    """Base of the hand-written policies: state arrays, avoidance, limits, body-frame commands.

    Subclasses give the desired arena-frame velocity of each present robot in
    :meth:`desired_velocity`; this class makes it safe and sends it. ``env`` is a
    :class:`SwarmSpec` or anything :meth:`SwarmSpec.of` takes: one arena (``act`` on dicts)
    or A arenas (``act_array`` on arrays). State arrays have a row per robot, A N in all.
    """

    def __init__(self, env: Any, motion: MotionConfig) -> None:
        """The shared state of the robots of ``env``, every arena unseeded until :meth:`reset`.

        Args:
            env: a :class:`SwarmSpec`, or anything :meth:`SwarmSpec.of` takes (an env, an
                env-like view or a batched env).
            motion: the limits, heading control and avoidance options.

        Raises:
            ValueError: if ``motion.heading_mode`` is not one of ``HEADING_MODES``.
        """
        if motion.heading_mode not in HEADING_MODES:
            raise ValueError(f"heading_mode must be one of {HEADING_MODES}, "
                             f"got {motion.heading_mode!r}")
        spec = SwarmSpec.of(env)
        self.spec = spec
        A, N = spec.n_arenas, spec.n_robots
        self.n_arenas = A
        self.robots_per_arena = N
        self.agents = list(spec.names)  # the dict interface (one arena)
        self.agent_index = {a: i for i, a in enumerate(self.agents)}
        self.layout = dict(spec.layout)
        self.control_dt = float(spec.control_dt)
        self.n = A * N  # rows of the state arrays
        self.arena_of = np.repeat(np.arange(A), N)  # (A N,) the arena of each row
        self.mass = np.tile(spec.mass, A)  # (A N,) kg
        self.body_radius = np.tile(spec.body_radius, A)  # (A N,) m
        self.action_low = np.tile(spec.action_low, (A, 1))
        self.action_high = np.tile(spec.action_high, (A, 1))
        self.bounds = np.repeat(np.asarray(spec.bounds, dtype=float), N, axis=0)  # (A N, 4)
        self.motion = motion
        self.avoidance = ObstacleAvoidance(motion.avoidance, self.n, self.body_radius,
                                           self.control_dt, self.bounds)
        self.rngs = [np.random.default_rng() for _ in range(A)]  # one per arena
        self.arena_steps = np.zeros(A, dtype=np.int64)  # control steps since each arena's reset
        self.arena_time = np.zeros(A)  # s, each arena's episode time
        self.last_desired = np.zeros((self.n, 2))  # search layer's velocity, after the caps
        self.last_command = np.zeros((self.n, 2))  # arena-frame velocity last sent, m/s
        self.heading_ref = np.zeros(self.n)
        self.started = np.zeros(self.n, dtype=bool)
        self._was_reset = False

    # ---------------------------------------------------------------- clocks, random numbers
    @property
    def step_count(self) -> Any:
        """Control steps since the episode began: an int for one arena, (A,) for several."""
        return int(self.arena_steps[0]) if self.n_arenas == 1 else self.arena_steps.copy()

    @step_count.setter
    def step_count(self, value: Any) -> None:
        self.arena_steps[:] = value

    @property
    def time(self) -> Any:
        """The episode's time, s: a float for one arena, (A,) for several."""
        return float(self.arena_time[0]) if self.n_arenas == 1 else self.arena_time.copy()

    @time.setter
    def time(self, value: Any) -> None:
        self.arena_time[:] = value

    @property
    def rng(self) -> np.random.Generator:
        """The random generator of a one-arena policy (several arenas: ``rngs[a]``)."""
        if self.n_arenas != 1:
            raise AttributeError("a policy of several arenas has one generator per arena: rngs")
        return self.rngs[0]

    def row_time(self, rows: np.ndarray) -> np.ndarray:
        """(len(rows),) the episode time, s, of the arena of each of robots ``rows``.

        Args:
            rows: (n,) int rows of the state arrays.

        Returns:
            (n,) float times, s.
        """
        return self.arena_time[self.arena_of[rows]]

    def rows_of(self, arenas: np.ndarray) -> np.ndarray:
        """The rows of the robots of ``arenas`` (arena indices), arena by arena.

        Args:
            arenas: (k,) int arena indices.

        Returns:
            (k N,) int rows of the state arrays.
        """
        N = self.robots_per_arena
        return (np.asarray(arenas, dtype=int)[:, None] * N + np.arange(N)).ravel()

    def draw(self, rows: np.ndarray, sample: Sample, axis: int = 0) -> np.ndarray:
        """Random numbers of robots ``rows``, taken along ``axis`` of what ``sample`` draws.

        ``sample(generator, N)`` draws an arena's numbers for all its N robots (present or
        not, so that each robot's numbers are its own); every arena with a robot in ``rows``
        draws from its own generator, so that an arena's numbers do not depend on the others.

        Args:
            rows: (n,) int rows of the state arrays.
            sample: ``sample(generator, N)`` -> an array whose ``axis`` has length N.
            axis: the robot axis of what ``sample`` draws.

        Returns:
            What ``sample`` draws, taken at the n robots along ``axis``.
        """
        rows = np.asarray(rows, dtype=int)
        N = self.robots_per_arena
        arena = self.arena_of[rows]
        drawing = np.unique(arena)
        if drawing.size == 0:
            return np.take(sample(np.random.default_rng(0), 0), rows, axis=axis)
        full = np.concatenate([sample(self.rngs[a], N) for a in drawing], axis=axis)
        where = np.searchsorted(drawing, arena) * N + (rows - arena * N)
        return np.take(full, where, axis=axis)

    def _arenas(self, arenas: Any) -> np.ndarray:
        """Sorted arena indices of ``arenas``: None (all), an (A,) mask or indices."""
        A = self.n_arenas
        if arenas is None:
            return np.arange(A)
        a = np.asarray(arenas)
        if a.dtype == bool and a.shape == (A,):
            return np.flatnonzero(a)
        if a.ndim == 1 and (a.size == 0 or (a.dtype.kind in "iu" and a.min() >= 0
                                             and a.max() < A)):
            return np.unique(a.astype(int))
        raise ValueError(f"arenas must be None, a boolean mask of shape ({A},) or arena "
                         f"indices in [0, {A}), got {arenas!r}")

    # ---------------------------------------------------------------- episode
    def reset(self, seed: SeedArg = None, arenas: Any = None, *,
              bounds: np.ndarray | None = None) -> None:
        """Start a new episode in every arena, or only in ``arenas`` (indices or an (A,) mask).

        The restarted arenas' robots start afresh (motion, avoidance memory and the search
        layer's state), as do their clocks and random generators; the other arenas go on.
        ``seed``: None (fresh entropy); an int ``s``: arena ``a`` draws from
        ``default_rng(s + a)`` (as :class:`~swarmsearch_env.vector.SwarmVecEnv` seeds its
        arenas), so that a one-arena policy is seeded by ``reset(s)`` as before and an arena's
        numbers do not depend on how many run beside it; or one seed per restarted arena, in
        arena order (an evaluation's episode seeds). ``bounds`` ((k, 4) or one (4,)) gives the
        restarted arenas' walls (xmin, xmax, ymin, ymax) when their layout changed.

        Args:
            seed: None, an int, or one seed (int or None) per restarted arena.
            arenas: None (all), arena indices or an (A,) bool mask.
            bounds: (k, 4) or (4,) walls of the k restarted arenas, m; None keeps theirs.

        Raises:
            ValueError: for bad ``arenas``, or a seed sequence whose length is not the
                number of restarted arenas.
        """
        which = self._arenas(arenas)
        if seed is None or isinstance(seed, (int, np.integer)):
            seeds: list[Any] = [None if seed is None else int(seed) + int(a) for a in which]
        else:
            seeds = list(seed)
            if len(seeds) != which.size:
                raise ValueError(f"{len(seeds)} seeds for {which.size} restarted arenas")
        for a, s in zip(which, seeds, strict=True):
            self.rngs[a] = np.random.default_rng(s)
        rows = self.rows_of(which)
        if bounds is not None:
            arena_bounds = np.broadcast_to(np.asarray(bounds, dtype=float), (which.size, 4))
            self.bounds[rows] = np.repeat(arena_bounds, self.robots_per_arena, axis=0)
            self.avoidance.set_bounds(rows, self.bounds[rows])
        self.arena_steps[which] = 0
        self.arena_time[which] = 0.0
        if which.size == self.n_arenas:
            self.last_desired[:] = 0.0
            self.last_command[:] = 0.0
            self.heading_ref[:] = 0.0
            self.started[:] = False
            self.avoidance.reset()
        else:
            self.reset_robots(rows)
        self.reset_search(rows)
        self._was_reset = True

    def reset_robots(self, rows: np.ndarray) -> None:
        """Start the motion and avoidance state of robots ``rows`` afresh (the others go on).

        A search layer's own state (e.g. a WaypointPolicy's waypoints) is not
        touched, nor the clocks: this serves :class:`~.sb3.ShieldedPolicy`, whose
        search layer is a learned model.

        Args:
            rows: int rows of the state arrays.
        """
        rows = np.asarray(rows, dtype=int)
        self.last_desired[rows] = 0.0
        self.last_command[rows] = 0.0
        self.heading_ref[rows] = 0.0
        self.started[rows] = False
        self.avoidance.reset(rows)

    def reset_search(self, rows: np.ndarray) -> None:
        """Reset the search layer's own state of robots ``rows`` (override; the generators of
        their arenas are fresh).

        Args:
            rows: int rows of the state arrays (all the robots of the restarted arenas).
        """

    @abstractmethod
    def desired_velocity(self, batch: ObservationBatch) -> np.ndarray:
        """(N, 2) desired arena-frame velocity, m/s, of the robots in ``batch``.

        Args:
            batch: the observations of the N robots that act now.

        Returns:
            (N, 2) float velocities, m/s, arena frame (capped and made safe afterwards).
        """

    # ---------------------------------------------------------------- step
    def act(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Omnidrive commands of the agents in ``observations`` (a policy of one arena).

        Args:
            observations: agent name -> its observation.

        Returns:
            Agent name -> its float32 (3,) command ``[vx, vy, omega]`` (m/s, rad/s).

        Raises:
            ValueError: if the policy drives more than one arena (use :meth:`act_array`).
        """
        if self.n_arenas != 1:
            raise ValueError(f"this policy drives {self.n_arenas} arenas: call act_array")
        if not self._was_reset:
            self.reset(None)
        if not observations:
            self._tick()
            return {}
        batch = ObservationBatch.from_dict(observations, self.layout, self.agent_index)
        command = self.commands(batch)
        self._tick()
        return {a: command[k].astype(np.float32) for k, a in enumerate(batch.agents)}

    def act_array(self, observations: np.ndarray, active: np.ndarray | None = None
                  ) -> np.ndarray:
        """(A, N, 3) float32 commands, as the batched env's ``step`` takes them, of the
        (A, N, obs) ``observations``; every arena's clock advances one step.

        Only robots ``active`` ((A, N) bool, e.g. the batched env's ``live``) act; the
        others get zeros and their state stands still. Default: the robots whose
        observation is not all zero (the batched env zeroes those that dropped out).

        Args:
            observations: (A, N, obs_size) observations.
            active: (A, N) bool, the robots that act; None for the default above.

        Returns:
            (A, N, 3) float32 commands ``[vx, vy, omega]`` (m/s, rad/s).

        Raises:
            ValueError: if ``observations`` is not (A, N, obs_size).
        """
        A, N = self.n_arenas, self.robots_per_arena
        obs = np.asarray(observations)
        if obs.ndim != 3 or obs.shape[:2] != (A, N):
            raise ValueError(f"observations must have shape ({A}, {N}, obs_size), "
                             f"got {obs.shape}")
        if not self._was_reset:
            self.reset(None)
        flat = obs.reshape(A * N, -1)
        if active is None:
            mask = np.any(flat != 0, axis=1)
        else:
            mask = np.asarray(active, dtype=bool).reshape(A * N)
        rows = np.flatnonzero(mask)
        out = np.zeros((A * N, 3), dtype=np.float32)
        if rows.size:
            batch = ObservationBatch.from_array(flat[rows].astype(float), self.layout, rows)
            out[rows] = self.commands(batch).astype(np.float32)
        self._tick()
        return out.reshape(A, N, 3)

    def _tick(self) -> None:
        self.arena_steps += 1
        self.arena_time = self.arena_steps * self.control_dt

    def commands(self, batch: ObservationBatch) -> np.ndarray:
        """(N, 3) omnidrive commands of the robots in ``batch`` (not empty), float64.

        The search layer's velocity, capped, made safe by the avoidance, turned into the
        body frame with the heading control's omega, and clipped to the action space.

        Args:
            batch: the observations of the N robots that act now.

        Returns:
            (N, 3) commands ``[vx, vy, omega]``, body frame, m/s and rad/s.
        """
        idx = batch.index
        now = self.row_time(idx)
        fresh = ~self.started[idx]
        self.heading_ref[idx[fresh]] = batch.heading[fresh]  # hold the heading of the start
        self.started[idx] = True
        v_des = limit_speed(self.desired_velocity(batch), self.motion.max_speed)
        if self.motion.max_accel is not None:
            v_des = limit_acceleration(v_des, self.last_desired[idx], self.motion.max_accel,
                                       self.control_dt)
        self.last_desired[idx] = v_des
        # avoidance has priority and may brake or turn harder than the trajectory asks
        v_safe = self.avoidance.safe_velocity(
            idx, batch.position, batch.heading, batch.ir, batch.neighbours, v_des, now
        )
        v_cmd = limit_speed(v_safe, self.motion.max_speed)
        self.last_command[idx] = v_cmd
        if self.motion.heading_mode != "hold":
            self.heading_ref[idx] = straddle_heading(batch.heading, v_cmd, self.heading_ref[idx],
                                                     self.avoidance.config.sensor_spacing)
        omega = heading_rate(batch.heading, self.heading_ref[idx], self.motion.heading_gain,
                             self.motion.max_turn_rate)
        if self.motion.heading_mode == "scan":
            following = now <= self.avoidance.follow_until[idx]
            moving = np.linalg.norm(v_cmd, axis=1) > 0.05
            near = self.avoidance.static_gap[idx] < self.motion.scan_range
            scanning = following & moving & near
            omega = np.where(scanning, self.motion.scan_rate, omega)
            self.heading_ref[idx] = np.where(scanning, batch.heading, self.heading_ref[idx])
        # stuck: turn on the spot, so that the IR rays sweep the gaps between them (the paper's
        # mode (a) holds the heading, but allows "rotation adjustments ... if necessary")
        stuck = self.avoidance.stuck[idx]
        omega = np.where(stuck, self.motion.scan_rate, omega)
        self.heading_ref[idx] = np.where(stuck, batch.heading, self.heading_ref[idx])
        command = omnidrive_command(v_cmd, batch.heading, omega)
        return np.clip(command, self.action_low[idx], self.action_high[idx])


ANCHORS = ("robot", "particle")


class WaypointPolicy(SwarmPolicy):
    """A search layer that sets a new waypoint every ``period`` seconds, tracked segment-wise.

    At iteration ``s`` the particle position ``x^s`` is the robot's measured
    position (``anchor="robot"``: the robot is the particle, and the trajectory
    is re-anchored where the avoidance has let it go) or the previous waypoint
    (``anchor="particle"``: the particle moves on its own, kept inside the
    arena, and the robot chases it). :meth:`iterate` gives ``x^{s+1}``; the
    segment from ``x^s`` to it is tracked by :func:`track_segment`. Each arena
    iterates every ``period`` from its own reset (its own iteration count).
    """

    def __init__(self, env: Any, motion: MotionConfig, period: float,
                 tracking_gain: float, anchor: str = "robot") -> None:
        """The waypoint layer of the robots of ``env``.

        Args:
            env: a :class:`SwarmSpec` or anything :meth:`SwarmSpec.of` takes.
            motion: the limits, heading control and avoidance options.
            period: the iteration period, s, a positive multiple of ``control_dt``.
            tracking_gain: the gain of :func:`~.position_control.track_segment`, 1/s.
            anchor: "robot" or "particle" (see the class docstring).

        Raises:
            ValueError: for a ``period`` that is not a multiple of ``control_dt``, or an
                unknown ``anchor``.
        """
        super().__init__(env, motion)
        steps = int(round(period / self.control_dt))
        if steps < 1 or abs(steps * self.control_dt - period) > 1e-6:
            raise ValueError(f"the iteration period {period} s must be a positive multiple of "
                             f"control_dt = {self.control_dt} s")
        if anchor not in ANCHORS:
            raise ValueError(f"anchor must be one of {ANCHORS}, got {anchor!r}")
        self.period = steps * self.control_dt
        self.steps_per_iteration = steps
        self.tracking_gain = float(tracking_gain)
        self.anchor = anchor
        self.segment_start = np.zeros((self.n, 2))
        self.segment_velocity = np.zeros((self.n, 2))
        self.waypoint = np.zeros((self.n, 2))
        self.iterations = np.zeros(self.n_arenas, dtype=np.int64)  # per arena
        self.best_known = np.full(self.n, np.inf)  # swarm best value each robot was told of
        self.improved_at = np.zeros(self.n)  # s, when it last improved

    @property
    def arena_low(self) -> np.ndarray:
        """(A N, 2) the lowest x, y a robot's centre can have in its arena."""
        return self.bounds[:, [0, 2]] + self.body_radius[:, None]

    @property
    def arena_high(self) -> np.ndarray:
        """(A N, 2) the highest x, y a robot's centre can have in its arena."""
        return self.bounds[:, [1, 3]] - self.body_radius[:, None]

    @property
    def iteration(self) -> Any:
        """Search iterations so far: an int for one arena, (A,) for several."""
        return int(self.iterations[0]) if self.n_arenas == 1 else self.iterations.copy()

    @iteration.setter
    def iteration(self, value: Any) -> None:
        self.iterations[:] = value

    def reset_search(self, rows: np.ndarray) -> None:
        """Clear the segments, waypoints, iteration counts and stagnation clocks of ``rows``.

        Args:
            rows: int rows of the state arrays (all the robots of the restarted arenas).
        """
        self.segment_start[rows] = 0.0
        self.segment_velocity[rows] = 0.0
        self.waypoint[rows] = 0.0
        self.iterations[np.unique(self.arena_of[rows])] = 0
        self.best_known[rows] = np.inf
        self.improved_at[rows] = 0.0
        self.reset_iterations(rows)

    def stagnating(self, batch: ObservationBatch, after: float,
                   tolerance: float = 0.0) -> np.ndarray:
        """(N,) bool: the swarm best a robot is told of has not improved for ``after`` s.

        Each robot judges from its own observation. A swarm stuck at a best that
        nobody can reach (say, the spot where a failed robot stands) then explores.
        An improvement counts when the best fell by more than ``tolerance`` (a share of
        its magnitude) since the last one that counted, so that robots jostling at a
        local optimum, each bettering the best by millimetres, do not hold it off.

        Args:
            batch: the observations of the robots that act now.
            after: the time without improvement, s.
            tolerance: the relative fall of the best that counts as an improvement.

        Returns:
            (N,) bool, one per robot of ``batch``.
        """
        idx = batch.index
        now = self.row_time(idx)
        value = batch.swarm_best_value
        known = self.best_known[idx]
        better = value < known - tolerance * np.where(np.isfinite(known), np.abs(known), 0.0)
        self.best_known[idx] = np.where(better, value, known)
        self.improved_at[idx] = np.where(better, now, self.improved_at[idx])
        return now - self.improved_at[idx] > after

    def reset_iterations(self, rows: np.ndarray) -> None:
        """Reset the iteration state of the search algorithm of robots ``rows`` (override).

        Args:
            rows: int rows of the state arrays.
        """

    @abstractmethod
    def iterate(self, batch: ObservationBatch, x: np.ndarray) -> np.ndarray:
        """One search iteration from particle positions ``x`` (N, 2): the next waypoints.

        ``batch`` holds the robots of the arenas that iterate now (all their present robots).

        Args:
            batch: the observations of the N robots that iterate.
            x: (N, 2) particle positions ``x^s``, m, arena frame.

        Returns:
            (N, 2) the next waypoints ``x^{s+1}``, m.
        """

    def reference_positions(self) -> np.ndarray:
        """(A N, 2) the point of the computed trajectory each robot is tracking now (arena
        frame).

        Returns:
            (A N, 2) reference positions, m, arena frame.
        """
        phase = (self.arena_steps[self.arena_of] - 1) % self.steps_per_iteration + 1
        fraction = np.minimum(1.0, phase * self.control_dt / self.period)
        return self.segment_start + self.segment_velocity * fraction[:, None] * self.period

    def desired_velocity(self, batch: ObservationBatch) -> np.ndarray:
        """Track the current segment; arenas due for an iteration first call :meth:`iterate`.

        Args:
            batch: the observations of the N robots that act now.

        Returns:
            (N, 2) desired arena-frame velocities, m/s.
        """
        idx = batch.index
        arena = self.arena_of[idx]
        phase = self.arena_steps[arena] % self.steps_per_iteration
        due = phase == 0  # the robots of the arenas that start an iteration now
        if due.any():
            sub = batch.take(due)
            rows, iterating = sub.index, arena[due]
            robot = (self.anchor == "robot") | (self.iterations[iterating] == 0)
            x = np.where(robot[:, None], sub.position, self.waypoint[rows])
            waypoint = self.iterate(sub, x)
            if self.anchor == "particle":
                waypoint = np.clip(waypoint, self.arena_low[rows], self.arena_high[rows])
            self.segment_start[rows] = x
            self.segment_velocity[rows] = (waypoint - x) / self.period
            self.waypoint[rows] = waypoint
            self.iterations[np.unique(iterating)] += 1
        elapsed = (phase + 1) * self.control_dt
        return track_segment(batch.position, self.segment_start[idx], self.segment_velocity[idx],
                             elapsed, self.period, self.tracking_gain, self.motion.max_speed)
