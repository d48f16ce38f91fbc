"""The Festo Robotino: parameters, kinematics (eqs. 1-4), DC motor and drive (eqs. 5-15).

Everything here is vectorised over robots: per-robot quantities are arrays of
shape (N,) and per-wheel quantities arrays of shape (N, 3). Units are SI
throughout (m, s, kg, rad, V, A, N, W, J).

Frames: the arena ("global") frame has x right and y up; a robot's body frame
has x forward (IR sensor 1) and y to the left, rotated by phi from the global
frame. Wheel i drives along ``(-sin alpha_i, cos alpha_i)`` in the body frame
(the rows of S_l, eq. 4), and a positive wheel speed spins the robot
counter-clockwise for pure rotation.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

GRAVITY = 9.81  # m/s^2
# s; a longer command-to-motion delay is a mistake (each robot keeps a set-point per substep of it)
MAX_DRIVE_DELAY = 2.0
# one drive update may let the wheel-speed loop decay by at most this factor x its rate: an
# explicit update of a loop faster than the substep would overshoot (see DriveModel.micro_steps)
MAX_DRIVE_STIFFNESS = 1.0


@dataclass(frozen=True)
class RobotinoParams:
    """Physical figures of one Robotino; defaults are the paper's Robotino 2.

    Sources are in ../shared/robotino/PARAMETERS.md; figures marked
    "unconfirmed" there are the best available and flagged so here too.
    """

    # --- geometry and drive train ---
    wheel_radius: float = 0.040  # r, m (Robotino 2 parameter files)
    wheel_distance: float = 0.125  # R, centre to wheel, m (0.130 m also seen)
    wheel_angles_deg: tuple[float, float, float] = (0.0, 120.0, 240.0)  # alpha_i (paper Fig. 4)
    gear_ratio: float = 16.0  # n, paper eq. (12)
    body_radius: float = 0.185  # m, 370 mm diameter (unconfirmed)
    mass: float = 11.0  # m, kg (unconfirmed; Robotino 3 models use 20 kg)
    yaw_inertia: float | None = None  # J, kg m^2; None = solid disc m * radius^2 / 2
    wheel_inertia: float = 0.0  # wheel + pulley inertia about its axle, kg m^2 (not published)

    # --- Dunkermotoren GR 42x25 (paper Fig. 7) ---
    resistance: float = 5.95  # R_Omega, Ohm
    inductance: float = 8.9e-3  # L, H (L/R about 1.5 ms)
    torque_constant: float = 0.0514  # k_t, N m / A
    back_emf_constant: float = 0.0514  # k_m, V s / rad (taken equal to k_t)
    rotor_inertia: float = 1.14e-6  # J_m, kg m^2 (identified; datasheet start value 7.1e-6)
    viscous_friction: float = 2.3e-5  # k_l, N m s / rad (2.03e-5 to 2.37e-5 across 3 motors)
    coulomb_friction: float = 7.5e-3  # N m at the motor shaft (7e-3 to 8e-3)
    battery_voltage: float = 24.0  # V, 2 x 12 V lead-acid (22 V empty, 24.5 V full)

    # --- onboard wheel speed controller (firmware PI, tuned here in SI units; the
    # identified one is the preset "robotino2-identified") ---
    speed_kp: float = 0.6  # V per rad/s of wheel speed error
    speed_ki: float = 6.0  # V per rad of integrated wheel speed error
    # s from an omnidrive command to the wheel set-points acting on the PI (a transport
    # delay: network, firmware); identified about 0.15 s (PARAMETERS.md), 0 here
    drive_delay: float = 0.0

    # --- wheel-ground contact ---
    traction_coefficient: float = 0.6  # mu of the omni wheel rollers on the floor (unconfirmed)

    # --- command limits (used for the env's action space) ---
    max_linear_speed: float = 1.0  # m/s; the motors reach about 1.1 m/s rim speed at 24 V
    max_angular_speed: float = 3.0  # rad/s

    def __post_init__(self) -> None:
        positive = (
            "wheel_radius", "wheel_distance", "gear_ratio", "body_radius", "mass",
            "resistance", "inductance", "torque_constant", "back_emf_constant",
            "rotor_inertia", "battery_voltage", "max_linear_speed", "max_angular_speed",
        )
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(
                    f"RobotinoParams.{name} must be a finite number > 0, got {value!r}")
        non_negative = (
            "wheel_inertia", "viscous_friction", "coulomb_friction", "speed_kp", "speed_ki",
            "traction_coefficient", "drive_delay",
        )
        for name in non_negative:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(
                    f"RobotinoParams.{name} must be a finite number >= 0, got {value!r}")
        if self.drive_delay > MAX_DRIVE_DELAY:
            raise ValueError(f"RobotinoParams.drive_delay must be at most {MAX_DRIVE_DELAY} s, "
                             f"got {self.drive_delay!r}")
        if self.yaw_inertia is not None and not (
            math.isfinite(self.yaw_inertia) and self.yaw_inertia > 0
        ):
            raise ValueError(
                f"RobotinoParams.yaw_inertia must be > 0 or None, got {self.yaw_inertia!r}"
            )
        if len(self.wheel_angles_deg) != 3:
            raise ValueError(
                f"RobotinoParams.wheel_angles_deg needs 3 angles, got {self.wheel_angles_deg!r}"
            )
        gaps = np.diff(np.sort(np.asarray(self.wheel_angles_deg, dtype=float) % 360.0))
        if not np.allclose(gaps, 120.0):
            # The drive model relies on S_l^T S_l = diag(3/2, 3/2, 3 R^2): 120-degree spacing.
            raise ValueError(
                "RobotinoParams.wheel_angles_deg must be 120 degrees apart, "
                f"got {self.wheel_angles_deg!r}"
            )

    @property
    def yaw_inertia_value(self) -> float:
        """J in kg m^2: the given value, or a solid disc of the body radius."""
        if self.yaw_inertia is not None:
            return self.yaw_inertia
        return 0.5 * self.mass * self.body_radius**2

    @property
    def stall_current(self) -> float:
        """Current at the battery voltage with the shaft held still: U / R_Omega."""
        return self.battery_voltage / self.resistance

    @property
    def no_load_motor_speed(self) -> float:
        """Motor shaft speed (rad/s) at the battery voltage with no load, friction included."""
        k_t, k_m, res = self.torque_constant, self.back_emf_constant, self.resistance
        drive = k_t * self.battery_voltage / res - self.coulomb_friction
        return drive / (k_t * k_m / res + self.viscous_friction)

    @property
    def no_load_rim_speed(self) -> float:
        """Wheel rim speed (m/s) at the no-load motor speed."""
        return self.no_load_motor_speed / self.gear_ratio * self.wheel_radius


ROBOTINO2 = RobotinoParams()

# Robotino 3 (second preset): gear 32, r = 0.060 m, R = 0.175 m (0.1826 m in URDF/Webots),
# body radius about 0.225 m, mass about 20 kg, wheels at 90/210/330 deg. Its motor is taken
# to be the same GR 42x25 (unconfirmed).
ROBOTINO3 = RobotinoParams(
    wheel_radius=0.060,
    wheel_distance=0.175,
    wheel_angles_deg=(90.0, 210.0, 330.0),
    gear_ratio=32.0,
    body_radius=0.225,
    mass=20.0,
)

# The onboard speed loop as identified on the motors of a Robotino 2 (PARAMETERS.md: PI, k_p
# 1.67, k_i 0.00114, delay about 0.15 s). The identification's motor model (the MATLAB project
# behind PARAMETERS.md's motor figures) applies U = k_p (w_ref - w) + k_i * integral of
# (w_ref - w) dt with w the motor shaft speed in rad/s and U in volts; k_i's time base is not
# stated there and is taken as seconds. Our PI acts on the wheel speed (w_motor = n w_wheel),
# so its gains are n times those. The loop is then a stiff P controller (its integral term is
# negligible) that tracks with a droop of about 3 % and saturates the motors on any step of
# more than a few cm/s; the drive model steps it stably (DriveModel.micro_steps).
IDENTIFIED_CONTROLLER: dict[str, float] = {
    "speed_kp": 1.67 * ROBOTINO2.gear_ratio,  # V per rad/s of wheel speed error (26.7)
    "speed_ki": 0.00114 * ROBOTINO2.gear_ratio,  # V per rad of wheel speed error (0.018)
    "drive_delay": 0.15,  # s
}
ROBOTINO2_IDENTIFIED = dataclasses.replace(ROBOTINO2, **IDENTIFIED_CONTROLLER)

PRESETS: dict[str, RobotinoParams] = {
    "robotino2": ROBOTINO2,
    "robotino2-identified": ROBOTINO2_IDENTIFIED,
    "robotino3": ROBOTINO3,
}


def make_params(preset: str = "robotino2", overrides: Mapping[str, float] | None = None) -> (
    RobotinoParams
):
    """A preset with some fields replaced; unknown preset or field names raise ValueError.

    Args:
        preset: a key of :data:`PRESETS` ("robotino2", "robotino2-identified", "robotino3").
        overrides: RobotinoParams field -> value (SI units, as the fields; a sequence for
            ``wheel_angles_deg``), or None.

    Returns:
        The RobotinoParams (checked when built).

    Raises:
        ValueError: for an unknown preset or field, or a bad value.
    """
    if preset not in PRESETS:
        raise ValueError(f"unknown robot preset {preset!r}; known: {sorted(PRESETS)}")
    if not overrides:
        return PRESETS[preset]  # frozen and checked when built: no copy needed
    overrides = dict(overrides)
    names = {f.name for f in dataclasses.fields(RobotinoParams)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise ValueError(f"unknown robot parameter(s) {unknown}; known: {sorted(names)}")
    if "wheel_angles_deg" in overrides:
        overrides["wheel_angles_deg"] = tuple(overrides["wheel_angles_deg"])  # type: ignore[arg-type]
    return dataclasses.replace(PRESETS[preset], **overrides)


# ---------------------------------------------------------------------------
# Kinematics, eqs. (1)-(4)
# ---------------------------------------------------------------------------


def wheel_matrix(params: RobotinoParams) -> np.ndarray:
    """S_l of eq. (4): body-frame velocity [vx, vy, omega] -> wheel rim speeds (3, 3)."""
    alpha = np.radians(np.asarray(params.wheel_angles_deg, dtype=float))
    return np.column_stack(
        [-np.sin(alpha), np.cos(alpha), np.full(3, params.wheel_distance)]
    )


def rotation_inverse(phi: np.ndarray) -> np.ndarray:
    """T_rot^-1 = T_rot^T of eq. (4), shape (N, 3, 3): global -> body frame."""
    phi = np.asarray(phi, dtype=float)
    c, s = np.cos(phi), np.sin(phi)
    out = np.zeros(phi.shape + (3, 3))
    out[..., 0, 0] = c
    out[..., 0, 1] = s
    out[..., 1, 0] = -s
    out[..., 1, 1] = c
    out[..., 2, 2] = 1.0
    return out


def global_to_body(u_dot: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Global velocity [x', y', phi'] (N, 3) -> body-frame [vx, vy, omega] (N, 3)."""
    c, s = np.cos(phi), np.sin(phi)
    out = np.empty_like(u_dot, dtype=float)
    out[:, 0] = c * u_dot[:, 0] + s * u_dot[:, 1]
    out[:, 1] = -s * u_dot[:, 0] + c * u_dot[:, 1]
    out[:, 2] = u_dot[:, 2]
    return out


