"""Obstacle avoidance above the search layer, from the robot's own IR readings and neighbours.

The paper's avoidance module (Sec. 4.1) has priority over mechanical PSO and is
active when a collision threatens; it must avoid walls, boxes and other robots
(a failed robot included) and still let robots through the 0.6 m channel. It
uses only what a real Robotino has: its 9 IR distances (plus a short memory of
the hit points, kept in the arena frame through its own position estimate) and
the relative positions of the neighbours it is told of. Box corners can hide in
the 40 degree gaps between the rays, so points are inferred there too: the
nearest point of a flat surface between two hits, the worst right-angle corner
between them (Thales circle) when nothing shows the surface is flat, and the
end of a surface that one ray sees and its neighbour does not.

Each obstacle point (IR hit or neighbour) at gap ``g`` from the body surface, in
direction ``u``, limits the velocity toward it, ``v . u <= b(g)`` with the
braking curve ``b(g)`` of a robot that reacts after a delay and brakes at
``a`` to stop at ``g_stop`` (inside it, no approach and a gentle retreat); a
neighbour, which brakes too, is given half the gap. The desired
velocity is projected onto these half-planes, worst violation first, which
keeps the component along walls (sliding; in the channel the side walls cancel
and the robot passes). When the projection leaves little progress (a box or a
robot right in the way: a local minimum), the robot follows the obstacle
boundary on a consistent side until the way is free. Vectorised over robots
and constraints.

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

import numpy as np

from ..sensors import IRSpec, distance_to_volts, volts_to_distance

# An empty view reads V0 + max(0, n) volts, n ~ N(0, sigma^2) (clipped at "nothing seen", V0):
# the 75th percentile of its excess over V0 is sigma * Phi^-1(3/4) (the median would be 0).
_CLIPPED_EXCESS_Q75 = 0.6745


@dataclass(frozen=True)
class AvoidanceConfig:
    """Parameters of the avoidance layer (SI units)."""

    stop_gap: float = 0.06  # m, closest planned approach of the body surface (IR reads >= 0.04)
    brake_accel: float = 0.5  # m/s^2, deceleration planned when closing on an obstacle
    reaction_time: float = 0.3  # s, command latency and drive lag allowed for when braking
    retreat_gain: float = 2.0  # 1/s, back-off speed per metre of intrusion inside stop_gap
    neighbour_share: float = 0.5  # share of the gap to a neighbour that a robot may close
    memory: float = 1.0  # s, how long IR hit points are remembered
    corner_gap: float = 0.15  # m, a hit this near whose neighbour ray is free implies a corner
    flat_tolerance: float = 0.015  # m, hits this near a line continue a flat surface
    flat_extension: float = 0.03  # m, ... when they lie this far beyond the segment's ends
    follow_speed: float = 0.2  # m/s, speed along an obstacle boundary while blocked
    follow_range: float = 0.25  # m, obstacles nearer than this (gap) can be followed
    blocked_ratio: float = 0.3  # blocked: progress below this share of the desired speed
    follow_hold: float = 1.0  # s, keep following this long after the last blocked step
    default_side: int = 1  # +1: keep the obstacle on the right (turn left), -1: the other way
    passes: int = 8  # projection passes (worst constraint first)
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


def project_velocity(velocity: np.ndarray, directions: np.ndarray, limits: np.ndarray,
                     passes: int) -> np.ndarray:
    """Project ``velocity`` (N, 2) onto ``{v : v . u_m <= b_m}`` for all m.

    ``directions`` (N, M, 2) are unit vectors toward obstacles, ``limits`` (N, M)
    the allowed speeds toward them (``inf`` for unused slots). Each pass removes
    the worst violation; a final scaling guarantees that no approach speed stays
    above a non-negative limit.
    """
    v = velocity.copy()
    if directions.shape[1] == 0:
        return v
    rows = np.arange(v.shape[0])
    for _ in range(passes):
        violation = np.einsum("nmj,nj->nm", directions, v) - limits
        worst = np.argmax(violation, axis=1)
        amount = np.maximum(violation[rows, worst], 0.0)
        v = v - amount[:, None] * directions[rows, worst]
    approach = np.einsum("nmj,nj->nm", directions, v)
    ratio = np.where(approach > 1e-9, np.maximum(limits, 0.0) / np.maximum(approach, 1e-9),
                     np.inf)
    return v * np.minimum(1.0, ratio.min(axis=1))[:, None]


class ObstacleAvoidance:
    """The avoidance layer of all robots, with each robot's IR memory and following state."""

    def __init__(self, config: AvoidanceConfig, n_robots: int, body_radius: np.ndarray,
                 control_dt: float = 0.1) -> None:
        self.config = config
        self.n = n_robots
        self.body_radius = np.asarray(body_radius, dtype=float)
        self.offsets = np.arange(config.n_sensors) * config.sensor_spacing
        self.memory_steps = max(1, int(round(config.memory / control_dt)))
        self.point_slot = np.repeat(np.arange(self.memory_steps), 2 * config.n_sensors)
        self.noise_steps = max(2, int(round(config.noise_time / control_dt)))
        self.update_steps = max(1, int(round(config.noise_update / control_dt)))
        # the Robotino's sensor characteristic, for the voltage domain of the noise
        self.ir_spec = IRSpec(max_range=config.ir_max_range)
        self.free_volts = float(distance_to_volts(np.asarray(config.ir_max_range), self.ir_spec))
        self.reset()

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
        self.blocked = np.zeros(self.n, dtype=bool)
        self.min_gap = np.full(self.n, np.inf)  # nearest obstacle or neighbour (share), m
        self.static_gap = np.full(self.n, np.inf)  # nearest IR point not on a neighbour, m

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

    def _between_rays(self, position: np.ndarray, hits: np.ndarray, seen: np.ndarray,
                      gaps: np.ndarray, reach: np.ndarray, angles: np.ndarray,
                      known: np.ndarray, known_seen: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One inferred obstacle point (N, 9, 2) in the 40 degree gap after each ray.

        Both rays j and j+1 hit: if other hit points (``known``, (N, K, 2): this
        and earlier scans) continue the line through the two hits, the surface
        is flat and as near as the nearest point of the segment between them;
        otherwise a box corner may hide between the rays. Box corners are right
        angles, so the corner sees the two hits at 90 degrees and lies on the
        circle over them (Thales): the point of that circle nearest to the robot
        is taken. Only one ray hits, nearer than ``corner_gap``: a surface facing
        it would have reached the other ray too, so it ends between them; the
        point is put at the hit's range, half-way to the free ray.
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
        rel = known[:, None, :, :] - a[:, :, None, :]  # (N, 9, K, 2)
        s = np.einsum("nkmj,nkj->nkm", rel, along)
        off = np.abs(rel[..., 0] * along[:, :, None, 1] - rel[..., 1] * along[:, :, None, 0])
        beyond = (s < -cfg.flat_extension) | (s > length[..., None] + cfg.flat_extension)
        flat = np.any(known_seen[:, None, :] & beyond & (off < cfg.flat_tolerance), axis=2)
        middle = 0.5 * (a + b)
        to_robot = position[:, None, :] - middle
        to_robot /= np.maximum(np.linalg.norm(to_robot, axis=-1), 1e-9)[..., None]
        thales = middle + 0.5 * length[..., None] * to_robot
        both = seen & seen[:, nxt]
        pair_point = np.where(flat[..., None], on_segment, thales)

        near = gaps < cfg.corner_gap
        corner_here = near & seen & ~seen[:, nxt]  # the corner lies after ray j
        corner_next = near[:, nxt] & seen[:, nxt] & ~seen  # ... or before ray j+1
        half = 0.5 * cfg.sensor_spacing
        corner_range = np.where(corner_here, reach, reach[:, nxt])
        corner_angle = np.where(corner_here, angles + half, angles[:, nxt] - half)
        corner = position[:, None, :] + corner_range[..., None] * np.stack(
            [np.cos(corner_angle), np.sin(corner_angle)], axis=-1)
        points = np.where(both[..., None], pair_point, corner)
        return points, both | corner_here | corner_next

    def _constraints(self, idx: np.ndarray, position: np.ndarray, heading: np.ndarray,
                     ir: np.ndarray, neighbours: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unit directions (N, M, 2) toward obstacle points and their effective gaps (N, M)."""
        cfg = self.config
        radius = self.body_radius[idx]
        angles = heading[:, None] + self.offsets[None, :]
        rays = np.stack([np.cos(angles), np.sin(angles)], axis=-1)  # (N, 9, 2)
        hits = position[:, None, :] + (radius[:, None] + ir)[..., None] * rays
        candidate, seen = self.classify_ir(idx, ir)
        k = cfg.n_sensors
        known = np.concatenate([hits, self.points[idx, :, :k].reshape(idx.size, -1, 2)], axis=1)
        known_seen = np.concatenate([seen, self.seen[idx, :, :k].reshape(idx.size, -1)], axis=1)
        between, between_seen = self._between_rays(position, hits, seen, ir,
                                                   radius[:, None] + ir, angles, known,
                                                   known_seen)
        slot = self.calls[idx] % self.memory_steps
        self.points[idx, slot] = np.concatenate([hits, between], axis=1)
        self.seen[idx, slot] = np.concatenate([seen, between_seen], axis=1)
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
        dist = np.linalg.norm(rel, axis=-1)
        directions = rel / np.maximum(dist, 1e-9)[..., None]
        gaps = np.where(seen, dist - radius[:, None], np.inf)
        static = seen & ~on_neighbour
        self.static_gap[idx] = np.where(static, gaps, np.inf).min(axis=1, initial=np.inf)

        nb_dist = np.linalg.norm(nb_rel, axis=-1)
        nb_dir = nb_rel / np.maximum(nb_dist, 1e-9)[..., None]
        # the neighbour brakes too: this robot closes only its share of the gap (the
        # neighbour's radius is not told; it is taken equal to the robot's own)
        nb_gap = np.where(nb_ok, (nb_dist - 2.0 * radius[:, None]) * cfg.neighbour_share, np.inf)
        return (np.concatenate([directions, nb_dir], axis=1),
                np.concatenate([gaps, nb_gap], axis=1))

    def safe_velocity(self, idx: np.ndarray, position: np.ndarray, heading: np.ndarray,
                      ir: np.ndarray, neighbours: np.ndarray, desired: np.ndarray,
                      time: float) -> np.ndarray:
        """The velocity (N, 2) nearest to ``desired`` that is safe; follows walls when blocked."""
        cfg = self.config
        directions, gaps = self._constraints(idx, position, heading, ir, neighbours)
        if not cfg.enabled or idx.size == 0:
            return desired.copy()
        limits = braking_limit(gaps, cfg.stop_gap, cfg.brake_accel, cfg.reaction_time)
        limits = np.where(np.isfinite(gaps), limits, np.inf)
        retreat = retreat_velocity(directions, gaps, cfg.stop_gap, cfg.retreat_gain)
        # the retreat is projected too: backing off one obstacle must not drive into another
        v = project_velocity(desired + retreat, directions, limits, cfg.passes)

        rows = np.arange(idx.size)
        speed = np.linalg.norm(desired, axis=1)
        unit = desired / np.maximum(speed, 1e-9)[:, None]
        progress = np.einsum("nj,nj->n", v, unit)
        nearest = np.argmin(gaps, axis=1)
        min_gap = gaps[rows, nearest]
        blocked = (speed > 0.02) & (progress < cfg.blocked_ratio * speed) & (
            min_gap < cfg.follow_range)
        # a new blocked episode picks the side that turns toward the desired direction
        violation = np.einsum("nmj,nj->nm", directions, desired) - limits
        normal = directions[rows, np.argmax(violation, axis=1)]
        left = np.column_stack([-normal[:, 1], normal[:, 0]])
        lean = np.einsum("nj,nj->n", left, unit)
        starting = blocked & (time > self.follow_until[idx])
        side = np.where(np.abs(lean) > 0.2, np.sign(lean), cfg.default_side)
        self.side[idx] = np.where(starting, side, self.side[idx])
        self.follow_until[idx] = np.where(blocked, time + cfg.follow_hold, self.follow_until[idx])
        following = (time <= self.follow_until[idx]) & (min_gap < cfg.follow_range)

        wall = directions[rows, nearest]
        tangent = self.side[idx, None] * np.column_stack([-wall[:, 1], wall[:, 0]])
        follow = np.where(following[:, None], v + cfg.follow_speed * tangent, v)
        follow = project_velocity(follow, directions, limits, cfg.passes)
        v = np.where(following[:, None], follow, v)
        self.blocked[idx] = blocked
        self.min_gap[idx] = min_gap
        return v
