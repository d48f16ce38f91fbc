"""The numpy avoidance layer: the reference for the compiled one (``policies/avoidance.py``).

:class:`ReferenceAvoidance` is :class:`~swarmsearch_env.policies.avoidance.ObstacleAvoidance`
as it was written with numpy arrays before its step was compiled (numba), method for method:
the IR noise stage, the obstacle points (IR hits, points inferred between the rays, the
memory and its refutation, neighbours) and the safe velocity (the two levels, boundary
following, yielding). It keeps the same state arrays (it inherits ``__init__`` and
``reset``), so ``tests/test_avoidance_compiled.py`` runs it beside the compiled layer on the
same inputs and compares every output and every state array bit for bit. A change of
behaviour is made in both (as the crowded-start fixes were: no corners by a neighbour's
body, the swept path on the tight level, the way kept along a boundary, no yielding when
cornered), so that the two keep checking each other.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from reference import flat_reference, refuted_reference

from swarmsearch_env.policies.avoidance import ObstacleAvoidance, project_velocity
from swarmsearch_env.sensors import distance_to_volts, volts_to_distance

_CLIPPED_EXCESS_Q75 = 0.6745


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


class ReferenceAvoidance(ObstacleAvoidance):
    """The avoidance layer in numpy (the module docstring)."""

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
                   measured: np.ndarray, hit: np.ndarray, angles: np.ndarray,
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
        free = ~hit & (reach > 0)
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
                      seen: np.ndarray, on_neighbour: np.ndarray, gaps: np.ndarray,
                      reach: np.ndarray, angles: np.ndarray,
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
        flat = flat_reference(known, known_seen, a, along, length, cfg.flat_extension,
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
        # (a hit on a neighbour is on a round robot: no corner by it)
        corner_here = near & seen & ~on_neighbour & ~seen[:, nxt]  # the corner lies after ray j
        corner_next = near[:, nxt] & seen[:, nxt] & ~on_neighbour[:, nxt] & ~seen  # or before j+1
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
        """(N, P) bool: a ray of the given scans passed through each point (numpy)."""
        return refuted_reference(self, points, origins, angles, reach, radius)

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
        # a hit on a neighbour's body (where it is told to be): no corner inferred by it
        ray_rel = (radius[:, None] + ir)[..., None] * rays
        on_body = np.linalg.norm(ray_rel[:, :, None, :] - neighbours[:, None, :, 0:2], axis=-1)
        on_body = ((on_body < radius[:, None, None] + 0.05)
                   & (neighbours[:, None, :, 4] > 0.5)).any(axis=2)
        hit = seen & ~floor
        static = hit & ~on_body
        face_corner, face_ok = self._face_ends(idx, position, hits, static, hit, angles,
                                               radius[:, None] + ir)
        between, between_seen = self._between_rays(position, hits, static, seen,
                                                   seen & on_body, ir,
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
        rows = np.arange(n)
        directions = c.directions
        speed = np.linalg.norm(desired, axis=1)
        unit = desired / np.maximum(speed, 1e-9)[:, None]
        comfort = self._level_limits(c, None, self.body_radius[idx])
        radius = self.body_radius[idx]
        tight = self._level_limits(c, unit, radius)
        # backing off what is measured inside the gap to keep (not inferred corners: they may
        # not be there); a reading at the minimum range may be at the body, for all it tells
        measured = np.where(c.inferred | c.neighbour, np.inf, np.where(c.hard, 0.0, c.gaps))
        retreat = np.concatenate([
            retreat_velocity(directions, measured, cfg.stop_gap, cfg.retreat_gain),
            retreat_velocity(directions, measured, cfg.tight_gap, cfg.retreat_gain)])
        both = project_velocity(np.concatenate([desired, desired]) + retreat,
                                np.concatenate([directions, directions]),
                                np.concatenate([comfort, tight]))
        moving = speed > 1e-3
        progress_comfort = np.einsum("nj,nj->n", both[:n], unit)
        progress_tight = np.einsum("nj,nj->n", both[n:], unit)
        squeeze = moving & self._in_passage(c, unit) & (
            progress_comfort < cfg.blocked_ratio * speed) & (
            progress_tight > progress_comfort + 0.05 * speed)
        v = np.where(squeeze[:, None], both[n:], both[:n])
        progress = np.where(squeeze, progress_tight, progress_comfort)

        nearest = np.argmin(c.gaps, axis=1)
        min_gap = c.gaps[rows, nearest]
        blocked = moving & (progress < cfg.blocked_ratio * speed) & (min_gap < cfg.follow_range)
        # a new blocked episode picks the side that turns toward the desired direction, round
        # the nearest obstacle ahead
        ahead = np.einsum("nmj,nj->nm", directions, unit) > 0.0
        blocking = np.argmin(np.where(ahead, c.gaps, np.inf), axis=1)
        blocking = np.where(ahead[rows, blocking], blocking, nearest)
        normal = directions[rows, blocking]
        left = np.column_stack([-normal[:, 1], normal[:, 0]])
        lean = np.einsum("nj,nj->n", left, unit)
        starting = blocked & (time > self.follow_until[idx])
        side = np.where(np.abs(lean) > 0.2, np.sign(lean), cfg.default_side)
        self.side[idx] = np.where(starting, side, self.side[idx])
        self.follow_until[idx] = np.where(blocked, time + cfg.follow_hold, self.follow_until[idx])
        following = (time <= self.follow_until[idx]) & (min_gap < cfg.follow_range)
        wall = directions[rows, nearest]
        tangent = self.side[idx, None] * np.column_stack([-wall[:, 1], wall[:, 0]])
        # the way along the boundary is kept where the nearest point jumps to the other side
        flip = following & ~starting & (
            np.einsum("nj,nj->n", tangent, self.follow_tangent[idx]) < -0.5)
        self.side[idx] = np.where(flip, -self.side[idx], self.side[idx])
        tangent = np.where(flip[:, None], -tangent, tangent)

        # the nearest neighbour, and whether it is in the way this robot wants to go
        nb_gaps = np.where(c.neighbour, c.gaps, np.inf)
        nb = np.argmin(nb_gaps, axis=1)
        toward = directions[rows, nb]
        in_the_way = (nb_gaps[rows, nb] < cfg.yield_range) & (
            np.einsum("nj,nj->n", toward, unit) > 0.3)
        away = -toward + 0.5 * np.column_stack([toward[:, 1], -toward[:, 0]])  # back and right
        away /= np.linalg.norm(away, axis=1)[:, None]
        # round an obstacle no faster than the robot could stop short of the nearest point;
        # keeping stop_gap where that leaves a way, closely (the tight level) where not
        follow_speed = np.clip(braking_limit(min_gap, cfg.tight_gap, cfg.brake_accel,
                                             cfg.reaction_time), 0.05, cfg.follow_speed)
        follow_query = v + follow_speed[:, None] * tangent
        off_wall = follow_speed[:, None] * (0.5 * tangent - wall)  # back off, still rounding
        moves = project_velocity(
            np.concatenate([follow_query, follow_query, cfg.follow_speed * away,
                            cfg.follow_speed * away, off_wall]),
            np.concatenate([directions] * 5),
            np.concatenate([comfort, self._level_limits(c, tangent, radius), comfort,
                            self._level_limits(c, away, radius), comfort])).reshape(5, n, 2)
        follow_moves = (np.linalg.norm(moves[0], axis=1) >= 0.25 * speed) | ~self._in_passage(
            c, tangent)
        follow = np.where(follow_moves[:, None], moves[0], moves[1])
        away_moves = (np.linalg.norm(moves[2], axis=1) >= 0.25 * cfg.follow_speed) | (
            ~self._in_passage(c, away))
        backing = np.where(away_moves[:, None], moves[2], moves[3])
        v = np.where(following[:, None], follow, v)
        # the boundary runs into a dead end (a concave corner): follow it the other way, at
        # most once every turn_back_after seconds
        dead_end = following & (np.linalg.norm(follow, axis=1) < 0.25 * np.minimum(
            speed, follow_speed))
        # in the open the first dead end of a side is taken for a convex corner come too close
        # (touching it, the points round it leave no way along it): the robot backs off the
        # boundary, still rounding it, and follows on; a second dead end turns it back
        open_end = dead_end & ~self._in_passage(c, tangent)
        new_end = dead_end & ~self.dead_end[idx]
        self.dead_ends[idx] = np.where(following, self.dead_ends[idx] + new_end, 0)
        backing_off = open_end & (self.dead_ends[idx] <= 1)
        v = np.where(backing_off[:, None], moves[4], v)
        turn_back = dead_end & ~backing_off & (time - self.turned_back[idx] > cfg.turn_back_after)
        self.side[idx] = np.where(turn_back, -self.side[idx], self.side[idx])
        self.turned_back[idx] = np.where(turn_back, time, self.turned_back[idx])
        self.follow_tangent[idx] = np.where(
            following[:, None], np.where(turn_back[:, None], -tangent, tangent), 0.0)
        self.dead_ends[idx] = np.where(turn_back, 0, self.dead_ends[idx])
        self.dead_end[idx] = dead_end
        # head-on in a passage where going round is blocked too: the tie-break picks the one
        # that yields
        stuck = dead_end & self._in_passage(c, unit)
        gives_way = np.where(np.abs(toward[:, 0]) >= np.abs(toward[:, 1]), toward[:, 0] > 0,
                             toward[:, 1] > 0)
        yielding = time <= self.yield_until[idx]
        renew = in_the_way & ((stuck & gives_way & moving) | yielding)
        self.yield_until[idx] = np.where(renew, time + cfg.yield_hold, self.yield_until[idx])
        yielding = time <= self.yield_until[idx]
        # a robot that cannot back off makes no room by yielding: it does not yield
        backs = np.linalg.norm(backing, axis=1) >= 0.25 * cfg.follow_speed
        self.yield_until[idx] = np.where(yielding & ~backs, -np.inf, self.yield_until[idx])
        v = np.where((yielding & backs)[:, None], backing, v)
        # nothing safe comes near what the search asks: the robot should look round (the rays
        # then sweep the gaps between them, and inferred corners that are not there are dropped)
        self.stuck[idx] = moving & (np.linalg.norm(v, axis=1) < 0.25 * speed) & (
            min_gap < cfg.follow_range)
        self.blocked[idx] = blocked
        self.squeezing[idx] = squeeze
        self.min_gap[idx] = min_gap
        return v

    def _in_passage(self, c: Constraints, heading_for: np.ndarray) -> np.ndarray:
        """(N,) bool: measured obstacles beside the way along ``heading_for`` (N, 2) on both
        sides, within ``passage_gap``: a passage, where the tight level may be used."""
        cfg = self.config
        toward = np.einsum("nmj,nj->nm", c.directions, heading_for)
        cross = (heading_for[:, None, 0] * c.directions[..., 1]
                 - heading_for[:, None, 1] * c.directions[..., 0])
        close = (toward < cfg.beside_cosine) & (c.gaps < cfg.passage_gap) & ~c.inferred
        return (close & (cross > 0.0)).any(axis=1) & (close & (cross < 0.0)).any(axis=1)

    def _level_limits(self, c: Constraints, heading_for: np.ndarray | None,
                      radius: np.ndarray) -> np.ndarray:
        """(N, M) allowed speeds toward the points: keeping ``stop_gap`` from everything
        (``heading_for`` None), or on the tight level for motion along ``heading_for``
        (N, 2) unit vectors: things beside the way (or behind, or off the path the bodies of
        ``radius`` (N,) sweep along it by ``tight_gap`` or more) may be passed at
        ``tight_gap``, what lies ahead is still stopped ``stop_gap`` short of.

        A reading at the minimum range may be at the body: no approach to it at all, unless
        it lies beside the way on the tight level (then where it reads). On the tight level an
        inferred corner allows ``creep_speed`` toward it at least.
        """
        cfg = self.config
        if heading_for is None:
            beside = np.zeros(c.gaps.shape, dtype=bool)
        else:
            beside = np.einsum("nmj,nj->nm", c.directions, heading_for) < cfg.beside_cosine
            # or off the path the body sweeps (passed at tight_gap or more; a neighbour is a
            # body of the robot's radius)
            lateral = np.abs(c.directions[..., 0] * heading_for[:, None, 1]
                             - c.directions[..., 1] * heading_for[:, None, 0])
            reach = np.where(c.neighbour, radius[:, None] + radius[:, None], radius[:, None])
            with np.errstate(invalid="ignore"):  # an unused slot: inf times 0
                beside |= (c.gaps + reach) * lateral >= reach + cfg.tight_gap
        limits = c.limits(np.where(beside, cfg.tight_gap, cfg.stop_gap), cfg.brake_accel,
                          cfg.reaction_time, cfg.neighbour_share)
        if heading_for is not None:
            # an inferred corner is a guess: on the tight level it slows the robot to a creep
            # (a real one is then seen and measured) but never stops it
            limits = np.where(c.inferred, np.maximum(limits, cfg.creep_speed), limits)
        return np.where(c.hard & ~beside, 0.0, limits)