def body_to_global(v_body: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Body-frame [vx, vy, omega] (N, 3) -> global velocity [x', y', phi'] (N, 3), eq. (6)."""
    c, s = np.cos(phi), np.sin(phi)
    out = np.empty_like(v_body, dtype=float)
    out[:, 0] = c * v_body[:, 0] - s * v_body[:, 1]
    out[:, 1] = s * v_body[:, 0] + c * v_body[:, 1]
    out[:, 2] = v_body[:, 2]
    return out


def body_to_wheel_speeds(v_body: np.ndarray, s_l: np.ndarray, wheel_radius: np.ndarray) -> (
    np.ndarray
):
    """Wheel angular speeds omega_i (N, 3) from body-frame velocity (N, 3): eq. (4) without T_rot.

    ``s_l`` is (N, 3, 3) (one S_l per robot) or (3, 3); ``wheel_radius`` (N,) or scalar.
    """
    rim = np.einsum("...ij,...j->...i", s_l, v_body)
    return rim / np.reshape(wheel_radius, (-1, 1))


def wheel_speeds_to_body(omega: np.ndarray, s_l: np.ndarray, wheel_radius: np.ndarray) -> (
    np.ndarray
):
    """Inverse of :func:`body_to_wheel_speeds`: body-frame velocity from wheel speeds."""
    rim = omega * np.reshape(wheel_radius, (-1, 1))
    return np.linalg.solve(s_l, rim[..., None])[..., 0]


def global_to_wheel_speeds(
    u_dot: np.ndarray, phi: np.ndarray, s_l: np.ndarray, wheel_radius: np.ndarray
) -> np.ndarray:
    """Eq. (4): omega = (1/r) S_l T_rot^-1 u_dot, vectorised over robots."""
    return body_to_wheel_speeds(global_to_body(u_dot, phi), s_l, wheel_radius)


def wheel_forces_to_body_wrench(f_wheel: np.ndarray, s_l: np.ndarray) -> np.ndarray:
    """Eq. (7): wheel drive forces (N, 3) -> body-frame [f_x, f_y, l_phi] = S_l^T f."""
    return np.einsum("...ji,...j->...i", s_l, f_wheel)


def required_currents(
    params: RobotinoParams,
    phi: float,
    u_dot: np.ndarray,
    u_ddot: np.ndarray,
) -> np.ndarray:
    """Motor currents (3,) that produce a global motion, eqs. (8) and (13)-(15).

    Rolling wheels, quasi-static current; Coulomb friction included. The paper's
    eq. (15) is this relation written with the derivative of T_rot^T; here the
    same terms are evaluated from eqs. (8), (13) and (14) directly.
    """
    p = params
    s_l = wheel_matrix(p)
    t_inv = rotation_inverse(np.asarray(phi))
    t_inv_dot = np.zeros((3, 3))  # d/dt T_rot^T = phi' * dT^T/dphi
    c, s = math.cos(phi), math.sin(phi)
    t_inv_dot[0, 0], t_inv_dot[0, 1] = -s * u_dot[2], c * u_dot[2]
    t_inv_dot[1, 0], t_inv_dot[1, 1] = -c * u_dot[2], -s * u_dot[2]
    mass_matrix = np.diag([p.mass, p.mass, p.yaw_inertia_value])  # M, eq. (5)
    f_drag = np.linalg.solve(s_l.T, t_inv @ mass_matrix @ u_ddot)  # eq. (8)
    omega = s_l @ t_inv @ u_dot / p.wheel_radius  # eq. (4)
    omega_dot = (s_l @ t_inv_dot @ u_dot + s_l @ t_inv @ u_ddot) / p.wheel_radius  # eq. (14)
    n, r = p.gear_ratio, p.wheel_radius
    j_wheel = p.rotor_inertia * n**2 + p.wheel_inertia
    omega_m = n * omega
    friction = p.viscous_friction * omega_m + p.coulomb_friction * np.sign(omega_m)
    # eq. (13) solved for c: k_t n c / r = f_drag + J n^2 omega'/r + n * friction / r
    return (r * f_drag + j_wheel * omega_dot + n * friction) / (n * p.torque_constant)


# ---------------------------------------------------------------------------
# The drive: onboard speed controller, DC motors (eqs. 9-13), traction limit
# ---------------------------------------------------------------------------


def _stack(params: Sequence[RobotinoParams], name: str) -> np.ndarray:
    return np.array([getattr(p, name) for p in params], dtype=float)


@dataclass
class DriveState:
    """Per-wheel state of every robot's drive train, arrays of shape (N, 3)."""

    wheel_speed: np.ndarray  # omega_i, rad/s, as the motor encoders measure it
    integrator: np.ndarray  # PI integral term, V
    current: np.ndarray  # c_i, A
    voltage: np.ndarray  # U_i actually applied (after saturation), V
    slipping: np.ndarray  # bool, wheel slips on the ground
    slip_direction: np.ndarray  # +1/-1, sign of (rim speed - ground speed) while slipping
    energy: np.ndarray  # (N,) electrical energy drawn from the battery, J
    power: np.ndarray  # (N,) electrical power at the last substep, W
    # (N, L, 3) ring buffer of the wheel set-points of the last L substeps (the drive delay);
    # L = 1 when no robot has a delay
    history: np.ndarray
    head: np.ndarray  # (N,) int, the slot of history written last

    @classmethod
    def zeros(cls, n: int, history: int = 1) -> DriveState:
        """At rest, with a set-point history of ``history`` substeps (all zero: stopped)."""
        z = np.zeros((n, 3))
        return cls(z.copy(), z.copy(), z.copy(), z.copy(), np.zeros((n, 3), bool),
                   z.copy(), np.zeros(n), np.zeros(n), np.zeros((n, max(1, history), 3)),
                   np.zeros(n, np.int64))

    def copy(self) -> DriveState:
        return DriveState(*(np.copy(getattr(self, f.name)) for f in dataclasses.fields(self)))


@dataclass
class DriveModel:
    """The drive trains of N (possibly different) Robotinos, vectorised.

    ``step`` advances one physics substep: the onboard PI turns wheel speed
    set-points into voltages (saturated at the battery), the DC motor model
    (eqs. 9-13) turns voltages into currents and shaft torques, and the
    wheel-ground contact turns those into drive forces, capped by traction so
    that a wheel slips instead of pushing harder. The inertia of rotor and
    wheel (the J_m term of eq. 13) is folded into the body's mass matrix,
    exact for rolling wheels because S_l^T S_l = diag(3/2, 3/2, 3 R^2).

    The set-points reach the PI ``drive_delay`` seconds after they were
    commanded (:meth:`delayed_setpoints`: a ring buffer of one set-point per
    substep and robot, linearly interpolated between two substeps, so that the
    delay is continuous). A speed loop faster than the substep (the identified
    controller's: about 3 ms) is stepped :meth:`micro_steps` times per substep,
    the body's speed predicted in between as a free body (``coupling``).
    """

    params: Sequence[RobotinoParams]
    full_electrical: bool = False  # integrate L dc/dt (eq. 9) instead of the quasi-static current
    coulomb_speed: float = 20.0  # rad/s at the motor shaft over which Coulomb friction builds up

    def __post_init__(self) -> None:
        ps = list(self.params)
        if not ps:
            raise ValueError("DriveModel needs at least one robot")
        col = {name: _stack(ps, name)[:, None] for name in (
            "wheel_radius", "gear_ratio", "resistance", "inductance", "torque_constant",
            "back_emf_constant", "viscous_friction", "coulomb_friction", "battery_voltage",
            "speed_kp", "speed_ki", "rotor_inertia", "wheel_inertia",
        )}
        mass = _stack(ps, "mass")
        self.s_l = np.stack([wheel_matrix(p) for p in ps])  # (N, 3, 3)
        self.alpha = np.radians(np.array([p.wheel_angles_deg for p in ps], dtype=float))  # (N, 3)
        self.wheel_distance = _stack(ps, "wheel_distance")[:, None]  # (N, 1)
        self.s_l_inv = np.linalg.inv(self.s_l)
        self.radius = col["wheel_radius"]  # (N, 1)
        self.n = col["gear_ratio"]
        self.k_t = col["torque_constant"]
        self.k_m = col["back_emf_constant"]
        self.res = col["resistance"]
        self.ind = col["inductance"]
        self.k_l = col["viscous_friction"]
        self.k_c = col["coulomb_friction"]
        self.u_max = col["battery_voltage"]
        self.kp = col["speed_kp"]
        self.ki = col["speed_ki"]
        # inertia of rotor and wheel seen at the wheel axle, kg m^2
        self.j_wheel = col["rotor_inertia"] * self.n**2 + col["wheel_inertia"]
        # traction: each wheel carries a third of the weight
        self.f_traction = (
            _stack(ps, "traction_coefficient") * mass * GRAVITY / 3.0
        )[:, None]
        # effective mass and yaw inertia for the rigid body (J_m term of eq. 13 folded in)
        reflected = (self.j_wheel / self.radius**2)[:, 0]  # kg per wheel
        wheel_distance = _stack(ps, "wheel_distance")
        self.body_mass = mass + 1.5 * reflected
        self.body_inertia = _stack_inertia(ps) + 3.0 * wheel_distance**2 * reflected
        # (N, 3) factor on each motor's current (and so torque), set by actuator faults
        self.current_scale: np.ndarray | None = None
        self.delay = _stack(ps, "drive_delay")  # (N,) s
        # wheel contact speed change per wheel force impulse of a free body, S_l M^-1 S_l^T
        # (N, 3, 3); its eigenvalues are 3/(2 m) (twice) and 3 R^2 / J
        m_inv = np.stack([1.0 / self.body_mass, 1.0 / self.body_mass, 1.0 / self.body_inertia], 1)
        self.coupling = np.einsum("nij,nj,nkj->nik", self.s_l, m_inv, self.s_l)
        # how fast the drive force falls with rim speed (controller, back-EMF, viscous and the
        # slope of the smoothed Coulomb friction), N per m/s per wheel
        n, r = self.n[:, 0], self.radius[:, 0]
        motor = (self.k_t * (self.kp + self.k_m * self.n) / self.res
                 + self.n * (self.k_l + self.k_c / self.coulomb_speed))[:, 0]
        self.rim_damping = n / r**2 * motor

    @property
    def n_robots(self) -> int:
        return self.s_l.shape[0]

    def history_length(self, dt: float) -> int:
        """Substeps of set-points that :meth:`delayed_setpoints` keeps at substep ``dt``."""
        longest = float(self.delay.max())
        return 1 if longest <= 0 else int(math.floor(longest / dt)) + 2

    def micro_steps(self, dt: float) -> np.ndarray:
        """(N,) drive updates per physics substep ``dt`` that keep each robot's loop stable.

        A drive force that falls with rim speed at ``rim_damping`` on a body whose
        rim speeds answer a force at ``coupling`` makes a loop of rate ``rim_damping``
        x 3 max(1/(2 m), R^2/J); an explicit update of length h overshoots once
        h x rate exceeds 1 and goes unstable at 2. Today's PI stays at one update
        (about 0.9 at 20 ms substeps); the identified one needs about 12. Each
        robot gets its own count, so that its motion does not depend on the others.
        """
        rate = self.rim_damping * 3.0 * np.maximum(0.5 / self.body_mass,
                                                   self.wheel_distance[:, 0] ** 2
                                                   / self.body_inertia)
        return np.maximum(1, np.ceil(dt * rate / MAX_DRIVE_STIFFNESS - 1e-9)).astype(np.int64)

    def delayed_setpoints(self, state: DriveState, setpoints: np.ndarray, dt: float) -> (
        np.ndarray
    ):
        """Push this substep's set-points (N, 3) and return those of ``drive_delay`` ago.

        The delay is ``delay / dt`` substeps, linearly interpolated between the two
        nearest; before the first command the history holds zeros (stopped).
        """
        length = state.history.shape[1]
        if length < 2:
            return setpoints
        rows = np.arange(self.n_robots)
        state.head = (state.head + 1) % length
        state.history[rows, state.head] = setpoints
        steps = self.delay / dt
        whole = np.floor(steps).astype(np.int64)
        frac = (steps - whole)[:, None]
        newer = state.history[rows, (state.head - whole) % length]
        older = state.history[rows, (state.head - whole - 1) % length]
        return newer + frac * (older - newer)

    def wheel_setpoints(self, command_body: np.ndarray) -> np.ndarray:
        """Omnidrive command [vx, vy, omega] (N, 3), body frame -> wheel set-points, eq. (4)."""
        return body_to_wheel_speeds(command_body, self.s_l, self.radius[:, 0])

    def sense(self, state: DriveState, contact_speed: np.ndarray) -> None:
        """Encoders: a rolling wheel turns with the ground under it; a slipping one spins on."""
        rolling_speed = contact_speed / self.radius
        # a slipping wheel grips again once the ground has caught up with it
        if state.slipping.any():
            slip = self.radius * state.wheel_speed - contact_speed
            state.slipping &= slip * state.slip_direction > 1e-6
            state.wheel_speed = np.where(state.slipping, state.wheel_speed, rolling_speed)
        else:
            state.wheel_speed = rolling_speed

    def controller_voltages(
        self, state: DriveState, setpoints: np.ndarray, dt: float | np.ndarray
    ) -> np.ndarray:
        """The onboard PI: wheel speed error -> voltages, saturated; conditional anti-windup."""
        error = setpoints - state.wheel_speed
        integrator = state.integrator + self.ki * dt * error
        unclipped = self.kp * error + integrator
        voltage = np.minimum(np.maximum(unclipped, -self.u_max), self.u_max)
        # integrate only while unsaturated, or while the error drives out of saturation
        winding = (unclipped != voltage) & (error * unclipped > 0)
        state.integrator = np.where(winding, state.integrator, integrator)
        return voltage

    def step(
        self,
        state: DriveState,
        voltage: np.ndarray,
        contact_speed: np.ndarray,
        dt: float | np.ndarray,
        active: np.ndarray | None = None,
    ) -> np.ndarray:
        """Advance the motors by dt under ``voltage`` (N, 3); return wheel drive forces (N, 3).

        Call :meth:`sense` first so that rolling wheels carry the ground speed.
        ``contact_speed`` (N, 3) is the ground speed under each wheel along its
        drive direction (S_l times the body velocity), m/s. ``active`` (N,)
        masks robots whose motors are powered; the others get zero voltage.
        """
        r, n = self.radius, self.n
        if active is not None:
            voltage = voltage * active[:, None]
        omega_m = n * state.wheel_speed  # eq. (12)
        steady_current = (voltage - self.k_m * omega_m) / self.res  # eqs. (9)-(10), L c' = 0
        if self.full_electrical:
            # eq. (9) integrated exactly over dt with U and omega held (zero-order hold)
            decay = np.exp(-self.res * dt / self.ind)
            current = steady_current + (state.current - steady_current) * decay
        else:
            current = steady_current
        if self.current_scale is not None:
            current = current * self.current_scale  # actuator faults: 0 = open circuit
        friction = self.k_l * omega_m + self.k_c * np.tanh(omega_m / self.coulomb_speed)
        # eq. (11) with the J_m term in the body mass, and eq. (12): n l_load = r f_drag
        drive_force = (n / r) * (self.k_t * current - friction)

        # traction limit: a wheel that would exceed it slips
        onset = np.abs(drive_force) > self.f_traction
        if state.slipping.any() or onset.any():
            ground_force = self._slip(state, voltage, contact_speed, drive_force, onset, dt)
        else:
            ground_force = drive_force
        state.current = current
        state.voltage = voltage
        power = np.einsum("ij,ij->i", voltage, current)
        state.power = power
        # energy drawn from the battery; regenerative braking is not recovered
        state.energy += np.maximum(power, 0.0) * np.ravel(dt)  # dt: scalar or (N, 1)
        return ground_force

    def _slip(
        self,
        state: DriveState,
        voltage: np.ndarray,
        contact_speed: np.ndarray,
        drive_force: np.ndarray,
        onset: np.ndarray,
        dt: float | np.ndarray,
    ) -> np.ndarray:
        """Ground forces where some wheels slip; advances the slipping wheels' own speed."""
        r, n = self.radius, self.n
        onset &= ~state.slipping
        state.slip_direction = np.where(onset, np.sign(drive_force), state.slip_direction)
        slipping = state.slipping | onset
        ground_force = np.where(slipping, state.slip_direction * self.f_traction, drive_force)
        # a slipping wheel spins on its own inertia: J w' = n tau(w) - r f
        k_t = self.k_t if self.current_scale is None else self.k_t * self.current_scale
        damping = n**2 * (k_t * self.k_m / self.res + self.k_l)
        omega_m = n * state.wheel_speed
        drive = (n * k_t * voltage / self.res
                 - n * self.k_c * np.tanh(omega_m / self.coulomb_speed) - r * ground_force)
        steady = drive / damping
        decay = np.exp(-damping * dt / self.j_wheel)
        new_speed = steady + (state.wheel_speed - steady) * decay
        # it grips again if it falls back to the ground speed within the substep
        gripping = (r * new_speed - contact_speed) * state.slip_direction <= 1e-6
        still = slipping & ~gripping
        state.wheel_speed = np.where(
            still, new_speed, np.where(slipping, contact_speed / r, state.wheel_speed)
        )
        state.slipping = still
        return ground_force


def _stack_inertia(params: Sequence[RobotinoParams]) -> np.ndarray:
    return np.array([p.yaw_inertia_value for p in params], dtype=float)
