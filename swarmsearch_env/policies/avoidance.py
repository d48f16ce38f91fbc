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
went on freely (it is dropped then). Neighbours are points too.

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
things beside the way (more than 60 degrees off the motion) may be passed at
``tight_gap`` (1.5 cm) and hard points beside it are taken where they read,
while what lies ahead is still stopped ``stop_gap`` short of, and inferred
corners slow the robot to ``creep_speed`` but do not stop it: a robot squeezes
through a gap a few centimetres wider than itself, slowly, and starts moving
from 1.5 cm off a wall.

Blocked (a box or a robot right in the way: a local minimum), the robot follows
the obstacle boundary on a consistent side until the way is free, on the tight
level where keeping ``stop_gap`` leaves it no room, and the other way round when
the boundary runs into a dead end (a concave corner). Head-on with a neighbour in a
passage too narrow to go round, the robot whose neighbour lies toward +x (+y
when the neighbour is more above or below than beside it) yields: it backs away
and to its right. Nothing safe near what the search asks (*stuck*): the policy
turns the robot on the spot, so that its rays sweep the gaps between them. The
obstacle points are found vectorised over robots and points; the safe velocity is
then computed robot by robot, compiled (:mod:`.avoidance_velocity`).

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
from numba import njit

from ..sensors import IRSpec, distance_to_volts, volts_to_distance
from .avoidance_velocity import _project as _project_kernel
from .avoidance_velocity import safe_stage

# An empty view reads V0 + max(0, n) volts, n ~ N(0, sigma^2) (clipped at "nothing seen", V0):
# the 75th percentile of its excess over V0 is sigma * Phi^-1(3/4) (the median would be 0).
_CLIPPED_EXCESS_Q75 = 0.6745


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
    # yield_range (gap) in the direction it wants to go, and yield_hold seconds after
    yield_range: float = 0.3  # m
    beside_cosine: float = 0.5  # points more than 60 degrees off the motion are beside (or behind)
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


