"""Obstacle avoidance above the search layer, from the robot's own IR readings and neighbours.

The paper's avoidance module (Sec. 4.1) has priority over mechanical PSO and is
active when a collision threatens; it must avoid walls, boxes and other robots
(a failed robot included) and still let robots through narrow passages. It uses
only what a real Robotino has: its 9 IR distances (plus a short memory of the
hit points, kept in the arena frame through its own position estimate) and the
relative positions of the neighbours it is told of. It must never leave a robot
standing while the search asks for motion and a way exists.

Obstacle points. Each IR hit; a reading at the sensor's minimum range (0.04 m)
means "this near or nearer", a *hard* point. Box corners can hide in the 40
degree gaps between the rays, so points are inferred there too: the nearest
point of a flat surface between two hits, the worst right-angle corner between
them (Thales circle) when nothing shows the surface is flat, and the end of a
surface that one ray sees and its neighbour does not (where the face's line is
known from the ray's last scans, just before the free ray crosses it). An
inferred corner cannot lie inside the body (it is put at ``tight_gap`` at the
nearest), nor between two hits whose chord crosses the body (they lie on two
obstacles: a robot between two walls), nor where a ray of the remembered scans
went on freely (it is dropped then), nor by a hit on a neighbour's body (a hit within the
robot's own radius plus 5 cm of where a neighbour is told to be: a round robot, whose body
the neighbour term covers; a box and a robot side by side would otherwise close the gap
between them with a phantom corner, though a real corner hidden there is then left to the
rays that reach it). Neighbours are points too.

Limits. A point at gap ``g`` in direction ``u`` limits the velocity toward it,
``v . u <= b(g)``, with the braking curve ``b`` of a robot that reacts after
``reaction_time`` and brakes at ``brake_accel`` to stop at the gap it keeps; a
point is taken as a surface facing the robot, which a hit cannot rule out and
which covers the corners the rays miss. A neighbour brakes too, so a robot
closes only ``neighbour_share`` of the gap; a hard point may not be approached;
an inferred one may not be approached nearer than the gap kept, but never
demands a retreat. The safe velocity nearest to the desired one is the exact
projection of it onto the polygon of these half-planes (:func:`project_velocity`,
compiled; standing still is always in it, no rescaling after), which keeps the
component along walls: robots slide.

Two levels. Keeping ``stop_gap`` (6 cm) from everything, and backing off what is
measured inside it; where that leaves no way forward in a passage (measured
obstacles within ``passage_gap`` on both sides of the way), on the *tight* level
things beside the way (more than 60 degrees off the motion, or off the path the body
sweeps along it by ``tight_gap`` or more, a neighbour taken as a body of the robot's
radius: the walls of a slot ahead) may be passed at
``tight_gap`` (1.5 cm) and hard points beside it are taken where they read,
while what lies ahead is still stopped ``stop_gap`` short of, and inferred
corners slow the robot to ``creep_speed`` but do not stop it: a robot squeezes
through a gap a few centimetres wider than itself, slowly, and starts moving
from 1.5 cm off a wall.

Blocked (a box or a robot right in the way: a local minimum), the robot follows the
obstacle boundary on a consistent side until the way is free, on the tight level where
keeping ``stop_gap`` leaves it no room, and the other way round when the boundary runs
into a dead end (a concave corner). It keeps its way along the boundary: in a slot,
where the nearest point jumps between the two faces, the side changes with it rather
than the direction. Head-on with a neighbour in a passage too narrow to go round, the
robot whose neighbour lies toward +x (+y when the neighbour is more above or below than
beside it) yields: it backs away and to its right, unless it cannot (cornered: the
back-off it would get is below a quarter of ``follow_speed``): then it does not yield and
moves as it would have, since backing off would make no room and both would stand for
good. Nothing safe near what the search asks (*stuck*): the policy turns the robot on
the spot, so that its rays sweep the gaps between them. Both stages are compiled loops
over robots: the obstacle points and the noise estimate (:mod:`.avoidance_points`) and
the safe velocity (:mod:`.avoidance_velocity`).

IR noise. The IR sensors are analog: their noise is in volts, and through the
flat far end of the characteristic a little of it is a large distance error.
Taken at face value, "nothing seen" (0.30 m) flickering to 0.27-0.29 m fills
every direction with phantom hits, between two of them the corner inference
puts phantom corners much nearer, and the robots stall. So a reading is judged
against the noise, in the voltage domain, sensor by sensor (a CFAR-like
detector):

- the noise ``sigma`` is ``ir_noise_volts`` when given, else estimated online
  from the robot's own readings over the last ``noise_time`` seconds: from the
  flicker of its sensors, the readings between two "nothing seen" readings
  (voltage ``V0``) of the same sensor. In an empty view they are noise; an
  obstacle stays in view longer than one step (so only a rare glimpse of one
  counts). A noise-free empty view reads exactly ``V0``, so the estimate is
  then 0 and every reading is believed as it is, as without this stage;
- a reading is a candidate hit when its voltage exceeds ``V0 + free_sigmas
  sigma`` (the noise-aware free threshold, about 0.27 m at 0.02 V);
- a candidate is believed when it exceeds ``V0 + trust_sigmas sigma`` (no
  Gaussian noise from an empty view gets there, so a near obstacle is avoided
  at once) or when the same sensor has had a candidate on each of the last
  ``confirm_steps`` steps; the candidates of a newly confirmed run enter the
  hit memory too. A single-step noise reading then creates no constraint and
  never pollutes the memory, and a persistent one does.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..sensors import IRSpec, distance_to_volts, volts_to_distance
from .avoidance_points import noise_kernel, obstacle_points_kernel, scan_kernel
from .avoidance_velocity import project_queries, safe_stage


@dataclass(frozen=True)
class AvoidanceConfig:
    """Parameters of the avoidance layer (SI units)."""

    stop_gap: float = 0.06  # m, closest planned approach of the body surface (IR reads >= 0.04)
    # m, the closest approach allowed where keeping stop_gap leaves no way forward: a robot
    # squeezes through a gap only a few centimetres wider than itself, slowly (braking curve)
    tight_gap: float = 0.015
    ir_min_range: float = 0.04  # m, IR reading meaning "this near or nearer"
    # m; an inferred corner is dropped when a ray of the remembered scans passed within
    # refute_width of it and read at least refute_margin beyond it
    refute_width: float = 0.01
    refute_margin: float = 0.02
    brake_accel: float = 0.5  # m/s^2, deceleration planned when closing on an obstacle
    reaction_time: float = 0.3  # s, command latency and drive lag allowed for when braking
    retreat_gain: float = 2.0  # 1/s, back-off speed per metre of intrusion inside stop_gap
    neighbour_share: float = 0.5  # share of the gap to a neighbour that a robot may close
    memory: float = 1.0  # s, how long IR hit points are remembered
    corner_gap: float = 0.15  # m, a hit this near whose neighbour ray is free implies a corner
    flat_tolerance: float = 0.015  # m, hits this near a line continue a flat surface
    flat_extension: float = 0.03  # m, ... when they lie this far beyond the segment's ends
    face_scans: int = 4  # scans of a ray whose hits give the line of the face it sees
    follow_speed: float = 0.2  # m/s, speed along an obstacle boundary while blocked
    follow_range: float = 0.25  # m, obstacles nearer than this (gap) can be followed
    blocked_ratio: float = 0.3  # blocked: progress below this share of the desired speed
    follow_hold: float = 1.0  # s, keep following this long after the last blocked step
    default_side: int = 1  # +1: keep the obstacle on the right (turn left), -1: the other way
    # head-on in a passage too narrow to go round (following is blocked too): the robot whose
    # neighbour lies toward +x (or +y, when the neighbour is more above or below than beside)
    # yields, backing away and to its right at follow_speed while the neighbour is within
    # yield_range (gap) in the direction it wants to go, and yield_hold seconds after (but not
    # when it cannot back off at a quarter of follow_speed: cornered, it does not yield)
    yield_range: float = 0.3  # m
    # points more than 60 degrees off the motion are beside (or behind); so are, on the tight
    # level, points off the path the body sweeps by tight_gap or more
    beside_cosine: float = 0.5
    creep_speed: float = 0.03  # m/s toward an inferred corner on the tight level, at least
    # m; the tight level is for passages: measured obstacles this near on both sides of the way
    passage_gap: float = 0.1
    yield_hold: float = 2.0  # s
    turn_back_after: float = 3.0  # s between two turns back at dead ends of a boundary
    n_sensors: int = 9
    sensor_spacing: float = 2.0 * np.pi / 9.0  # rad, sensor j points at phi + j * spacing
    ir_max_range: float = 0.30  # m, reading meaning "nothing seen"
    # IR noise (see the module docstring and ObstacleAvoidance.noise_estimate).
    # ir_noise_volts: std of the sensors' voltage noise, V; 0 = believe every reading as it
    # is; None = estimate it online, per robot, from the readings (at most noise_band volts
    # above "nothing seen") that came between two "nothing seen" readings of a sensor in the
    # last noise_time seconds: robust (outliers left out) from noise_min_samples of them on,
    # their rms before that, noise_prior before the first (the first two steps; 0 = trust them)
    ir_noise_volts: float | None = None
    noise_time: float = 10.0  # s
    noise_band: float = 0.2  # V (0.2 V above "nothing seen" is 0.226 m on the Robotino)
    noise_prior: float = 0.0  # V
    noise_min_samples: int = 50
    noise_update: float = 1.0  # s, how often the estimate is recomputed (once it has them)
    free_sigmas: float = 2.5  # a candidate hit reads this many noise stds above "nothing seen"
    trust_sigmas: float = 6.0  # ... and is believed at once this many stds above it
    confirm_steps: int = 2  # control steps in a row with a candidate hit that confirm it
    enabled: bool = True

    def __post_init__(self) -> None:
        if self.ir_noise_volts is not None and not self.ir_noise_volts >= 0:
            raise ValueError(f"ir_noise_volts must be None or >= 0, got {self.ir_noise_volts}")
        if not (0 <= self.free_sigmas <= self.trust_sigmas):
            raise ValueError("need 0 <= free_sigmas <= trust_sigmas, got "
                             f"{self.free_sigmas} and {self.trust_sigmas}")
        if self.confirm_steps < 1 or self.noise_min_samples < 1:
            raise ValueError("confirm_steps and noise_min_samples must be >= 1")
        if not (self.noise_time > 0 and self.noise_band > 0 and self.noise_prior >= 0
                and self.noise_update > 0):
            raise ValueError("need noise_time, noise_band, noise_update > 0, noise_prior >= 0")


def braking_limit(gap: np.ndarray, stop_gap: float, brake_accel: float,
                  reaction_time: float) -> np.ndarray:
    """Largest allowed speed toward an obstacle at ``gap``, zero inside ``stop_gap``.

    The speed ``v`` from which the robot, reacting after ``reaction_time`` and
    then braking at ``brake_accel``, stops at ``stop_gap``:
    ``v tau + v^2 / (2 a) = gap - stop_gap``.

    Args:
        gap: (...) distances from the body surface to the obstacles, m.
        stop_gap: the gap to stop at, m.
        brake_accel: the deceleration planned, m/s^2.
        reaction_time: the delay before braking, s.

    Returns:
        (...) the allowed speeds toward the obstacles, m/s (0 at or inside ``stop_gap``).
    """
    room = np.maximum(gap - stop_gap, 0.0)
    a_tau = brake_accel * reaction_time
    return -a_tau + np.sqrt(a_tau**2 + 2.0 * brake_accel * room)


def retreat_velocity(directions: np.ndarray, gaps: np.ndarray, stop_gap: float,
                     gain: float) -> np.ndarray:
    """(N, 2) velocity away from the obstacle points inside ``stop_gap``, ``gain`` per metre.

    The nearest intrusion in each direction sets it; opposite intrusions (a
    robot squeezed between two obstacles) cancel, leaving it free to slide out.

    Args:
        directions: (N, M, 2) unit vectors from each robot toward its obstacle points.
        gaps: (N, M) their distances from the body surface, m (inf: no point).
        stop_gap: the gap to keep, m.
        gain: the back-off speed per metre of intrusion, 1/s.

    Returns:
        (N, 2) the retreat velocities, m/s (zero where nothing is inside ``stop_gap``).
    """
    intrusion = np.where(np.isfinite(gaps), np.maximum(stop_gap - gaps, 0.0), 0.0)
    weight = intrusion / np.maximum(intrusion.sum(axis=1, keepdims=True), 1e-12)
    push = -np.einsum("nm,nmj->nj", weight, directions)
    return gain * intrusion.max(axis=1, keepdims=True) * push


def project_velocity(velocity: np.ndarray, directions: np.ndarray,
                     limits: np.ndarray) -> np.ndarray:
    """The safe velocity nearest to ``velocity``: its projection onto ``{v : v . u_m <= b_m}``.

    ``velocity`` (N, 2), or (N, Q, 2) for Q queries per robot against the same set;
    ``directions`` (N, M, 2) unit vectors toward obstacle points; ``limits`` (N, M) the
    allowed speeds toward them (``inf`` for unused slots; negative ones are taken as 0, so
    that standing still is always safe). Each point is taken as a surface facing the robot
    (a hit tells no more): conservative where a box's corner hides between two rays. Exact
    (see :func:`~.avoidance_velocity.project_queries`).

    Args:
        velocity: (N, 2) or (N, Q, 2) the velocities asked for, m/s.
        directions: (N, M, 2) unit vectors toward the obstacle points.
        limits: (N, M) the allowed speeds toward them, m/s.

    Returns:
        The safe velocities nearest to ``velocity``, of its shape, m/s.
    """
    v = np.asarray(velocity, dtype=np.float64)
    queries = np.ascontiguousarray(v[:, None, :] if v.ndim == 2 else v)
    out = np.empty_like(queries)
    if directions.shape[1] == 0:
        out[:] = queries
    else:
        project_queries(queries, np.ascontiguousarray(directions, dtype=np.float64),
                        np.ascontiguousarray(np.maximum(limits, 0.0), dtype=np.float64), out)
    return out[:, 0] if v.ndim == 2 else out


@dataclass
class Constraints:
    """The obstacle points one avoidance step knows of, per robot (N, M): where and what."""

    directions: np.ndarray  # (N, M, 2) unit vectors from the robot toward the points
    gaps: np.ndarray  # (N, M) m from the body surface (inf: unused slot)
    inferred: np.ndarray  # (N, M) bool, inferred between two rays, not measured
    neighbour: np.ndarray  # (N, M) bool, a neighbour robot (gap: between the two bodies)
    hard: np.ndarray  # (N, M) bool, a reading at the sensor's minimum range: no approach


class ObstacleAvoidance:
    """The avoidance layer of all robots, with each robot's IR memory and following state."""

    def __init__(self, config: AvoidanceConfig, n_robots: int, body_radius: np.ndarray,
                 control_dt: float = 0.1,
                 arena_bounds: tuple[float, float, float, float] | None = None) -> None:
        """The layer of ``n_robots`` robots, with empty memories.

        Args:
            config: the layer's parameters.
            n_robots: the robots it serves (of every arena, arena by arena).
            body_radius: (n_robots,) or one body radius, m.
            control_dt: the control period, s (sets how many scans the memory holds).
            arena_bounds: the walls (xmin, xmax, ymin, ymax) that every robot knows, m, or
                None (no walls known until :meth:`set_bounds`).
        """
        self.config = config
        self.n = n_robots
        # (xmin, xmax, ymin, ymax) of the arena's walls, which the robots know: two hits on one
        # wall are a flat surface, never a corner between them. One tuple for every robot, or
        # (n_robots, 4), a row per robot (robots of several arenas); None: no walls known
        self.bounds: np.ndarray | None = None
        if arena_bounds is not None:
            self.set_bounds(np.arange(n_robots), arena_bounds)
        self.body_radius = np.asarray(body_radius, dtype=float)
        self.offsets = np.arange(config.n_sensors) * config.sensor_spacing
        self.memory_steps = max(1, int(round(config.memory / control_dt)))
        self.point_slot = np.repeat(np.arange(self.memory_steps), 2 * config.n_sensors)
        # per memory slot: the 9 ray hits, then the 9 points inferred between rays
        self.point_inferred = np.tile(np.repeat([False, True], config.n_sensors),
                                      self.memory_steps)
        self.noise_steps = max(2, int(round(config.noise_time / control_dt)))
        self.update_steps = max(1, int(round(config.noise_update / control_dt)))
        # the Robotino's sensor characteristic, for the voltage domain of the noise
        self.ir_spec = IRSpec(max_range=config.ir_max_range)
        self.free_volts = float(distance_to_volts(np.asarray(config.ir_max_range), self.ir_spec))
        self.reset()

    def set_bounds(self, rows: np.ndarray, bounds: Any) -> None:
        """Tell robots ``rows`` the walls of their arena: two hits on one wall are flat.

        Args:
            rows: the robots' indices.
            bounds: (xmin, xmax, ymin, ymax), m: one tuple for all, or (len(rows), 4).
        """
        rows = np.asarray(rows, dtype=int)
        if self.bounds is None:
            self.bounds = np.full((self.n, 4), np.nan)
        self.bounds[rows] = np.broadcast_to(np.asarray(bounds, dtype=float), (rows.size, 4))

    def reset(self, rows: np.ndarray | None = None) -> None:
        """Forget everything (or, with ``rows``, only what those robots remember).

        Args:
            rows: the robots to start afresh, or None for all.
        """
        if rows is not None:
            keep = np.ones(self.n, dtype=bool)
            keep[np.asarray(rows, dtype=int)] = False
            saved = {name: value for name, value in vars(self).items()
                     if isinstance(value, np.ndarray) and value.shape[:1] == (self.n,)}
            self.reset()
            for name, value in saved.items():
                getattr(self, name)[keep] = value[keep]
            return
        k, t = 2 * self.config.n_sensors, self.memory_steps  # ray hits + points between rays
        self.points = np.zeros((self.n, t, k, 2))  # remembered hit points, arena frame
        self.seen = np.zeros((self.n, t, k), dtype=bool)
        # the rays of the same scans: origin (arena frame), angle, free range from the origin
        self.ray_origin = np.zeros((self.n, t, 2))
        self.ray_angle = np.zeros((self.n, t, self.config.n_sensors))
        self.ray_reach = np.zeros((self.n, t, self.config.n_sensors))  # 0: no scan yet
        self.floor_hit = np.zeros((self.n, t, self.config.n_sensors), dtype=bool)
        self.calls = np.zeros(self.n, dtype=int)  # per robot: IR reads stored so far
        # the IR noise stage (module docstring), per sensor: its filters start afresh
        shape = (self.n, self.config.n_sensors)
        self.last_volts = np.full(shape, np.nan)  # last raw reading, V
        self.previous_volts = np.full(shape, np.nan)  # the one before it, V
        # excess over "nothing seen" of readings between two "nothing seen" readings, V (NaN:
        # no sample), of each sensor's last noise_steps steps
        self.flicker = np.full((self.n, self.noise_steps, shape[1]), np.nan)
        self.noise = np.full(shape, np.nan)  # each sensor's noise std in use, V
        self.start_noise = np.full(self.n, np.nan)  # V, from the first two readings
        self.noisy = np.zeros(self.n, dtype=bool)  # the robot has found its sensors noisy
        self.run = np.zeros(shape, dtype=int)  # steps in a row with a candidate hit
        self.side = np.full(self.n, self.config.default_side, dtype=float)
        self.follow_until = np.full(self.n, -np.inf)
        self.yield_until = np.full(self.n, -np.inf)  # s, yielding to a neighbour until then
        self.turned_back = np.full(self.n, -np.inf)  # s, when the boundary was last followed back
        self.follow_tangent = np.zeros((self.n, 2))  # unit, the way along the boundary followed
        self.dead_end = np.zeros(self.n, dtype=bool)  # the boundary followed ran into an end
        self.dead_ends = np.zeros(self.n, dtype=int)  # dead ends met on this way so far
        self.blocked = np.zeros(self.n, dtype=bool)
        self.stuck = np.zeros(self.n, dtype=bool)  # no safe velocity near the desired one
        self.squeezing = np.zeros(self.n, dtype=bool)  # on the tight level (module docstring)
        self.min_gap = np.full(self.n, np.inf)  # nearest obstacle or neighbour (share), m
        self.static_gap = np.full(self.n, np.inf)  # nearest IR point not on a neighbour, m
        self.static_direction = np.zeros((self.n, 2))  # unit vector toward that point

    def noise_estimate(self, idx: np.ndarray, volts: np.ndarray) -> np.ndarray:
        """(N, 9) noise std, V, of the sensors of robots ``idx``; feeds them ``volts`` (N, 9).

        ``ir_noise_volts`` when given; else, from the last ``noise_time`` s, the
        excess voltage over "nothing seen" (``V0``) of the readings (at most
        ``noise_band`` above it) that a sensor had between two ``V0`` readings
        gives the std of Gaussian voltage noise on an empty view (clipped at
        ``V0``; robust, :func:`.avoidance_points._estimate`): from all the robot's
        sensors together (the sensors are alike; many samples, a precise estimate), or from the
        sensor's own samples where that is higher (a sensor noisier than the
        others, as with a sensor fault) and it has ``noise_min_samples``. With
        fewer than ``noise_min_samples`` in all, their plain rms, or the rms
        change between the first two readings (the robot still at rest) if
        higher; ``noise_prior`` before that. Without noise an empty view reads
        ``V0`` throughout, and an obstacle seen for one step only is rare: the
        estimate is 0 (a glimpse alone does not count).

        Args:
            idx: (N,) the robots' indices.
            volts: (N, 9) their sensors' readings now, V.

        Returns:
            (N, 9) each sensor's noise std, V.
        """
        cfg = self.config
        out = np.empty((idx.size, cfg.n_sensors))
        noise_kernel(np.ascontiguousarray(idx, np.int64),
                     np.ascontiguousarray(volts, np.float64), self.last_volts,
                     self.previous_volts, self.flicker, self.start_noise, self.noise, self.calls,
                     float(self.free_volts), float(cfg.noise_band),
                     np.nan if cfg.ir_noise_volts is None else float(cfg.ir_noise_volts),
                     float(cfg.noise_prior), int(cfg.noise_min_samples),
                     int(self.update_steps), out)
        return out

    def classify_ir(self, idx: np.ndarray, ir: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 9) candidate and believed hits of the readings ``ir`` (m) of robots ``idx``.

        A candidate reads more than ``free_sigmas`` noise stds above the
        "nothing seen" voltage; it is believed when it reads more than
        ``trust_sigmas`` above it or when the sensor has had candidates for
        ``confirm_steps`` steps in a row. Call once per control step per
        robot: it advances the noise estimate and the runs.

        Args:
            idx: (N,) the robots' indices.
            ir: (N, 9) their IR distances now, m.

        Returns:
            (candidate, believed): two (N, 9) bool arrays.
        """
        cfg = self.config
        volts = distance_to_volts(ir, self.ir_spec)
        sigma = self.noise_estimate(idx, volts)
        # noise found for the first time: the hits believed so far were taken at face value
        # (and so were the runs of candidates: the last reading is judged again)
        found = (sigma.max(axis=1) > 0) & ~self.noisy[idx]
        self.seen[idx[found]] = False
        self.noisy[idx] |= found
        again = self.previous_volts[idx] > self.free_volts + cfg.free_sigmas * sigma
        self.run[idx[found]] = again[found]
        # in metres, so that without noise a reading just below the maximum is a hit (as before)
        raw = ir < cfg.ir_max_range - 1e-6
        free = volts_to_distance(self.free_volts + cfg.free_sigmas * sigma, self.ir_spec)
        trust = volts_to_distance(self.free_volts + cfg.trust_sigmas * sigma, self.ir_spec)
        candidate = raw & ((sigma <= 0) | (ir < free))
        run = np.where(candidate, self.run[idx] + 1, 0)
        self.run[idx] = run
        believed = candidate & ((sigma <= 0) | (ir < trust) | (run >= cfg.confirm_steps))
        return candidate, believed

    def _constraints(self, idx: np.ndarray, position: np.ndarray, heading: np.ndarray,
                     ir: np.ndarray, neighbours: np.ndarray) -> Constraints:
        """The obstacle points of robots ``idx``: IR hits, points inferred between rays, neighbours.

        Compiled loops over the robots (:func:`.avoidance_points._scan` stores the scan in the
        IR memory, :func:`.avoidance_points._obstacle_points` lists the points); the cosines
        and sines are numpy's.
        """
        cfg = self.config
        f = np.float64
        radius = np.ascontiguousarray(self.body_radius[idx], f)
        angles = np.ascontiguousarray(heading[:, None] + self.offsets[None, :], f)
        candidate, seen = self.classify_ir(idx, ir)
        # a reading at the sensor's minimum range means "this near or nearer" (a hard point)
        floor = np.ascontiguousarray(ir <= cfg.ir_min_range + 1e-6)
        slot = self.calls[idx] % self.memory_steps
        # a run of candidates just confirmed: its earlier hits (stored unbelieved) are real too
        confirmed = seen & (self.run[idx] == cfg.confirm_steps) & candidate
        half = 0.5 * cfg.sensor_spacing
        corner = np.stack([angles + half, np.roll(angles, -1, axis=1) - half], axis=1)
        memory = self.ray_angle[idx]
        idx = np.ascontiguousarray(idx, np.int64)
        scan_kernel(idx, np.ascontiguousarray(position, f), radius, np.ascontiguousarray(ir, f),
                    np.cos(angles), np.sin(angles), np.cos(corner), np.sin(corner), angles,
                    np.ascontiguousarray(seen, np.bool_), floor,
                    np.ascontiguousarray(confirmed, np.bool_),
                    np.ascontiguousarray(neighbours, f),
                    np.full((idx.size, 4), np.nan) if self.bounds is None
                    else np.ascontiguousarray(self.bounds[idx], f),
                    np.cos(memory), np.sin(memory), self.points, self.seen, self.floor_hit,
                    self.ray_origin, self.ray_angle, self.ray_reach, self.calls,
                    int(cfg.face_scans), float(cfg.flat_tolerance), float(cfg.flat_extension),
                    float(cfg.tight_gap), float(cfg.corner_gap), float(cfg.refute_width),
                    float(cfg.refute_margin), int(cfg.confirm_steps))

        n, b = idx.size, neighbours.shape[1]
        m = self.points.shape[1] * self.points.shape[2]
        directions = np.empty((n, m + b, 2))
        gaps = np.empty((n, m + b))
        inferred, neighbour, hard = (np.empty((n, m + b), dtype=np.bool_) for _ in range(3))
        obstacle_points_kernel(self.points, self.seen, idx, np.ascontiguousarray(position, f),
                               radius, np.ascontiguousarray(neighbours, f),
                               np.ascontiguousarray(slot, np.int64), floor, self.static_gap,
                               self.static_direction, directions, gaps, inferred, neighbour, hard)
        return Constraints(directions=directions, gaps=gaps, inferred=inferred,
                           neighbour=neighbour, hard=hard)

    def safe_velocity(self, idx: np.ndarray, position: np.ndarray, heading: np.ndarray,
                      ir: np.ndarray, neighbours: np.ndarray, desired: np.ndarray,
                      time: float | np.ndarray) -> np.ndarray:
        """The velocity (N, 2) nearest to ``desired`` that is safe; follows walls when blocked.

        ``time`` (s) is the robots' clock: one for all, or (N,), each robot's (robots of
        several arenas, each arena's episode started at its own time).

        Two levels of safety (module docstring): keeping ``stop_gap`` (and backing off inside
        it), or, where that leaves no way forward, ``tight_gap``. When neither makes progress
        the robot follows the obstacle boundary; when that is blocked too by a neighbour ahead,
        one of the two yields.

        Args:
            idx: (N,) the robots' indices (rows of this layer's state).
            position: (N, 2) their position estimates, arena frame, m.
            heading: (N,) their headings, rad.
            ir: (N, 9) their IR distances, m.
            neighbours: (N, k, 5) the neighbours they are told of, as the observation gives
                them: dx, dy (m), dvx, dvy (m/s), valid (1.0 or 0.0).
            desired: (N, 2) the velocities the search asks for, arena frame, m/s.
            time: the robots' clock, s: one for all, or (N,).

        Returns:
            (N, 2) the safe velocities, arena frame, m/s.
        """
        cfg = self.config
        c = self._constraints(idx, position, heading, ir, neighbours)
        if not cfg.enabled or idx.size == 0:
            return desired.copy()
        n = idx.size
        f = np.float64
        rows = np.asarray(idx, dtype=np.int64)
        clock = np.ascontiguousarray(np.broadcast_to(np.asarray(time, dtype=f), (n,)))
        a_tau = cfg.brake_accel * cfg.reaction_time
        params = (cfg.stop_gap, cfg.tight_gap, cfg.creep_speed, cfg.neighbour_share,
                  cfg.beside_cosine, cfg.passage_gap, a_tau, a_tau**2, 2.0 * cfg.brake_accel,
                  cfg.retreat_gain, cfg.blocked_ratio, cfg.follow_range, cfg.follow_hold,
                  cfg.default_side, cfg.yield_range, cfg.follow_speed, cfg.yield_hold,
                  cfg.turn_back_after)
        v = np.empty((n, 2))
        # the whole stage per robot, compiled (avoidance_velocity.safe_stage): the two levels,
        # the retreat, the projections, the tight level, following, dead ends, yielding
        safe_stage(rows, np.ascontiguousarray(self.body_radius[idx], f),
                   np.ascontiguousarray(c.directions, f), np.ascontiguousarray(c.gaps, f),
                   np.ascontiguousarray(c.inferred, np.bool_),
                   np.ascontiguousarray(c.neighbour, np.bool_),
                   np.ascontiguousarray(c.hard, np.bool_), np.ascontiguousarray(desired, f),
                   clock, self.side, self.follow_until, self.yield_until, self.turned_back,
                   self.follow_tangent,
                   self.dead_end, self.dead_ends, self.stuck, self.blocked, self.squeezing,
                   self.min_gap, tuple(float(x) for x in params), v)
        return v
