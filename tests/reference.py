"""Numpy references of the package's compiled (numba) kernels, for the tests.

numba is a core dependency, so the package runs the compiled kernels only; their numpy
twins live here, where the tests compare them bit for bit (or to rounding) with the
kernels, and where a reader finds the same computation written with arrays:

- :func:`count_contacts_numpy`: ``world._count_contacts``, the contact bookkeeping;
- :class:`ReferenceWorld`: a World whose substeps run the numpy
  :class:`~swarmsearch_env.robotino.DriveModel` instead of ``drive_kernel.substep``;
- :func:`nearest_neighbours_numpy`: ``comms.nearest_neighbours``;
- :func:`read_arenas_numpy`, :func:`scan_numpy`: the IR and laser ray kernel
  (``sensors._cast_arenas``) by one numpy cast per arena;
- :func:`flat_reference`, :func:`refuted_reference`: the flat-surface test and the
  refutation of inferred points in the avoidance layer's compiled scan
  (``avoidance_points._flat_pair`` and ``_through``), for ``tests/reference_avoidance.py``
  (the numpy layer, which ``tests/test_avoidance_compiled.py`` and
  ``tests/test_avoidance_points.py`` compare with the compiled one).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from swarmsearch_env.policies.avoidance import ObstacleAvoidance
from swarmsearch_env.sensors import ArenaGeometry, IRSensors, LaserScanner, cast_rays
from swarmsearch_env.world import World, _restore


def count_contacts_numpy(ints, columns, sorted_ids, robot_of_sorted, static_events,
                          robot_events, touching, touched) -> None:
    """The same bookkeeping as ``world._count_contacts``, in numpy (its reference)."""
    rows = ints.reshape(-1, 4)
    rows = rows[rows[:, columns[3]] != 0]
    index = []
    for side in range(2):
        key = rows[:, columns[side]]
        j = np.minimum(np.searchsorted(sorted_ids, key), max(sorted_ids.size - 1, 0))
        index.append(np.where(sorted_ids[j] == key, robot_of_sorted[j], -1))
    a, b = index
    first = rows[:, columns[2]] != 0
    both = (a >= 0) & (b >= 0)
    n = touching.size
    touching[:] = 0
    for side in (a, b):
        mine = side >= 0
        touching += np.bincount(side[mine], minlength=n)
        robot_events += np.bincount(side[mine & both & first], minlength=n)
        static_events += np.bincount(side[mine & ~both & first], minlength=n)
    touched |= touching > 0


class ReferenceWorld(World):
    """A World stepping the drive with the numpy DriveModel (the fused kernel's reference)."""

    def _substeps(self, inputs: np.ndarray, use_pi: bool, mask: np.ndarray) -> None:
        """The control period as substeps of the numpy DriveModel (the reference)."""
        setpoints = inputs if use_pi else None
        held_voltage = None if use_pi else inputs
        drive, state, dt = self.drive, self.drive_state, self.dt
        alpha, wheel_distance = drive.alpha, drive.wheel_distance
        micro = self.micro_steps
        h = (dt / micro)[:, None]  # (N, 1) each robot's drive update
        uniform = bool(np.all(micro == micro[0]))
        out = self._force_rows()
        for _ in range(self.substeps):
            rows = self._read_motion()
            # rows of S_g, eq. (1): wheel i drives along (-sin(phi + alpha_i), cos(phi + alpha_i))
            angle = rows[:, 0:1] + alpha
            sin_a, cos_a = np.sin(angle), np.cos(angle)
            contact = cos_a * rows[:, 2:3] - sin_a * rows[:, 1:2] + wheel_distance * rows[:, 3:4]
            if setpoints is not None:
                delayed = drive.delayed_setpoints(state, setpoints, dt)
            f_sum = np.zeros_like(contact)
            updates = int(micro.max())
            for m in range(updates):
                # robots with fewer updates than this one are done: their state is kept
                done = None if uniform else micro <= m
                kept = state.copy() if done is not None and done.any() else None
                drive.sense(state, contact)
                if setpoints is None:
                    voltage = held_voltage
                else:
                    voltage = drive.controller_voltages(state, delayed, h)
                f_wheel = drive.step(state, voltage, contact, h, active=mask)
                if kept is not None:
                    _restore(state, kept, done)
                    f_wheel = np.where(done[:, None], 0.0, f_wheel)
                f_sum += f_wheel
                if m + 1 < updates:  # the body answers the forces as a free body till the next
                    contact = contact + h * np.einsum("nij,nj->ni", drive.coupling, f_wheel)
            f_wheel = f_sum / micro[:, None]
            # S_g^T f: the global force and torque of eqs. (6)-(7) in one product
            out[:, 0] = -np.einsum("ij,ij->i", sin_a, f_wheel)
            out[:, 1] = np.einsum("ij,ij->i", cos_a, f_wheel)
            out[:, 2] = np.einsum("ij,ij->i", wheel_distance * self._ones, f_wheel)
            self._apply_and_step(out)


def nearest_neighbours_numpy(positions: np.ndarray, velocities: np.ndarray,
                             present: np.ndarray, k: int, comm_range: float) -> np.ndarray:
    """:func:`nearest_neighbours` in numpy (the reference, and the fallback without numba)."""
    n = positions.shape[-2]
    batch = positions.shape[:-2]
    out = np.zeros(batch + (n, k, 5))
    if k == 0 or n < 2:
        return out
    rel = positions[..., None, :, :] - positions[..., :, None, :]  # [i, j] = p_j - p_i
    distance = np.sqrt(np.einsum("...k,...k->...", rel, rel))
    usable = present[..., None, :] & (distance <= comm_range) & ~np.eye(n, dtype=bool)
    distance = np.where(usable, distance, np.inf)
    m = min(k, n - 1)
    order = np.argsort(distance, axis=-1, kind="stable")[..., :m]
    valid = np.isfinite(np.take_along_axis(distance, order, axis=-1))[..., None]
    out[..., :m, 0:2] = np.where(valid, np.take_along_axis(rel, order[..., None], axis=-2), 0.0)
    rel_v = velocities[..., None, :, :] - velocities[..., :, None, :]
    out[..., :m, 2:4] = np.where(valid, np.take_along_axis(rel_v, order[..., None], axis=-2), 0.0)
    out[..., :m, 4] = valid[..., 0]
    return out


def read_arenas_numpy(self: IRSensors, poses: np.ndarray, arena_first: np.ndarray,
                      geometry: ArenaGeometry, radii: np.ndarray,
                      rng: np.random.Generator | None = None,
                      clip: bool = True) -> np.ndarray:
    """``IRSensors.read_arenas`` of ``self`` by one numpy ``read`` per arena (its reference).

    ``clip=False`` (with rng None): the raw distances min(hit, max_range), unclipped.
    """
    poses, first, radii = self._check_arena_args(poses, arena_first, geometry, radii)
    readers: dict[int, IRSensors] = self.__dict__.setdefault("_arena_readers", {})
    raw_spec = replace(self.spec, min_range=0.0, noise_std_volts=0.0)
    dist = np.empty((self.n_robots, self.spec.n_sensors))
    for a in range(geometry.n_arenas):  # per arena: the reference, not the fast path
        lo, hi = int(first[a]), int(first[a + 1])
        if hi == lo:
            continue
        reader = readers.get(a)
        if reader is None or reader.n_robots != hi - lo or reader.spec != raw_spec:
            reader = readers[a] = IRSensors(raw_spec, hi - lo)
        reader.mount_radius[:] = self.mount_radius[lo:hi]
        dist[lo:hi] = reader.read(
            poses[lo:hi], geometry.geometries[a], poses[lo:hi, :2], radii[lo:hi]
        )
    if not clip:
        return dist
    return self._finish_reading(dist, rng)


def scan_numpy(self: LaserScanner, poses: np.ndarray, first: np.ndarray,
               geometry: ArenaGeometry, radii: np.ndarray) -> np.ndarray:
    """``LaserScanner.scan_arenas``'s raw ranges min(hit, max_range) of ``self`` by one numpy
    ``cast_rays`` per arena (its reference)."""
    n, b = self.n_robots, self.angles.size
    angle = poses[:, 2:3] + self.angles  # (N, B)
    directions = np.stack([np.cos(angle), np.sin(angle)], axis=-1)
    heading = np.stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])], axis=-1)
    start = poses[:, :2] + self._forward[:, None] * heading
    ranges = np.empty((n, b))
    for a in range(geometry.n_arenas):  # per arena: the reference, not the fast path
        lo, hi = int(first[a]), int(first[a + 1])
        if hi == lo:
            continue
        owner = np.repeat(np.arange(hi - lo), b)
        origins = np.repeat(start[lo:hi], b, axis=0)
        ranges[lo:hi] = cast_rays(origins, directions[lo:hi].reshape(-1, 2),
                                  self.spec.max_range, geometry.geometries[a],
                                  poses[lo:hi, :2], radii[lo:hi], owner).reshape(-1, b)
    return ranges


