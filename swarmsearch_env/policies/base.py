"""The policy interface and the pipeline shared by the hand-written swarm policies.

A policy maps the observations of the live robots to their omnidrive commands.
It is decentralised: a robot's action depends only on its own observation and
its own internal state (its PSO waypoint, its memory of IR hits, its random
numbers), never on the simulator's truth. Internal state is kept in arrays
indexed by the robot's position in ``env.possible_agents``, so observations for
any subset of robots (dropped robots vanish from the dict) are handled.

Every hand-written policy runs the same layers, as in the paper's Section 4:

    search layer (PSO, random walk) + position control  ->  desired velocity
    speed and acceleration caps on it
    obstacle avoidance (higher priority, IR + neighbours)  ->  safe velocity
    arena -> body frame through the heading, heading control (Fig. 9(a) mode)
    ->  omnidrive command [vx, vy, omega]
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from ..observation import layout_size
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
        """Start a new episode (call after ``env.reset``); the same seed gives the same actions."""

    @abstractmethod
    def act(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Omnidrive commands for exactly the agents present in ``observations``."""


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


class SwarmPolicy(Policy):
    """Base of the hand-written policies: state arrays, avoidance, limits, body-frame commands.

    Subclasses give the desired arena-frame velocity of each present robot in
    :meth:`desired_velocity`; this class makes it safe and sends it.
    """

    def __init__(self, env: Any, motion: MotionConfig) -> None:
        if motion.heading_mode not in HEADING_MODES:
            raise ValueError(f"heading_mode must be one of {HEADING_MODES}, "
                             f"got {motion.heading_mode!r}")
        self.agents = list(env.possible_agents)
        self.agent_index = {a: i for i, a in enumerate(self.agents)}
        self.layout = dict(env.layout)
        self.control_dt = float(env.control_dt)
        params = [env.robot_params[a] for a in self.agents]
        self.mass = np.array([p.mass for p in params], dtype=float)  # (N,) kg
        self.body_radius = np.array([p.body_radius for p in params], dtype=float)  # (N,) m
        self.action_low = np.stack([env.action_space(a).low for a in self.agents]).astype(float)
        self.action_high = np.stack([env.action_space(a).high for a in self.agents]).astype(float)
        self.motion = motion
        self.avoidance = ObstacleAvoidance(motion.avoidance, len(self.agents), self.body_radius,
                                           self.control_dt, env.scenario.arena.bounds())
        self.n = len(self.agents)
        self.rng = np.random.default_rng()
        self.step_count = 0
        self.time = 0.0
        self.last_desired = np.zeros((self.n, 2))  # search layer's velocity, after the caps
        self.last_command = np.zeros((self.n, 2))  # arena-frame velocity last sent, m/s
        self.heading_ref = np.zeros(self.n)
        self.started = np.zeros(self.n, dtype=bool)
        self._was_reset = False

    # ---------------------------------------------------------------- episode
    def reset(self, seed: int | None = None) -> None:
        self.rng = np.random.default_rng(seed)
        self.step_count = 0
        self.time = 0.0
        self.last_desired[:] = 0.0
        self.last_command[:] = 0.0
        self.heading_ref[:] = 0.0
        self.started[:] = False
        self.avoidance.reset()
        self.reset_search()
        self._was_reset = True

    def reset_robots(self, rows: np.ndarray) -> None:
        """Start the motion and avoidance state of robots ``rows`` afresh (the others go on).

        A search layer's own state (e.g. a WaypointPolicy's waypoints) is not
        touched: this serves :class:`~.sb3.ShieldedPolicy`, whose search layer
        is a learned model.
        """
        rows = np.asarray(rows, dtype=int)
        self.last_desired[rows] = 0.0
        self.last_command[rows] = 0.0
        self.heading_ref[rows] = 0.0
        self.started[rows] = False
        self.avoidance.reset(rows)

    def reset_search(self) -> None:
        """Reset the search layer's own state (override)."""

    @abstractmethod
    def desired_velocity(self, batch: ObservationBatch) -> np.ndarray:
        """(N, 2) desired arena-frame velocity, m/s, of the robots in ``batch``."""

    # ---------------------------------------------------------------- step
    def act(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        if not self._was_reset:
            self.reset(None)
        if not observations:
            self.step_count += 1
            self.time = self.step_count * self.control_dt
            return {}
        batch = ObservationBatch.from_dict(observations, self.layout, self.agent_index)
        idx = batch.index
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
            idx, batch.position, batch.heading, batch.ir, batch.neighbours, v_des, self.time
        )
        v_cmd = limit_speed(v_safe, self.motion.max_speed)
        self.last_command[idx] = v_cmd
        if self.motion.heading_mode != "hold":
            self.heading_ref[idx] = straddle_heading(batch.heading, v_cmd, self.heading_ref[idx],
                                                     self.avoidance.config.sensor_spacing)
        omega = heading_rate(batch.heading, self.heading_ref[idx], self.motion.heading_gain,
                             self.motion.max_turn_rate)
        if self.motion.heading_mode == "scan":
            following = self.time <= self.avoidance.follow_until[idx]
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
        command = np.clip(command, self.action_low[idx], self.action_high[idx])
        self.step_count += 1
        self.time = self.step_count * self.control_dt
        return {a: command[k].astype(np.float32) for k, a in enumerate(batch.agents)}


