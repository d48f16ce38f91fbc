"""One physics substep of every robot's drive, compiled with numba (a core dependency).

The same model as :class:`swarmsearch_env.robotino.DriveModel` (set-point
delay, sense, onboard PI, DC motor eqs. 9-13, traction limit, micro-steps with
the free-body prediction, eqs. 1 and 6-7 for the body force), fused into one
pass over the robots. At 8 robots the numpy version
spends ~90 % of a substep in the overhead of ~50 small array operations; the
fused kernel removes it. ``DriveModel`` stays the reference: tests check (with the
numpy substeps of tests/reference.py) that
both give the same trajectories.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# columns of the per-robot parameter matrix
(R_WHEEL, GEAR, K_T, K_M, RES, IND, K_L, K_C, U_MAX, KP, KI, J_WHEEL, F_TRACTION,
 WHEEL_DISTANCE, COULOMB_SPEED, DELAY) = range(16)
N_PARAMS = 16


def parameter_matrix(drive) -> np.ndarray:  # type: ignore[no-untyped-def]
    """(N, N_PARAMS) float64 matrix of a DriveModel's per-robot figures."""
    cols = [drive.radius[:, 0], drive.n[:, 0], drive.k_t[:, 0], drive.k_m[:, 0],
            drive.res[:, 0], drive.ind[:, 0], drive.k_l[:, 0], drive.k_c[:, 0],
            drive.u_max[:, 0], drive.kp[:, 0], drive.ki[:, 0], drive.j_wheel[:, 0],
            drive.f_traction[:, 0], drive.wheel_distance[:, 0],
            np.full(drive.n_robots, drive.coulomb_speed), drive.delay]
    return np.ascontiguousarray(np.column_stack(cols), dtype=np.float64)