def flat_reference(known: np.ndarray, known_seen: np.ndarray, start: np.ndarray,
                   along: np.ndarray, length: np.ndarray, extension: float,
                   tolerance: float) -> np.ndarray:
    """(N, S) bool: a seen point of ``known`` (N, K, 2) lies within ``tolerance`` of the line of
    segment k (from ``start`` along the unit ``along``, ``length`` long), more than
    ``extension`` beyond either end (the numpy of ``avoidance_points._flat_pair``)."""
    rel = known[:, None, :, :] - start[:, :, None, :]  # (N, S, K, 2)
    s = np.einsum("nkmj,nkj->nkm", rel, along)
    off = np.abs(rel[..., 0] * along[:, :, None, 1] - rel[..., 1] * along[:, :, None, 0])
    beyond = (s < -extension) | (s > length[..., None] + extension)
    return np.any(known_seen[:, None, :] & beyond & (off < tolerance), axis=2)


def refuted_reference(self: ObstacleAvoidance, points: np.ndarray, origins: np.ndarray,
                      angles: np.ndarray, reach: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """(N, P) bool: a ray (from ``origins`` (N, R, 2) at ``angles`` (N, R), free from the
    body surface to ``reach`` (N, R) from its origin) passed through points (N, P, 2)."""
    cfg = self.config
    e = np.stack([np.cos(angles), np.sin(angles)], axis=-1)  # (N, R, 2)
    w = points[:, :, None, :] - origins[:, None, :, :]  # (N, P, R, 2)
    along = np.einsum("nprj,nrj->npr", w, e)
    across = np.abs(w[..., 0] * e[:, None, :, 1] - w[..., 1] * e[:, None, :, 0])
    through = (across < cfg.refute_width) & (along > radius[:, None, None]) & (
        along < reach[:, None, :] - cfg.refute_margin)
    return through.any(axis=2)
