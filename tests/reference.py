"""Numpy references of the package's compiled (numba) kernels, for the tests.

numba is a core dependency, so the package runs the compiled kernels only; their numpy
twins live here, where the tests compare them bit for bit (or to rounding) with the
kernels, and where a reader finds the same computation written with arrays:

- :func:`count_contacts_numpy`: ``world._count_contacts``, the contact bookkeeping;
- :class:`ReferenceWorld`: a World whose substeps run the numpy
  :class:`~swarmsearch_env.robotino.DriveModel` instead of ``drive_kernel.substep``.
"""

from __future__ import annotations

import numpy as np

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