def _substep(rows, alpha_trig, params, setpoints, use_pi, active, current_scale, full_electrical,
             dt, micro, coupling, history, head, wheel_speed, integrator, current, voltage,
             slipping, slip_direction, energy, power, out):  # pragma: no cover - compiled
    """Advance every robot's drive by dt and write the global force and torque to ``out``.

    ``alpha_trig`` (N, 3, 2) holds cos and sin of each wheel's mounting angle, so
    that a wheel's direction phi + alpha costs one sine and cosine per robot.
    With ``use_pi`` the set-points go through the delay buffer ``history``
    (N, L, 3), ``head`` (N,); robot i's drive is updated ``micro[i]`` times per substep,
    the contact speeds advanced in between by ``coupling`` (N, 3, 3) times the
    wheel forces, and the mean force is applied.
    """
    n_robots = rows.shape[0]
    length = history.shape[1]
    sin_w = np.empty(3)
    cos_w = np.empty(3)
    contact = np.empty(3)
    target_speed = np.empty(3)
    force = np.empty(3)
    force_sum = np.empty(3)
    for i in range(n_robots):
        p = params[i]
        r, n = p[R_WHEEL], p[GEAR]
        phi, vx, vy, w = rows[i, 0], rows[i, 1], rows[i, 2], rows[i, 3]
        sin_phi, cos_phi = math.sin(phi), math.cos(phi)
        for j in range(3):
            cos_alpha, sin_alpha = alpha_trig[i, j, 0], alpha_trig[i, j, 1]
            s = sin_phi * cos_alpha + cos_phi * sin_alpha  # sin(phi + alpha)
            c = cos_phi * cos_alpha - sin_phi * sin_alpha  # cos(phi + alpha)
            sin_w[j] = s
            cos_w[j] = c
            contact[j] = c * vy - s * vx + p[WHEEL_DISTANCE] * w  # eq. (1) times r
            target_speed[j] = setpoints[i, j]
            force_sum[j] = 0.0
        if use_pi and length > 1:  # the set-points of drive_delay ago, interpolated
            k = (head[i] + 1) % length
            head[i] = k
            for j in range(3):
                history[i, k, j] = setpoints[i, j]
            lag = p[DELAY] / dt
            whole = math.floor(lag)
            frac = lag - whole
            newer = (k - int(whole)) % length
            older = (k - int(whole) - 1) % length
            for j in range(3):
                a = history[i, newer, j]
                target_speed[j] = a + frac * (history[i, older, j] - a)
        robot_power = 0.0
        steps = micro[i]
        h = dt / steps
        for m in range(steps):
            robot_power = 0.0
            for j in range(3):
                # encoders: a slipping wheel grips again once the ground has caught up
                if slipping[i, j] and (r * wheel_speed[i, j] - contact[j]) * slip_direction[i, j] \
                        <= 1e-6:
                    slipping[i, j] = False
                if not slipping[i, j]:
                    wheel_speed[i, j] = contact[j] / r
                ws = wheel_speed[i, j]
                # onboard PI with conditional anti-windup
                if use_pi:
                    error = target_speed[j] - ws
                    integ = integrator[i, j] + p[KI] * h * error
                    unclipped = p[KP] * error + integ
                    u = min(max(unclipped, -p[U_MAX]), p[U_MAX])
                    if not (unclipped != u and error * unclipped > 0.0):
                        integrator[i, j] = integ
                else:
                    u = min(max(setpoints[i, j], -p[U_MAX]), p[U_MAX])
                if not active[i]:
                    u = 0.0
                omega_m = n * ws  # eq. (12)
                steady = (u - p[K_M] * omega_m) / p[RES]  # eqs. (9)-(10)
                if full_electrical:
                    decay = math.exp(-p[RES] * h / p[IND])
                    cur = steady + (current[i, j] - steady) * decay
                else:
                    cur = steady
                cur *= current_scale[i, j]
                friction = p[K_L] * omega_m + p[K_C] * math.tanh(omega_m / p[COULOMB_SPEED])
                drive_force = (n / r) * (p[K_T] * cur - friction)  # eqs. (11)-(12)
                f = drive_force
                if slipping[i, j] or abs(drive_force) > p[F_TRACTION]:
                    if not slipping[i, j]:
                        slip_direction[i, j] = 1.0 if drive_force > 0.0 else -1.0
                    f = slip_direction[i, j] * p[F_TRACTION]
                    # a slipping wheel spins on its own inertia: J w' = n tau(w) - r f
                    k_t = p[K_T] * current_scale[i, j]
                    damping = n * n * (k_t * p[K_M] / p[RES] + p[K_L])
                    drive = (n * k_t * u / p[RES]
                             - n * p[K_C] * math.tanh(omega_m / p[COULOMB_SPEED]) - r * f)
                    target = drive / damping
                    new_speed = target + (ws - target) * math.exp(-damping * h / p[J_WHEEL])
                    if (r * new_speed - contact[j]) * slip_direction[i, j] <= 1e-6:
                        slipping[i, j] = False
                        wheel_speed[i, j] = contact[j] / r
                    else:
                        slipping[i, j] = True
                        wheel_speed[i, j] = new_speed
                current[i, j] = cur
                voltage[i, j] = u
                robot_power += u * cur
                force[j] = f
                force_sum[j] += f
            if robot_power > 0.0:
                energy[i] += robot_power * h
            if m + 1 < steps:  # the body answers the wheel forces as a free body
                for j in range(3):
                    contact[j] += h * (coupling[i, j, 0] * force[0] + coupling[i, j, 1] * force[1]
                                       + coupling[i, j, 2] * force[2])
        power[i] = robot_power
        fx = 0.0
        fy = 0.0
        torque = 0.0
        for j in range(3):
            f = force_sum[j] / steps
            fx -= sin_w[j] * f  # S_g^T f, eqs. (6)-(7)
            fy += cos_w[j] * f
            torque += p[WHEEL_DISTANCE] * f
        out[i, 0] = fx
        out[i, 1] = fy
        out[i, 2] = torque


substep = njit(cache=True, nogil=True)(_substep)