def nan_quantile(values: np.ndarray, q: float, axis: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``q`` quantile (interpolated) of the finite entries along ``axis``, and their count.

    Vectorised (``np.nanquantile`` loops over the slices in Python); 0 where a
    slice has no finite entry.
    """
    finite = np.isfinite(values)
    count = finite.sum(axis=axis)
    ordered = np.moveaxis(np.sort(np.where(finite, values, np.inf), axis=axis), axis, -1)
    pos = q * np.maximum(count - 1, 0)
    lo = np.floor(pos).astype(int)
    hi = np.minimum(lo + 1, np.maximum(count - 1, 0))
    some = count > 0
    a = np.where(some, np.take_along_axis(ordered, lo[..., None], axis=-1)[..., 0], 0.0)
    b = np.where(some, np.take_along_axis(ordered, hi[..., None], axis=-1)[..., 0], 0.0)
    return a + (pos - lo) * (b - a), count


def clipped_noise_std(samples: np.ndarray, axis: int) -> tuple[np.ndarray, np.ndarray]:
    """Noise std (V) from excess voltages ``max(0, n)`` (NaN: no sample) along ``axis``; count.

    Robust and efficient: the 75th percentile (``_CLIPPED_EXCESS_Q75`` std) sets
    a cap of 4 std, which leaves out glimpses of real obstacles; the rms of the
    samples under it (``E[max(0, n)^2] = sigma^2 / 2``) is the estimate. 0 where
    most samples are 0 (no noise).
    """
    q75, count = nan_quantile(samples, 0.75, axis=axis)
    cap = 4.0 * q75 / _CLIPPED_EXCESS_Q75
    kept = np.isfinite(samples) & (samples <= np.expand_dims(cap, axis))
    square = np.sum(np.where(kept, samples, 0.0) ** 2, axis=axis)
    return np.sqrt(2.0 * square / np.maximum(kept.sum(axis=axis), 1)), count


def braking_limit(gap: np.ndarray, stop_gap: float, brake_accel: float,
                  reaction_time: float) -> np.ndarray:
    """Largest allowed speed toward an obstacle at ``gap``, zero inside ``stop_gap``.

    The speed ``v`` from which the robot, reacting after ``reaction_time`` and
    then braking at ``brake_accel``, stops at ``stop_gap``:
    ``v tau + v^2 / (2 a) = gap - stop_gap``.
    """
    room = np.maximum(gap - stop_gap, 0.0)
    a_tau = brake_accel * reaction_time
    return -a_tau + np.sqrt(a_tau**2 + 2.0 * brake_accel * room)


def retreat_velocity(directions: np.ndarray, gaps: np.ndarray, stop_gap: float,
                     gain: float) -> np.ndarray:
    """(N, 2) velocity away from the obstacle points inside ``stop_gap``, ``gain`` per metre.

    The nearest intrusion in each direction sets it; opposite intrusions (a
    robot squeezed between two obstacles) cancel, leaving it free to slide out.
    """
    intrusion = np.where(np.isfinite(gaps), np.maximum(stop_gap - gaps, 0.0), 0.0)
    weight = intrusion / np.maximum(intrusion.sum(axis=1, keepdims=True), 1e-12)
    push = -np.einsum("nm,nmj->nj", weight, directions)
    return gain * intrusion.max(axis=1, keepdims=True) * push


def _refute(points: np.ndarray, origins: np.ndarray, cos: np.ndarray, sin: np.ndarray,
            reach: np.ndarray, radius: np.ndarray, width: float, margin: float,
            out: np.ndarray) -> None:  # pragma: no cover - compiled
    """``out[i, p]``: a ray of robot i (from ``origins[i, r]`` along ``(cos, sin)[i, r]``,
    free from ``radius[i]`` to ``reach[i, r] - margin``) passed within ``width`` of
    ``points[i, p]``. The loops of ``refuted_reference`` (tests/reference.py), in the
    same floating-point operations, without its (N, P, R, 2) temporaries."""
    n, m = points.shape[0], points.shape[1]
    rays = origins.shape[1]
    for i in range(n):
        for k in range(m):
            hit = False
            for j in range(rays):
                w0 = points[i, k, 0] - origins[i, j, 0]
                w1 = points[i, k, 1] - origins[i, j, 1]
                along = w0 * cos[i, j] + w1 * sin[i, j]
                if along > radius[i] and along < reach[i, j] - margin:
                    if abs(w0 * sin[i, j] - w1 * cos[i, j]) < width:
                        hit = True
                        break
            out[i, k] = hit


_refute_kernel = njit(cache=True, nogil=True)(_refute)


def _flat(known: np.ndarray, known_seen: np.ndarray, start: np.ndarray, along: np.ndarray,
          length: np.ndarray, extension: float, tolerance: float,
          out: np.ndarray) -> None:  # pragma: no cover - compiled
    """``out[i, k]``: a seen point of ``known[i]`` lies within ``tolerance`` of the line of
    segment k (from ``start[i, k]`` along the unit ``along[i, k]``, ``length[i, k]`` long),
    more than ``extension`` beyond either end. The flat-surface test of
    :meth:`ObstacleAvoidance._between_rays` in the same floating-point operations, without
    its (N, 9, K, 2) temporaries (``flat_reference`` in tests/reference.py is the numpy
    original)."""
    n, segments = start.shape[0], start.shape[1]
    m = known.shape[1]
    for i in range(n):
        for k in range(segments):
            flat = False
            for j in range(m):
                if not known_seen[i, j]:
                    continue
                r0 = known[i, j, 0] - start[i, k, 0]
                r1 = known[i, j, 1] - start[i, k, 1]
                s = r0 * along[i, k, 0] + r1 * along[i, k, 1]
                if s < -extension or s > length[i, k] + extension:
                    if abs(r0 * along[i, k, 1] - r1 * along[i, k, 0]) < tolerance:
                        flat = True
                        break
            out[i, k] = flat


_flat_kernel = njit(cache=True, nogil=True)(_flat)


def flat_segments(known: np.ndarray, known_seen: np.ndarray, start: np.ndarray,
                  along: np.ndarray, length: np.ndarray, extension: float,
                  tolerance: float) -> np.ndarray:
    """(N, S) bool: segment k of robot i continues a flat surface of its known points (see
    :func:`_flat`); compiled where numba is."""
    f = np.float64
    out = np.empty(start.shape[:2], dtype=np.bool_)
    _flat_kernel(np.ascontiguousarray(known, f), np.ascontiguousarray(known_seen, np.bool_),
                 np.ascontiguousarray(start, f), np.ascontiguousarray(along, f),
                 np.ascontiguousarray(length, f), float(extension), float(tolerance), out)
    return out


def project_velocity(velocity: np.ndarray, directions: np.ndarray,
                     limits: np.ndarray) -> np.ndarray:
    """The safe velocity nearest to ``velocity``: its projection onto ``{v : v . u_m <= b_m}``.

    ``velocity`` (N, 2), or (N, Q, 2) for Q queries per robot against the same set;
    ``directions`` (N, M, 2) unit vectors toward obstacle points; ``limits`` (N, M) the
    allowed speeds toward them (``inf`` for unused slots; negative ones are taken as 0, so
    that standing still is always safe). Each point is taken as a surface facing the robot
    (a hit tells no more): conservative where a box's corner hides between two rays. Exact
    (see :func:`~.avoidance_velocity._project`).
    """
    v = np.asarray(velocity, dtype=np.float64)
    queries = np.ascontiguousarray(v[:, None, :] if v.ndim == 2 else v)
    out = np.empty_like(queries)
    if directions.shape[1] == 0:
        out[:] = queries
    else:
        _project_kernel(queries, np.ascontiguousarray(directions, dtype=np.float64),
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

    def limits(self, stop_gap: np.ndarray | float, brake_accel: float, reaction_time: float,
               neighbour_share: float) -> np.ndarray:
        """(N, M) allowed speeds toward the points for a robot that must stop at ``stop_gap``.

        An inferred point (a corner that may hide between two rays) forbids approaching it
        but never demands a retreat: it is taken at ``stop_gap`` or farther; a neighbour
        brakes too, so this robot closes only its share. A hard point is taken where it
        reads (the caller decides how far to trust it).
        """
        gaps = np.where(self.inferred, np.maximum(self.gaps, stop_gap), self.gaps)
        room = np.where(self.neighbour, neighbour_share, 1.0) * np.maximum(gaps - stop_gap, 0.0)
        limits = braking_limit(room, 0.0, brake_accel, reaction_time)
        return np.where(np.isfinite(gaps), limits, np.inf)


class ObstacleAvoidance:
    """The avoidance layer of all robots, with each robot's IR memory and following state."""

    def __init__(self, config: AvoidanceConfig, n_robots: int, body_radius: np.ndarray,
                 control_dt: float = 0.1,
                 arena_bounds: tuple[float, float, float, float] | None = None) -> None:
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
        """The arena walls (xmin, xmax, ymin, ymax) that robots ``rows`` know: one tuple, or a
        row per robot ((len(rows), 4))."""
        rows = np.asarray(rows, dtype=int)
        if self.bounds is None:
            self.bounds = np.full((self.n, 4), np.nan)
        self.bounds[rows] = np.broadcast_to(np.asarray(bounds, dtype=float), (rows.size, 4))

    def reset(self, rows: np.ndarray | None = None) -> None:
        """Forget everything (or, with ``rows``, only what those robots remember)."""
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
        self.dead_end = np.zeros(self.n, dtype=bool)  # the boundary followed ran into an end
        self.dead_ends = np.zeros(self.n, dtype=int)  # dead ends met on this side so far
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
        ``V0``; :func:`clipped_noise_std`): from all the robot's sensors together
        (the sensors are alike; many samples, a precise estimate), or from the
        sensor's own samples where that is higher (a sensor noisier than the
        others, as with a sensor fault) and it has ``noise_min_samples``. With
        fewer than ``noise_min_samples`` in all, their plain rms, or the rms
        change between the first two readings (the robot still at rest) if
        higher; ``noise_prior`` before that. Without noise an empty view reads
        ``V0`` throughout, and an obstacle seen for one step only is rare: the
        estimate is 0 (a glimpse alone does not count).
        """
        cfg = self.config
        last, before = self.last_volts[idx], self.previous_volts[idx]
        # the last reading, between two "nothing seen" ones: in an empty view it is noise
        # (comparisons with NaN, before the first readings, are False)
        excess = last - self.free_volts
        between = ((before <= self.free_volts + 1e-9) & (volts <= self.free_volts + 1e-9)
                   & (excess <= cfg.noise_band))
        slot = self.calls[idx] % self.noise_steps
        self.flicker[idx, slot] = np.where(between, np.maximum(excess, 0.0), np.nan)
        # the first two readings, the robot still at rest: a change is noise (of pairs with one
        # reading at V0, 1/3 do not change, 2/3 change by |n|: E[change^2] = 2/3 sigma^2)
        low, high = np.minimum(volts, last), np.maximum(volts, last)
        pair = (low <= self.free_volts + 1e-9) & (high <= self.free_volts + cfg.noise_band)
        change2 = np.sum(np.where(pair, (volts - last) ** 2, 0.0), axis=1)
        start = np.sqrt(1.5 * change2 / np.maximum(pair.sum(axis=1), 1))
        second = self.calls[idx] == 1
        self.start_noise[idx[second]] = start[second]
        self.previous_volts[idx] = last
        self.last_volts[idx] = volts
        if cfg.ir_noise_volts is not None:
            self.noise[idx] = cfg.ir_noise_volts
            return self.noise[idx]
        # the noise changes slowly: with enough samples, recomputed every noise_update seconds
        total = np.isfinite(self.flicker[idx]).sum(axis=(1, 2))
        due = ((total < cfg.noise_min_samples) | (self.calls[idx] % self.update_steps == 0)
               | np.isnan(self.noise[idx, 0]))
        if due.any():
            self.noise[idx[due]] = self._estimate(idx[due])
        return self.noise[idx]

    def _estimate(self, idx: np.ndarray) -> np.ndarray:
        """(N, 9) noise std, V, of the sensors of robots ``idx`` from their samples now."""
        cfg = self.config
        samples = self.flicker[idx]  # (N, T, 9)
        own, count = clipped_noise_std(samples, axis=1)  # (N, 9)
        pooled = samples.reshape(idx.size, -1)
        robot, total = clipped_noise_std(pooled, axis=1)  # (N,)
        # few samples yet: their rms, efficient (E[max(0, n)^2] = sigma^2 / 2) if less robust,
        # or the estimate from the start if higher (noise_prior before the second reading).
        # Noise flickers half the samples; one glimpse of an obstacle is not noise.
        valid = np.where(np.isfinite(pooled), pooled, 0.0)
        flickers = np.sum(valid > 0, axis=1)
        rms = np.sqrt(2.0 * np.sum(valid**2, axis=1) / np.maximum(total, 1))
        rms = np.where((flickers >= 2) & (flickers >= 0.25 * total), rms, 0.0)
        start = self.start_noise[idx]
        early = np.maximum(rms, np.where(np.isnan(start), cfg.noise_prior, start))
        robot = np.where(total >= cfg.noise_min_samples, robot, early)
        own = np.where(count >= cfg.noise_min_samples, own, 0.0)
        return np.maximum(own, robot[:, None])

    def classify_ir(self, idx: np.ndarray, ir: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 9) candidate and believed hits of the readings ``ir`` (m) of robots ``idx``.

        A candidate reads more than ``free_sigmas`` noise stds above the
        "nothing seen" voltage; it is believed when it reads more than
        ``trust_sigmas`` above it or when the sensor has had candidates for
        ``confirm_steps`` steps in a row. Call once per control step per
        robot: it advances the noise estimate and the runs.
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

    def _face_ends(self, idx: np.ndarray, position: np.ndarray, hits: np.ndarray,
                   measured: np.ndarray, angles: np.ndarray,
                   reach: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Where the face each ray sees must end: (N, 9, 2) points between ray j and j + 1, and
        (N, 9) whether there is one.

        As the robot moves, ray j's hits of the last ``face_scans`` scans trace the face it
        sees; three of them on a line give the face's line. A free neighbour ray crosses that
        line at a point the face cannot reach (the ray went on past it), so the face ends,
        a box's corner stands, before the crossing: the crossing is taken as the corner.
        Box corners that only one ray sees are found so before the robot is upon them.
        """
        cfg = self.config
        n, k = hits.shape[:2]
        back = (self.calls[idx, None] - np.arange(1, cfg.face_scans + 1)[None, :]) % (
            self.memory_steps)
        old = self.points[idx[:, None], back, :k]  # (N, S, 9, 2), newest first
        old_ok = self.seen[idx[:, None], back, :k] & ~self.floor_hit[idx[:, None], back]
        old_ok &= (self.calls[idx, None] > np.arange(cfg.face_scans)[None, :])[..., None]
        spread = np.linalg.norm(old - hits[:, None], axis=-1)
        far = old_ok & (spread > 0.03)
        # the oldest hit far enough away sets the line, the ones between must lie on it
        last = cfg.face_scans - 1 - np.argmax(far[:, ::-1], axis=1)  # (N, 9)
        rows = np.arange(n)[:, None]
        rays = np.arange(k)[None, :]
        anchor = old[rows, last, rays]  # (N, 9, 2)
        direction = anchor - hits
        length = np.maximum(np.linalg.norm(direction, axis=-1), 1e-9)
        along = direction / length[..., None]
        rel = old - hits[:, None]
        off = np.abs(rel[..., 0] * along[:, None, :, 1] - rel[..., 1] * along[:, None, :, 0])
        between = old_ok & (np.arange(cfg.face_scans)[None, :, None] < last[:, None, :]) & (
            spread > 0.005)
        on_line = between & (off < cfg.flat_tolerance)
        line_ok = measured & far.any(axis=1) & on_line.any(axis=1) & ~(
            between & ~on_line).any(axis=1)
        # the line of ray j against the free ray j + 1 (corner after j) or of ray j + 1
        # against the free ray j (corner before j + 1)
        nxt = np.roll(np.arange(k), -1)
        free = ~measured & (reach > 0)
        out = np.zeros((n, k, 2))
        ok = np.zeros((n, k), dtype=bool)
        for mine, other in ((np.arange(k), nxt), (nxt, np.arange(k))):
            p, d = hits[:, mine], along[:, mine]
            e = np.stack([np.cos(angles[:, other]), np.sin(angles[:, other])], axis=-1)
            # position + s e = p + t d
            det = d[..., 0] * e[..., 1] - d[..., 1] * e[..., 0]
            w = p - position[:, None, :]
            s_ray = (d[..., 0] * w[..., 1] - d[..., 1] * w[..., 0]) / np.where(
                np.abs(det) > 1e-6, -det, np.inf)
            use = (line_ok[:, mine] & free[:, other] & (np.abs(det) > 1e-6) & (s_ray > 0)
                   & ~ok)
            out = np.where(use[..., None], position[:, None, :] + s_ray[..., None] * e, out)
            ok |= use
        return out, ok

    def _between_rays(self, position: np.ndarray, hits: np.ndarray, measured: np.ndarray,
                      seen: np.ndarray, gaps: np.ndarray, reach: np.ndarray, angles: np.ndarray,
                      known: np.ndarray, known_seen: np.ndarray, face_corner: np.ndarray,
                      face_ok: np.ndarray, bounds: np.ndarray | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
        """One inferred obstacle point (N, 9, 2) in the 40 degree gap after each ray.

        Both rays j and j+1 hit: if other hit points (``known``, (N, K, 2): this
        and earlier scans) continue the line through the two hits, the surface
        is flat and as near as the nearest point of the segment between them;
        otherwise a box corner may hide between the rays. Box corners are right
        angles, so the corner sees the two hits at 90 degrees and lies on the
        circle over them (Thales): the point of that circle nearest to the robot
        is taken. Only one ray hits, nearer than ``corner_gap``: a surface facing
        it would have reached the other ray too, so it ends between them; the
        point is put at the hit's range, half-way to the free ray. Two hits on one arena
        wall (``bounds`` (N, 4), each robot's xmin, xmax, ymin, ymax) are flat.
        """
        cfg = self.config
        nxt = np.roll(np.arange(hits.shape[1]), -1)
        a, b = hits, hits[:, nxt]
        edge = b - a
        length = np.maximum(np.linalg.norm(edge, axis=-1), 1e-9)
        along = edge / length[..., None]
        t = np.clip(np.einsum("nkj,nkj->nk", position[:, None, :] - a, along) / length, 0.0, 1.0)
        on_segment = a + t[..., None] * edge
        # flat: a known hit on the same line, beyond either end of the segment
        flat = flat_segments(known, known_seen, a, along, length, cfg.flat_extension,
                             cfg.flat_tolerance)
        if bounds is not None:
            for axis, column in ((0, 0), (0, 1), (1, 2), (1, 3)):
                wall = bounds[:, column, None]
                flat |= (np.abs(a[..., axis] - wall) < cfg.flat_tolerance) & (
                    np.abs(b[..., axis] - wall) < cfg.flat_tolerance)
        middle = 0.5 * (a + b)
        to_robot = position[:, None, :] - middle
        to_robot /= np.maximum(np.linalg.norm(to_robot, axis=-1), 1e-9)[..., None]
        thales = middle + 0.5 * length[..., None] * to_robot
        # a corner cannot lie inside the body: nearer than tight_gap, it is put at tight_gap
        radius = (reach - gaps)[..., None]
        off_centre = thales - position[:, None, :]
        distance = np.maximum(np.linalg.norm(off_centre, axis=-1, keepdims=True), 1e-9)
        thales = position[:, None, :] + off_centre * np.maximum(
            1.0, (radius + cfg.tight_gap) / distance)
        # hits whose chord crosses the body lie on two obstacles (one convex obstacle holding
        # both would overlap the robot): no corner between them (a robot between two walls)
        chord_clear = np.linalg.norm(on_segment - position[:, None, :], axis=-1) > (
            radius[..., 0] + cfg.tight_gap)
        # ``measured``: hits beyond the minimum range (a nearer one is no point to draw lines by)
        both = measured & measured[:, nxt] & chord_clear
        pair_point = np.where(flat[..., None], on_segment, thales)

        near = gaps < cfg.corner_gap
        corner_here = near & seen & ~seen[:, nxt]  # the corner lies after ray j
        corner_next = near[:, nxt] & seen[:, nxt] & ~seen  # ... or before ray j+1
        half = 0.5 * cfg.sensor_spacing
        corner_range = np.where(corner_here, reach, reach[:, nxt])
        corner_angle = np.where(corner_here, angles + half, angles[:, nxt] - half)
        corner = position[:, None, :] + corner_range[..., None] * np.stack(
            [np.cos(corner_angle), np.sin(corner_angle)], axis=-1)
        # where the face a ray sees is known, it ends before the free neighbour ray (any range)
        single = (seen & ~seen[:, nxt]) | (seen[:, nxt] & ~seen)
        corner = np.where(face_ok[..., None], face_corner, corner)
        cornered = (corner_here | corner_next | (face_ok & single))
        points = np.where(both[..., None], pair_point, corner)
        return points, both | cornered

    def _refuted(self, points: np.ndarray, origins: np.ndarray, angles: np.ndarray,
                 reach: np.ndarray, radius: np.ndarray) -> np.ndarray:
        """(N, P) bool: a ray (from ``origins`` (N, R, 2) at ``angles`` (N, R), free from the
        body surface to ``reach`` (N, R) from its origin) passed through points (N, P, 2).

        Compiled (:func:`_refute`); ``refuted_reference`` in tests/reference.py is the numpy
        original."""
        cfg = self.config
        out = np.empty(points.shape[:2], dtype=np.bool_)
        f = np.float64
        _refute_kernel(np.ascontiguousarray(points, f), np.ascontiguousarray(origins, f),
                       np.ascontiguousarray(np.cos(angles), f),
                       np.ascontiguousarray(np.sin(angles), f),
                       np.ascontiguousarray(reach, f), np.ascontiguousarray(radius, f),
                       float(cfg.refute_width), float(cfg.refute_margin), out)
        return out

    def _constraints(self, idx: np.ndarray, position: np.ndarray, heading: np.ndarray,
                     ir: np.ndarray, neighbours: np.ndarray) -> Constraints:
        """The obstacle points of robots ``idx``: IR hits, points inferred between rays, neighbours.
        """
        cfg = self.config
        radius = self.body_radius[idx]
        angles = heading[:, None] + self.offsets[None, :]
        rays = np.stack([np.cos(angles), np.sin(angles)], axis=-1)  # (N, 9, 2)
        candidate, seen = self.classify_ir(idx, ir)
        # a reading at the sensor's minimum range means "this near or nearer" (a hard point)
        floor = ir <= cfg.ir_min_range + 1e-6
        hits = position[:, None, :] + (radius[:, None] + ir)[..., None] * rays
        k = cfg.n_sensors
        known = np.concatenate([hits, self.points[idx, :, :k].reshape(idx.size, -1, 2)], axis=1)
        known_seen = np.concatenate([seen, self.seen[idx, :, :k].reshape(idx.size, -1)], axis=1)
        face_corner, face_ok = self._face_ends(idx, position, hits, seen & ~floor, angles,
                                               radius[:, None] + ir)
        between, between_seen = self._between_rays(position, hits, seen & ~floor, seen, ir,
                                                   radius[:, None] + ir, angles, known,
                                                   known_seen, face_corner, face_ok,
                                                   None if self.bounds is None
                                                   else self.bounds[idx])
        slot = self.calls[idx] % self.memory_steps
        self.points[idx, slot] = np.concatenate([hits, between], axis=1)
        self.seen[idx, slot] = np.concatenate([seen, between_seen], axis=1)
        self.floor_hit[idx, slot] = floor
        self.ray_origin[idx, slot] = position
        self.ray_angle[idx, slot] = angles
        self.ray_reach[idx, slot] = radius[:, None] + ir
        # an inferred corner where a ray of the last memory seconds went on freely is not there:
        # the new ones against every remembered ray, the remembered ones against the new rays
        t = self.memory_steps
        self.seen[idx, slot, k:] &= ~self._refuted(
            between, self.ray_origin[idx][:, :, None, :].repeat(k, axis=2).reshape(-1, t * k, 2),
            self.ray_angle[idx].reshape(-1, t * k), self.ray_reach[idx].reshape(-1, t * k),
            radius)
        stored = self.points[idx, :, k:].reshape(-1, t * k, 2)
        self.seen[idx, :, k:] &= ~self._refuted(
            stored, np.repeat(position[:, None, :], k, axis=1), angles, radius[:, None] + ir,
            radius).reshape(-1, t, k)
        # a run of candidates just confirmed: its earlier hits (stored unbelieved) are real too
        confirmed = seen & (self.run[idx] == cfg.confirm_steps) & candidate
        for back in range(1, min(cfg.confirm_steps, self.memory_steps)):
            earlier = (self.calls[idx] - back) % self.memory_steps
            self.seen[idx[:, None], earlier[:, None], np.arange(k)] |= confirmed
        self.calls[idx] += 1

        n = idx.size
        points = self.points[idx].reshape(n, -1, 2)
        seen = self.seen[idx].reshape(n, -1)
        nb_rel = neighbours[:, :, 0:2]
        nb_ok = neighbours[:, :, 4] > 0.5
        rel = points - position[:, None, :]
        # remembered hits on a neighbour's body are stale (it moves): the neighbour term covers it
        on_neighbour = np.linalg.norm(rel[:, :, None, :] - nb_rel[:, None, :, :], axis=-1)
        on_neighbour = (on_neighbour < radius[:, None, None] + 0.08) & nb_ok[:, None, :]
        current = self.point_slot[None, :] == slot[:, None]
        on_neighbour = on_neighbour.any(axis=2)
        seen = seen & (current | ~on_neighbour)
        gaps = np.where(seen, np.linalg.norm(rel, axis=-1) - radius[:, None], np.inf)
        static = seen & ~on_neighbour
        static_gaps = np.where(static, gaps, np.inf)
        self.static_gap[idx] = static_gaps.min(axis=1, initial=np.inf)
        # the unit vector toward that point (zero when there is none), for a search that
        # follows walls (mechanical PSO's stagnation_walk="wall")
        if static_gaps.shape[1]:
            nearest_static = np.argmin(static_gaps, axis=1)
            toward = rel[np.arange(idx.size), nearest_static]
            toward = toward / np.maximum(np.linalg.norm(toward, axis=1), 1e-9)[:, None]
            self.static_direction[idx] = np.where(
                np.isfinite(self.static_gap[idx])[:, None], toward, 0.0)

        # the neighbour's radius is not told: it is taken equal to the robot's own
        nb_dist = np.linalg.norm(nb_rel, axis=-1)
        nb_gap = np.where(nb_ok, nb_dist - 2.0 * radius[:, None], np.inf)
        hard = current & ~self.point_inferred & np.tile(floor, (1, 2 * self.memory_steps))
        no = np.zeros(nb_gap.shape, dtype=bool)
        rel = np.concatenate([rel, nb_rel], axis=1)
        return Constraints(
            directions=rel / np.maximum(np.linalg.norm(rel, axis=-1), 1e-9)[..., None],
            gaps=np.concatenate([gaps, nb_gap], axis=1),
            inferred=np.concatenate([np.broadcast_to(self.point_inferred, gaps.shape), no],
                                    axis=1),
            neighbour=np.concatenate([np.zeros(gaps.shape, dtype=bool), ~no], axis=1),
            hard=np.concatenate([hard & seen, no], axis=1))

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
        safe_stage(rows, np.ascontiguousarray(c.directions, f), np.ascontiguousarray(c.gaps, f),
                   np.ascontiguousarray(c.inferred, np.bool_),
                   np.ascontiguousarray(c.neighbour, np.bool_),
                   np.ascontiguousarray(c.hard, np.bool_), np.ascontiguousarray(desired, f),
                   clock, self.side, self.follow_until, self.yield_until, self.turned_back,
                   self.dead_end, self.dead_ends, self.stuck, self.blocked, self.squeezing,
                   self.min_gap, tuple(float(x) for x in params), v)
        return v