ANCHORS = ("robot", "particle")


class WaypointPolicy(SwarmPolicy):
    """A search layer that sets a new waypoint every ``period`` seconds, tracked segment-wise.

    At iteration ``s`` the particle position ``x^s`` is the robot's measured
    position (``anchor="robot"``: the robot is the particle, and the trajectory
    is re-anchored where the avoidance has let it go) or the previous waypoint
    (``anchor="particle"``: the particle moves on its own, kept inside the
    arena, and the robot chases it). :meth:`iterate` gives ``x^{s+1}``; the
    segment from ``x^s`` to it is tracked by :func:`track_segment`.
    """

    def __init__(self, env: Any, motion: MotionConfig, period: float,
                 tracking_gain: float, anchor: str = "robot") -> None:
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
        xmin, xmax, ymin, ymax = env.scenario.arena.bounds()
        margin = self.body_radius[:, None]
        self.arena_low = np.array([xmin, ymin]) + margin  # (N, 2) where a centre can be
        self.arena_high = np.array([xmax, ymax]) - margin
        self.segment_start = np.zeros((self.n, 2))
        self.segment_velocity = np.zeros((self.n, 2))
        self.waypoint = np.zeros((self.n, 2))
        self.iteration = 0
        self.best_known = np.full(self.n, np.inf)  # swarm best value each robot was told of
        self.improved_at = np.zeros(self.n)  # s, when it last improved

    def reset_search(self) -> None:
        self.segment_start[:] = 0.0
        self.segment_velocity[:] = 0.0
        self.waypoint[:] = 0.0
        self.iteration = 0
        self.best_known[:] = np.inf
        self.improved_at[:] = 0.0
        self.reset_iterations()

    def stagnating(self, batch: ObservationBatch, after: float,
                   tolerance: float = 0.0) -> np.ndarray:
        """(N,) bool: the swarm best a robot is told of has not improved for ``after`` s.

        Each robot judges from its own observation. A swarm stuck at a best that
        nobody can reach (say, the spot where a failed robot stands) then explores.
        An improvement counts when the best fell by more than ``tolerance`` (a share of
        its magnitude) since the last one that counted, so that robots jostling at a
        local optimum, each bettering the best by millimetres, do not hold it off.
        """
        idx = batch.index
        value = batch.swarm_best_value
        known = self.best_known[idx]
        better = value < known - tolerance * np.where(np.isfinite(known), np.abs(known), 0.0)
        self.best_known[idx] = np.where(better, value, known)
        self.improved_at[idx] = np.where(better, self.time, self.improved_at[idx])
        return self.time - self.improved_at[idx] > after

    def reset_iterations(self) -> None:
        """Reset the iteration state of the search algorithm (override)."""

    @abstractmethod
    def iterate(self, batch: ObservationBatch, x: np.ndarray) -> np.ndarray:
        """One search iteration from particle positions ``x`` (N, 2): the next waypoints."""

    def reference_positions(self) -> np.ndarray:
        """(N, 2) the point of the computed trajectory each robot is tracking now (arena frame)."""
        phase = (self.step_count - 1) % self.steps_per_iteration + 1
        fraction = min(1.0, phase * self.control_dt / self.period)
        return self.segment_start + self.segment_velocity * fraction * self.period

    def desired_velocity(self, batch: ObservationBatch) -> np.ndarray:
        idx = batch.index
        phase = self.step_count % self.steps_per_iteration
        if phase == 0:
            robot = self.anchor == "robot" or self.iteration == 0
            x = batch.position if robot else self.waypoint[idx]
            waypoint = self.iterate(batch, x)
            if self.anchor == "particle":
                waypoint = np.clip(waypoint, self.arena_low[idx], self.arena_high[idx])
            self.segment_start[idx] = x
            self.segment_velocity[idx] = (waypoint - x) / self.period
            self.waypoint[idx] = waypoint
            self.iteration += 1
        elapsed = np.full(idx.size, (phase + 1) * self.control_dt)
        return track_segment(batch.position, self.segment_start[idx], self.segment_velocity[idx],
                             elapsed, self.period, self.tracking_gain, self.motion.max_speed)
