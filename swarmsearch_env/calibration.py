"""Identify a Robotino's drive from its REST interface (``swarmsearch calibrate``).

Mixed runs put real and simulated Robotinos in one search; they are comparable
only if the simulated ones move like the real ones. A calibration drives one
robot through a short, safe excitation, records what its REST interface gives,
and fits the drive model's parameters (:mod:`swarmsearch_env.robotino`) so that
a simulated robot answers the same commands the same way.

1. :class:`Excitation`: speed steps along body x, body y and in rotation at
   three amplitudes each (every step followed by a pause and by the same step
   backwards, so that the robot ends where it began), then a held-out sequence
   of mixed commands that the fit never sees (its first half, then its reverse).
   With the defaults it takes 38.5 s and stays within +-0.45 m of the start;
   :meth:`Excitation.required_area` is the clear square it needs.
2. :func:`record`: sends the commands every 100 ms (the drive stops 200 ms
   after the last one), reads the odometry (4 times per period in real time,
   stamping each new ``seq``), bumper, IR distances and the power management,
   and stops the robot (and raises :class:`CalibrationAborted`) on a bumper
   contact, an IR distance below the stop distance, or a robot that stops
   answering; it never leaves the robot moving. Against a lockstep emulator it
   steps the emulator once per command (fast); against a real robot it paces
   itself by the clock.
3. :func:`fit`: replays the recorded commands through the project's own
   :class:`~swarmsearch_env.world.World` (the model the simulated robots and
   the emulator run), one robot per parameter set in one batch, and fits the
   odometry speeds by Levenberg-Marquardt on a handful of parameters (a grid of
   delays and of the given and the identified controller first, then
   log-scaled parameters, a finite-difference Jacobian). Samples at which the
   simulated wheels slip, and outliers, are left out of each comparison. The
   uncertainty is the sandwich estimate at the optimum. A parameter whose
   uncertainty at the nominal odometry noise (1 % of the speeds) exceeds 10 %
   (10 ms for the delay, 1 % for the odometry scale) is not identified: it keeps
   its default and the reason is given; only a delay that the data bound to an
   odometry period, and whose default fits far worse, keeps its fitted value.
4. :func:`write_params` writes the fitted values as robot ``params`` overrides
   (the format a scenario robot's ``params`` and ``swarmsearch emulate
   --params`` take), :func:`write_report` the report (JSON) and
   :func:`plot_heldout` the measured against simulated held-out responses.

Fitted: ``drive_delay``, ``mass``, ``yaw_inertia``, ``speed_kp``, ``speed_ki``,
``viscous_friction``, ``coulomb_friction`` and an odometry scale error (the
odometry's linear speeds over the drive's; reported, not a drive parameter).
The rest cannot be told apart from these by the response (see
:data:`NOT_FITTED`).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .backends.rest import RequestRejected, RobotinoClient, RobotinoError, RobotUnreachable
from .robotino import (
    IDENTIFIED_CONTROLLER,
    MAX_DRIVE_DELAY,
    RobotinoParams,
    make_params,
)
from .scenario import Arena, RobotSpec, Scenario, Timing

__all__ = [
    "FIT_PARAMETERS",
    "NOT_FITTED",
    "CalibrationAborted",
    "CalibrationError",
    "CalibrationResult",
    "Excitation",
    "Recording",
    "fit",
    "plot_heldout",
    "record",
    "simulate",
    "write_params",
    "write_report",
]

logger = logging.getLogger(__name__)

COMMAND_PERIOD = 0.1  # s between commands: clients resend at 10 Hz, the drive stops at 0.2 s
WATCHDOG = 0.2  # s after the last command at which a Robotino's drive stops
SIM_DT = 0.02  # s, the physics substep of the default timing (0.1 s / 5)
# the odometry noise a fit expects: 1 % of the excitation's largest speeds (the emulator's
# default odometry noise is 1 % of the speed), at least NOISE_FLOOR (m/s, m/s, rad/s). The
# residuals are weighted by it, and it is the floor of the identifiability test.
RELATIVE_NOISE = 0.01
NOISE_FLOOR = np.array([0.001, 0.001, 0.005])
# identified: the response pins the value down to 10 % (1 sigma) at the nominal noise or better
MAX_RELATIVE_ERROR = 0.10
DELAY_TOLERANCE = 0.01  # s, the same for the delay (whose default is 0)
SAFETY_MARGIN = 0.10  # m kept clear beyond the body on every side of the excitation's track
SCALE_TOLERANCE = 0.01  # the odometry scale error's largest 1-sigma error to be identified
# a residual this many times the nominal noise (or the residuals' own typical size, if larger)
# is an outlier, left out of the comparison: an odometry sample taken while a wheel spins
# (slips) depends on when in the slip it falls, and would make the fit's cost jump
OUTLIER = 5.0

# the parameters a calibration fits, with the scale of their fit variable: log(value / default)
# for the positive ones, value / scale for the delay (which may be 0)
FIT_PARAMETERS: tuple[str, ...] = (
    "drive_delay", "mass", "yaw_inertia", "speed_kp", "speed_ki", "viscous_friction",
    "coulomb_friction",
)
_DELAY_SCALE = 0.05  # s per unit of the delay's fit variable
_UNITS = {"drive_delay": "s", "mass": "kg", "yaw_inertia": "kg m^2", "speed_kp": "V s/rad",
          "speed_ki": "V/rad", "viscous_friction": "N m s/rad", "coulomb_friction": "N m"}

# what a calibration leaves alone, and why
NOT_FITTED: dict[str, str] = {
    "traction_coefficient": "the speed steps are chosen not to slip the wheels of a drive like "
                            "the default (slipping on purpose is not safe), so traction hardly "
                            "shapes the response",
    "rotor_inertia": "acts only through the effective mass and yaw inertia, which are fitted",
    "wheel_inertia": "acts only through the effective mass and yaw inertia, which are fitted",
    "wheel_radius": "the odometry uses the same figure, so an error in it is invisible without "
                    "an external reference (the odometry scale error is fitted instead)",
    "wheel_distance": "as wheel_radius: shared by the drive and the odometry",
    "gear_ratio": "as wheel_radius: shared by the drive and the odometry",
    "resistance": "a motor data sheet figure whose effect the controller gains and friction "
                  "take over (confounded); kept",
    "torque_constant": "as resistance",
    "back_emf_constant": "as resistance",
    "inductance": "its 1.5 ms time constant is far below the 100 ms odometry period",
    "battery_voltage": "matters only when the motors saturate",
    "body_radius": "not a drive figure (it sets the default yaw inertia, fitted as yaw_inertia)",
}


class CalibrationError(RuntimeError):
    """A calibration that cannot go on (bad set-up, a robot that does not answer)."""


class CalibrationAborted(CalibrationError):
    """The excitation was stopped for safety or because the robot stopped answering."""


# ------------------------------------------------------------------------------- excitation


@dataclass(frozen=True)
class Excitation:
    """The commands of a calibration, body frame, one per ``period``.

    Steps along x, along y and in rotation, at each amplitude: ``step_time`` at
    +amplitude, ``rest_time`` at rest, the same at -amplitude (back to the
    start). Then ``heldout_segments`` segments of ``segment_time`` of mixed
    commands (seeded; at most 80 % of the largest speed and 60 % of the largest
    turn rate), the second half retracing the first: the held-out part.
    """

    speeds: tuple[float, ...] = (0.1, 0.2, 0.3)  # m/s
    turn_rates: tuple[float, ...] = (0.6, 1.2, 1.8)  # rad/s
    step_time: float = 1.0  # s
    rest_time: float = 0.5  # s
    lead_time: float = 0.5  # s at rest before the first step (the robot settles)
    heldout_segments: int = 10
    segment_time: float = 1.0  # s
    seed: int = 14
    period: float = COMMAND_PERIOD

    def __post_init__(self) -> None:
        numbers = (*self.speeds, *self.turn_rates, self.step_time, self.rest_time,
                   self.segment_time, self.period)
        if not all(math.isfinite(v) and v > 0 for v in numbers) or self.lead_time < 0:
            raise ValueError("Excitation figures must be finite and > 0")
        if not self.speeds or not self.turn_rates or self.heldout_segments % 2:
            raise ValueError("Excitation needs speeds, turn rates and an even number of "
                             "held-out segments")

    @classmethod
    def scaled(cls, max_speed: float, max_turn_rate: float, **kw: Any) -> Excitation:
        """Amplitudes at 1/3, 2/3 and 3/3 of ``max_speed`` (m/s) and ``max_turn_rate`` (rad/s)."""
        return cls(speeds=tuple(max_speed * k / 3 for k in (1, 2, 3)),
                   turn_rates=tuple(max_turn_rate * k / 3 for k in (1, 2, 3)), **kw)

    def _periods(self, seconds: float) -> int:
        return max(1, int(round(seconds / self.period)))

    def commands(self) -> tuple[np.ndarray, np.ndarray, list[str]]:
        """(K, 3) commands, (K,) bool held-out mask, and a label per command.

        Returns:
            (K, 3) float commands vx, vy (m/s), omega (rad/s), body frame, one per
            ``period``; (K,) bool, True for the held-out part; K labels (str).
        """
        rows: list[tuple[float, float, float]] = []
        labels: list[str] = []

        def hold(command: tuple[float, float, float], seconds: float, label: str) -> None:
            n = self._periods(seconds)
            rows.extend([command] * n)
            labels.extend([label] * n)

        hold((0.0, 0.0, 0.0), self.lead_time, "rest")
        for axis, amplitudes, unit in ((0, self.speeds, "m/s"), (1, self.speeds, "m/s"),
                                       (2, self.turn_rates, "rad/s")):
            name = "xy"[axis] if axis < 2 else "rotation"
            for a in amplitudes:
                for sign in (1.0, -1.0):
                    command = [0.0, 0.0, 0.0]
                    command[axis] = sign * a
                    hold(tuple(command), self.step_time, f"{name} {sign * a:+.2f} {unit}")
                    hold((0.0, 0.0, 0.0), self.rest_time, "rest")
        fit_count = len(rows)
        rng = np.random.default_rng(self.seed)
        half = self.heldout_segments // 2
        v, w = 0.8 * max(self.speeds), 0.6 * max(self.turn_rates)
        segments = np.column_stack([rng.uniform(-v, v, (half, 2)), rng.uniform(-w, w, half)])
        for command in [*segments, *(-segments[::-1])]:
            hold(tuple(float(c) for c in command), self.segment_time, "held-out")
        hold((0.0, 0.0, 0.0), 1.0, "held-out")  # the robot comes to rest
        heldout = np.zeros(len(rows), bool)
        heldout[fit_count:] = True
        return np.array(rows, float), heldout, labels

    @property
    def duration(self) -> float:
        """s of robot time the excitation takes."""
        return len(self.commands()[0]) * self.period

    def nominal_track(self) -> np.ndarray:
        """(K + 1, 3) poses of a robot that followed the commands exactly, in its start frame.

        Returns:
            (K + 1, 3) poses x, y (m), phi (rad), start frame, from the start (zeros)
            to the end of each command.
        """
        commands = self.commands()[0]
        pose = np.zeros(3)
        out = [pose.copy()]
        for vx, vy, w in commands:
            steps = 10
            for _ in range(steps):  # body-frame twist held for one period
                h = self.period / steps
                c, s = math.cos(pose[2] + 0.5 * w * h), math.sin(pose[2] + 0.5 * w * h)
                pose = pose + h * np.array([c * vx - s * vy, s * vx + c * vy, w])
            out.append(pose.copy())
        return np.array(out)

    def required_area(self, body_radius: float) -> tuple[float, float]:
        """(along x, along y) m of the clear rectangle, centred on the robot's start and
        aligned with its heading, that the excitation needs: its nominal track, the
        distance travelled during a delay and a lag of 0.25 s at the largest speed, the
        body and a margin of SAFETY_MARGIN on every side.

        Args:
            body_radius: the robot's body radius, m.

        Returns:
            ``(along x, along y)``, m.
        """
        track = self.nominal_track()[:, :2]
        reach = np.abs(track).max(axis=0) + 0.25 * max(self.speeds)
        return tuple(float(v) for v in 2.0 * (reach + body_radius + SAFETY_MARGIN))


def parse_area(text: str) -> tuple[float, float]:
    """A free area "L" (a square, m) or "LxW" (along the robot's heading x across it)."""
    parts = text.lower().replace(" ", "").split("x")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise ValueError(f"free area {text!r}: expected metres, e.g. 1.5 or 2x1.5") from None
    if len(values) == 1:
        values = values * 2
    if len(values) != 2 or not all(math.isfinite(v) and v > 0 for v in values):
        raise ValueError(f"free area {text!r}: expected one or two lengths > 0, e.g. 2x1.5")
    return values[0], values[1]


def check_area(excitation: Excitation, area: tuple[float, float], body_radius: float) -> None:
    """ValueError when ``area`` is smaller than the excitation needs, saying how much it needs."""
    need = excitation.required_area(body_radius)
    if area[0] < need[0] - 1e-9 or area[1] < need[1] - 1e-9:
        raise ValueError(
            f"free area {area[0]:g} x {area[1]:g} m is too small for the excitation: it needs "
            f"{need[0]:.2f} x {need[1]:.2f} m (its track, a {body_radius:g} m body and "
            f"{SAFETY_MARGIN:g} m of margin each side); clear more space or lower --max-speed")


# -------------------------------------------------------------------------------- recording


@dataclass
class Recording:
    """What a calibration measured: the commands as sent and the robot's replies.

    Times are seconds from the first command: simulated time against a lockstep
    emulator, the client's clock (each request's midpoint) against a real robot.
    ``odometry`` rows are x, y, phi (odometry frame), vx, vy, omega (body frame)
    and seq, one per new seq; ``heldout`` marks the samples of the held-out part.
    ``bumper``, ``ir_min`` (the nearest IR distance, m) and ``current`` (A, from the
    power management; NaN where not given) are read once per command.
    """

    url: str
    lockstep: bool
    period: float
    command_times: np.ndarray  # (K,)
    commands: np.ndarray  # (K, 3)
    command_heldout: np.ndarray  # (K,) bool
    sample_times: np.ndarray  # (M,)
    odometry: np.ndarray  # (M, 7)
    heldout: np.ndarray  # (M,) bool
    bumper: np.ndarray  # (K,) bool
    ir_min: np.ndarray  # (K,) m, the nearest IR distance
    current: np.ndarray  # (K,) A drawn (power management), NaN where not given

    def to_json(self) -> dict[str, Any]:
        """The recording as JSON-able data (read back by :meth:`from_json`).

        Returns:
            Field name -> value, the arrays as (nested) lists.
        """
        return {f.name: (v.tolist() if isinstance(v := getattr(self, f.name), np.ndarray) else v)
                for f in dataclasses.fields(self)}

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Recording:
        values: dict[str, Any] = {}
        for f in dataclasses.fields(cls):
            v = data[f.name]
            if f.name in ("heldout", "command_heldout", "bumper"):
                v = np.asarray(v, bool)
            elif isinstance(v, list):
                v = np.asarray(v, float)
            values[f.name] = v
        return cls(**values)

    @property
    def duration(self) -> float:
        return float(self.sample_times[-1]) if len(self.sample_times) else 0.0


def _stop(client: RobotinoClient, lockstep: bool) -> str:
    """Command the robot to stop and hold it until its odometry is at rest (at most 3 s);
    best effort: if the commands do not get through, the drive's watchdog stops it. Says
    what happened."""
    period = COMMAND_PERIOD
    at_rest = 0
    for k in range(int(3.0 / period)):
        try:
            client.set_omnidrive(0.0, 0.0, 0.0)
            if lockstep:
                client.emulator_step(1)
            else:
                time.sleep(period)
            o = client.odometry()
        except RobotinoError:
            if k == 0:
                return ("the stop command did not get through: the robot's drive stops by "
                        f"itself {WATCHDOG:g} s after the last command")
            break
        at_rest = at_rest + 1 if max(abs(o.vx), abs(o.vy)) < 2e-3 and abs(o.omega) < 5e-3 else 0
        if at_rest >= 2:
            return "the robot was commanded to stop and is at rest"
    return "the robot was commanded to stop"


ODOMETRY_POLLS = 4  # odometry reads per command period in real time (new seq numbers kept)


def record(
    client: RobotinoClient,
    excitation: Excitation,
    *,
    lockstep: bool = False,
    stop_distance: float = 0.12,
    on_period: Callable[[int, float], None] | None = None,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
    wait: float = 0.0,
) -> Recording:
    """Drive ``excitation`` on the robot behind ``client`` and record its replies.

    ``wait`` (s): how long to keep asking a robot that does not answer yet (an emulator
    just started in the background), before giving up.

    The robot must start at rest with its bumper free and no IR distance below
    ``stop_distance`` (m). A bumper contact, an IR distance below it or a robot
    that stops answering stops the robot and raises :class:`CalibrationAborted`
    (the robot is never left moving: a last zero command, and the drive's own
    watchdog). ``on_period(k, t)`` is called after each period's replies.

    In real time a command goes out every period (the robot's watchdog wants one
    every 0.2 s) and the odometry is read ODOMETRY_POLLS times per period; a
    reply with a new ``seq`` is stamped halfway between the read that first saw it
    and the read before (the reply carries no time stamp of its own). Against a
    lockstep emulator the emulator is stepped once per command and read after it.

    Args:
        client: the REST client of the robot (or emulator).
        excitation: the commands to drive.
        lockstep: the robot is an emulator started with ``--lockstep`` (stepped, not paced).
        stop_distance: the IR distance below which the excitation stops, m.
        on_period: called as ``on_period(k, t)`` after command ``k``'s replies, ``t`` in s
            since the first command; or None.
        clock: the clock of the pacing and the time stamps, s.
        sleep: waits the given seconds (real time only).

    Returns:
        The :class:`Recording`.

    Raises:
        CalibrationError: if the robot does not answer, starts with its bumper pressed or
            an IR distance below ``stop_distance``, or is not a lockstep emulator when
            ``lockstep`` is asked for.
        CalibrationAborted: when the excitation was stopped (bumper, IR distance, a robot
            that stops answering, odometry that does not update); nothing is recorded.
    """
    commands, heldout, labels = excitation.commands()
    period = excitation.period
    deadline = clock() + wait
    while True:
        try:
            odometry = client.odometry()
            bumper = client.bumper()
            distances = client.distances()
            break
        except RobotUnreachable as exc:  # not up yet: ask again until the deadline
            if clock() >= deadline:
                raise CalibrationError(f"{client.base_url} does not answer as a Robotino: "
                                       f"{exc}") from exc
            sleep(0.2)
        except RobotinoError as exc:
            raise CalibrationError(f"{client.base_url} does not answer as a Robotino: "
                                   f"{exc}") from exc
    if bumper:
        raise CalibrationError("the bumper is pressed before the start: clear the robot")
    if float(np.min(distances)) < stop_distance:
        k = int(np.argmin(distances))
        raise CalibrationError(
            f"IR sensor {k + 1} reads {distances[k]:.3f} m before the start, below the stop "
            f"distance {stop_distance:g} m: clear the free area around the robot")
    if lockstep:
        try:
            client.emulator_step(1)
            odometry = client.odometry()
        except RequestRejected as exc:
            raise CalibrationError(f"{client.base_url} is not a lockstep emulator (--lockstep): "
                                   f"{exc}") from exc
        except RobotinoError as exc:
            raise CalibrationError(f"{client.base_url} does not answer: {exc}") from exc
    samples: list[tuple[float, list[float]]] = []
    checks: dict[str, list[Any]] = {"t_cmd": [], "bumper": [], "ir": [], "current": []}
    last_seq = odometry.seq
    t0 = clock()
    previous_read = 0.0  # s since t0 of the last odometry read

    def read_odometry(t_lockstep: float | None) -> None:
        nonlocal last_seq, previous_read
        before = clock()
        o = client.odometry()
        now = 0.5 * (before + clock()) - t0
        if o.seq != last_seq:
            t = t_lockstep if t_lockstep is not None else 0.5 * (previous_read + now)
            samples.append((t, [o.x, o.y, o.phi, o.vx, o.vy, o.omega, o.seq]))
            last_seq = o.seq
        previous_read = now

    stopped = False
    try:
        for k, command in enumerate(commands):
            start = t0 + k * period
            if not lockstep and start > clock():
                sleep(start - clock())
            before = clock()
            client.set_omnidrive(*command)
            checks["t_cmd"].append(k * period if lockstep else 0.5 * (before + clock()) - t0)
            if lockstep:
                client.emulator_step(1)
                read_odometry((k + 1) * period)
            else:
                for j in range(ODOMETRY_POLLS):
                    due = start + j * period / ODOMETRY_POLLS
                    if due > clock():
                        sleep(due - clock())
                    read_odometry(None)
                    if j == 0:
                        bumper, distances = client.bumper(), client.distances()
            if lockstep:
                bumper, distances = client.bumper(), client.distances()
            try:
                current = float(client.power().get("current", math.nan))
            except (RobotinoError, TypeError, ValueError):
                current = math.nan
            nearest = float(np.min(distances))
            checks["bumper"].append(bumper)
            checks["ir"].append(nearest)
            checks["current"].append(current if math.isfinite(current) else math.nan)
            t = (k + 1) * period if lockstep else clock() - t0
            if bumper or nearest < stop_distance:
                what = ("the bumper touched something" if bumper else
                        f"an IR distance of {nearest:.3f} m, below the stop distance "
                        f"{stop_distance:g} m")
                stopped = True
                raise CalibrationAborted(f"stopped at {t:.1f} s ({labels[k]}): {what}; "
                                         f"{_stop(client, lockstep)}; nothing was written")
            if not lockstep and k == int(round(1.0 / period)) and not samples:
                stopped = True
                raise CalibrationAborted(
                    f"the odometry does not update (seq stays at {last_seq}): a lockstep "
                    f"emulator needs --lockstep; {_stop(client, lockstep)}; nothing was written")
            if on_period is not None:
                on_period(k, t)
    except RobotinoError as exc:
        t = (clock() - t0) if not lockstep else len(checks["t_cmd"]) * period
        stopped = True
        raise CalibrationAborted(f"the robot stopped answering after {t:.1f} s: {exc}; "
                                 f"{_stop(client, lockstep)}; nothing was written") from exc
    finally:  # also on KeyboardInterrupt: never leave the robot moving
        if not stopped:
            _stop(client, lockstep)
    command_times = np.array(checks["t_cmd"])
    sample_times = np.array([t for t, _ in samples])
    first_heldout = command_times[int(np.argmax(heldout))] if heldout.any() else np.inf
    return Recording(
        url=client.base_url, lockstep=lockstep, period=period,
        command_times=command_times, commands=commands, command_heldout=heldout,
        sample_times=sample_times, odometry=np.array([row for _, row in samples], float),
        heldout=sample_times > first_heldout,
        bumper=np.array(checks["bumper"], bool), ir_min=np.array(checks["ir"]),
        current=np.array(checks["current"]),
    )


# ------------------------------------------------------------------------------- simulation


def command_grid(recording: Recording, dt: float = SIM_DT) -> tuple[np.ndarray, np.ndarray]:
    """(S,) step start times and (S, 3) commands in effect over each step of ``dt``.

    A command holds from its send time until the next one, or until the drive's
    watchdog stops it 0.2 s after it was sent.
    """
    end = float(max(recording.sample_times[-1], recording.command_times[-1] + dt))
    steps = int(math.ceil(end / dt - 1e-9))
    starts = np.arange(steps) * dt
    latest = np.searchsorted(recording.command_times, starts + 1e-9, side="right") - 1
    grid = np.zeros((steps, 3))
    known = latest >= 0
    age = starts[known] - recording.command_times[latest[known]]
    alive = age < WATCHDOG - 1e-9
    grid[np.flatnonzero(known)[alive]] = recording.commands[latest[known][alive]]
    return starts, grid


def simulate(params: Sequence[RobotinoParams], recording: Recording, dt: float = SIM_DT) -> (
    tuple[np.ndarray, np.ndarray, np.ndarray]
):
    """Replay the recording's commands on robots with ``params`` (one each, one batch).

    Args:
        params: the K parameter sets, one simulated robot each.
        recording: the recording whose commands (and sample times) are replayed.
        dt: the physics step, s (a lockstep recording is replayed on its own period, with
            substeps of about ``dt``).

    Returns:
        (K, M, 3) odometry speeds (body frame, from the wheel encoders, as a
        Robotino's odometry computes them), (K, M, 3) poses in the start frame, both at
        the recording's sample times, and (K, M) bool: a wheel slipped next to the sample
        (its encoder speed then depends on the very moment).
    """
    from .world import World  # pymunk is only needed here

    # a lockstep recording has its commands and samples on the period's grid: one control
    # step per period (with the substeps of dt) replays it exactly, five times faster
    step = recording.period if recording.lockstep else dt
    substeps = max(1, int(round(step / dt)))
    starts, grid = command_grid(recording, step)
    reach = 2.0 * (np.abs(recording.odometry[:, :2]).max(initial=0.0) + 1.0)
    scenario = Scenario(name="calibration", arena=Arena(reach + 1.0, reach + 1.0),
                        robots=(RobotSpec("robot_1", (0.0, 0.0, 0.0)),),
                        timing=Timing(control_dt=step, substeps=substeps))
    world = World([scenario] * len(params), params=list(params))
    k = len(params)
    wheels = np.zeros((len(starts) + 1, k, 3))
    poses = np.zeros((len(starts) + 1, k, 3))
    slipped = np.zeros((len(starts) + 1, k), bool)
    commands = np.zeros((k, 3))
    for i, command in enumerate(grid):
        commands[:] = command
        world.step(commands)
        wheels[i + 1] = world.drive_state.wheel_speed
        poses[i + 1] = world.poses
        slipped[i + 1] = world.drive_state.slipping.any(axis=1)
    # the encoders' body speeds, as the odometry computes them: S_l^-1 r omega
    rim = wheels * world.drive.radius[None, :, :]
    speeds = np.einsum("nij,snj->sni", world.drive.s_l_inv, rim)
    dt = step
    times = np.concatenate([[0.0], starts + dt])
    poses[..., 2] = np.unwrap(poses[..., 2], axis=0)
    t = recording.sample_times
    out_v = np.stack([np.stack([np.interp(t, times, speeds[:, j, c]) for c in range(3)], -1)
                      for j in range(k)])
    out_p = np.stack([np.stack([np.interp(t, times, poses[:, j, c]) for c in range(3)], -1)
                      for j in range(k)])
    after = np.clip(np.searchsorted(times, t - 1e-9), 0, len(times) - 1)
    out_s = (slipped[after] | slipped[np.maximum(after - 1, 0)]).T
    return out_v, out_p, out_s


# -------------------------------------------------------------------------------------- fit


@dataclass
class CalibrationResult:
    """A fit: the parameters, their uncertainty, what was not identified, and the residuals."""

    preset: str
    base: dict[str, Any]  # the overrides the fit started from (not fitted ones stay so)
    values: dict[str, float]  # identified parameters: fitted value
    std: dict[str, float]  # their 1-sigma uncertainty
    defaults: dict[str, float]  # every candidate's default (the start of the fit)
    not_identified: dict[str, str]  # candidate -> why it kept its default
    coarse: dict[str, str]  # candidate -> why it is fitted only roughly (its default fits worse)
    odometry_scale_error: float
    odometry_scale_std: float
    residual_rms: dict[str, list[float]]  # "fit", "held-out", "held-out default": vx, vy, omega
    track_error: dict[str, float]  # held-out, m: "fitted", "default" (largest gap over it)
    residual_spread: float  # weighted residuals' std: 1 = the nominal odometry noise
    warnings: list[str]  # what makes the result doubtful
    iterations: int
    samples: int
    recording: Recording = field(repr=False)
    heldout_prediction: dict[str, np.ndarray] = field(repr=False, default_factory=dict)

    @property
    def overrides(self) -> dict[str, float]:
        """The robot ``params`` to use: the base overrides and the fitted values."""
        return {**self.base, **self.values}

    def summary(self) -> str:
        """A few lines for people: the fitted values, what was not identified, the residuals.

        Returns:
            The text, lines joined by newlines (no trailing newline).
        """
        lines = [f"{'parameter':18s} {'fitted':>11s} {'+- 1 sigma':>11s} {'default':>11s}"]
        for name, value in self.values.items():
            lines.append(f"{name:18s} {value:11.4g} {self.std[name]:11.2g} "
                         f"{self.defaults[name]:11.4g}  {_UNITS.get(name, '')}")
        if "odometry_scale_error" not in self.not_identified:
            lines.append(f"{'odometry scale':18s} {self.odometry_scale_error:+11.2%} "
                         f"{self.odometry_scale_std:11.2%} {0.0:+11.2%}  (odometry speed / "
                         "drive speed - 1; not a drive parameter)")
        for name, why in self.coarse.items():
            lines.append(f"fitted roughly: {name}: {why}")
        for name, why in self.not_identified.items():
            lines.append(f"not identified: {name} (default {self.defaults[name]:.4g} kept): {why}")
        rms = self.residual_rms
        lines.append("residual rms vx, vy, omega: fit " + _triple(rms["fit"]) + "; held-out "
                     + _triple(rms["held-out"]) + " (default parameters "
                     + _triple(rms["held-out default"]) + ")")
        lines.append(f"held-out track error over {self.heldout_duration:.0f} s: fitted "
                     f"{100 * self.track_error['fitted']:.1f} cm, default parameters "
                     f"{100 * self.track_error['default']:.1f} cm")
        lines += [f"warning: {w}" for w in self.warnings]
        return "\n".join(lines)

    @property
    def heldout_duration(self) -> float:
        t = self.recording.sample_times[self.recording.heldout]
        return float(t[-1] - t[0]) if len(t) else 0.0


def _triple(values: Sequence[float]) -> str:
    return f"{values[0]:.4f} m/s, {values[1]:.4f} m/s, {values[2]:.4f} rad/s"


class _Model:
    """The fit's view of the drive: fit variables <-> RobotinoParams, residuals by batch."""

    def __init__(self, recording: Recording, preset: str, base: Mapping[str, Any],
                 mask: np.ndarray) -> None:
        self.recording = recording
        self.preset = preset
        self.base = dict(base)
        self.default_params = make_params(preset, self.base)
        self.defaults = {name: float(self._default(name)) for name in FIT_PARAMETERS}
        self.mask = mask  # samples the residuals cover
        self.measured = recording.odometry[:, 3:6]
        self.noise = nominal_noise(recording)
        self.fit_scale = True  # fit the odometry scale error (else it is 0)
        self.simulations = 0

    def _default(self, name: str) -> float:
        if name == "yaw_inertia":
            return self.default_params.yaw_inertia_value
        return getattr(self.default_params, name)

    def params(self, free: Sequence[str], theta: np.ndarray, fixed: Mapping[str, float]) -> (
        RobotinoParams
    ):
        values = dict(fixed)
        for name, x in zip(free, theta, strict=True):
            if name == "drive_delay":
                values[name] = float(np.clip(x * _DELAY_SCALE, 0.0, MAX_DRIVE_DELAY))
            else:
                values[name] = float(self.defaults[name] * math.exp(float(np.clip(x, -5, 5))))
        return make_params(self.preset, {**self.base, **values})

    def theta(self, free: Sequence[str], values: Mapping[str, float]) -> np.ndarray:
        out = []
        for name in free:
            if name == "drive_delay":
                out.append(values[name] / _DELAY_SCALE)
            else:
                out.append(math.log(values[name] / self.defaults[name]))
        return np.array(out, float)

    def speeds(self, params: Sequence[RobotinoParams]) -> tuple[np.ndarray, np.ndarray]:
        """(K, M, 3) odometry speeds and (K, m*3) bool: a wheel slipped at the sample."""
        self.simulations += 1
        speeds, _, slipped = simulate(params, self.recording)
        return speeds, np.repeat(slipped[:, self.mask], 3, axis=1)

    def residuals(self, predicted: np.ndarray, scale: float) -> np.ndarray:
        """Weighted residuals (K, m*3) of predictions (K, M, 3) with the odometry scale, in
        nominal noise std."""
        p = predicted[:, self.mask].copy()
        p[..., :2] *= 1.0 + scale
        return ((self.measured[self.mask] - p) / self.noise).reshape(len(predicted), -1)

    def best_scale(self, predicted: np.ndarray, keep: np.ndarray | None = None) -> float:
        """The odometry scale error that fits ``predicted`` (M, 3) best (linear least squares)
        over the residuals ``keep`` (m*3,) marks (default: all)."""
        if not self.fit_scale:
            return 0.0
        p = predicted[self.mask] / self.noise
        m = self.measured[self.mask] / self.noise
        weight = np.ones(p.shape) if keep is None else keep.reshape(p.shape).astype(float)
        weight[:, 2] = 0.0
        denom = float(np.sum(weight * p * p))
        return float(np.sum(weight * p * m) / denom - 1.0) if denom > 0 else 0.0


def _inliers(r: np.ndarray, *slipped: np.ndarray) -> np.ndarray:
    """(m*3,) bool: residuals ``r`` that are no outlier (see OUTLIER) and at no sample where
    a wheel slipped in one of ``slipped`` (m*3,) (the simulations compared)."""
    limit = OUTLIER * max(1.0, 1.4826 * float(np.median(np.abs(r))))
    keep = np.abs(r) <= limit
    for s in slipped:
        keep &= ~s
    return keep


def nominal_noise(recording: Recording) -> np.ndarray:
    """(3,) std of the odometry speeds (vx, vy, omega) a fit of ``recording`` expects."""
    largest = np.abs(recording.commands).max(axis=0)
    linear = float(largest[:2].max())
    return np.maximum(RELATIVE_NOISE * np.array([linear, linear, largest[2]]), NOISE_FLOOR)


def _solve(h: np.ndarray, g: np.ndarray, damping: float) -> np.ndarray:
    """The Levenberg-Marquardt step of (H + damping diag(H)) x = -g."""
    d = np.diag(h).copy()
    d[d <= 0] = 1e-12
    return -np.linalg.solve(h + damping * np.diag(d), g)


def _jacobian(model: _Model, free: Sequence[str], theta: np.ndarray,
              fixed: Mapping[str, float], speeds: np.ndarray, slipped: np.ndarray,
              scale: float, r: np.ndarray, central: bool = False) -> (
        tuple[np.ndarray, np.ndarray]):
    """d(weighted prediction)/d(theta, scale) at theta, one batch of probes, and the
    residuals it covers (no outlier at theta, no slip at theta nor at a probe; the
    others' rows are 0).

    Forward differences of 2 % (10 ms for the delay) find the way; central ones of 5 %
    (20 ms) give the uncertainty, which then reflects how the response changes over a
    range rather than one substep's worth of it.
    """
    steps = np.where(np.array(free) == "drive_delay", 0.4 if central else 0.2,
                     0.05 if central else 0.02)
    jac = np.zeros((r.size, len(free) + 1))
    probe_slips: list[np.ndarray] = []
    if free:
        eye = np.eye(len(free))
        probes = [model.params(free, theta + eye[i] * steps[i], fixed) for i in range(len(free))]
        if central:
            probes += [model.params(free, theta - eye[i] * steps[i], fixed)
                       for i in range(len(free))]
        predicted, slips = model.speeds(probes)
        shifted = model.residuals(predicted, scale)
        probe_slips = list(slips)
        for i in range(len(free)):
            if central:
                jac[:, i] = -(shifted[i] - shifted[len(free) + i]) / (2 * steps[i])
            else:
                jac[:, i] = -(shifted[i] - r) / steps[i]
    if model.fit_scale:
        p = speeds[model.mask].copy()
        p[:, 2] = 0.0  # the odometry scale acts on the linear speeds only
        jac[:, -1] = (p / model.noise).reshape(-1)
    keep = _inliers(r, slipped, *probe_slips)
    jac[~keep] = 0.0
    return jac, keep


def _lm(model: _Model, free: list[str], theta: np.ndarray, fixed: Mapping[str, float],
        max_iterations: int = 30) -> tuple[np.ndarray, float, np.ndarray, np.ndarray, int]:
    """Levenberg-Marquardt on ``theta`` (and the odometry scale, solved exactly at each
    point: it is linear): returns theta, the scale, the Jacobian at the optimum (the
    scale's column last), the weighted residuals (0 where left out) and the iterations.
    Each iteration simulates two batches: the Jacobian's probes, and four damping
    factors at once; the candidates are compared on the residuals that are no outlier
    and where no candidate's wheels slip."""
    predicted, slips = model.speeds([model.params(free, theta, fixed)])
    speeds, slipped = predicted[0], slips[0]
    scale = model.best_scale(speeds)
    r = model.residuals(speeds[None], scale)[0]
    damping = 1e-3
    iterations = 0
    for iterations in range(1, max_iterations + 1):  # noqa: B007 - the count is returned
        jac, keep = _jacobian(model, free, theta, fixed, speeds, slipped, scale, r)
        h, g = jac.T @ jac, -jac.T @ np.where(keep, r, 0.0)
        trials = [damping * f for f in (0.1, 1.0, 10.0, 100.0)]
        deltas = [_solve(h, g, lam) for lam in trials]
        candidates = [theta + d[:-1] for d in deltas]
        tried, tried_slips = model.speeds([model.params(free, c, fixed) for c in candidates])
        scales = [model.best_scale(t, keep) for t in tried]
        rs = [model.residuals(t[None], sc)[0] for t, sc in zip(tried, scales, strict=True)]
        common = _inliers(r, slipped, *tried_slips)
        cost = float(np.sum(r[common] ** 2))
        costs = [float(np.sum(rr[common] ** 2)) for rr in rs]
        best = int(np.argmin(costs))
        if costs[best] < cost:
            improvement = (cost - costs[best]) / max(cost, 1e-300)
            theta, speeds, slipped = candidates[best], tried[best], tried_slips[best]
            scale, r = scales[best], rs[best]
            damping = max(trials[best] * 0.3, 1e-7)
            if improvement < 1e-6 or float(np.max(np.abs(deltas[best][:-1]), initial=0.0)) < 1e-5:
                break
        else:
            damping *= 100.0
            if damping > 1e8:
                break
    jac, keep = _jacobian(model, free, theta, fixed, speeds, slipped, scale, r, central=True)
    return theta, scale, jac, np.where(keep, r, 0.0), iterations


def _uncertainty(jac: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Covariance of the fit variables from the residuals, that at the nominal noise, and
    the residuals' spread (1 = the nominal odometry noise). Rows of ``jac`` that are all
    0 (outliers) do not count.

    The first is the sandwich (heteroscedasticity-consistent) estimate: odometry noise
    grows with speed, and the fast parts that carry most of the information are the
    noisiest, so the plain s^2 (J^T J)^-1 would understate it. A direction the response
    does not depend on gets a huge variance (a ridge, not a pseudo-inverse that would
    call it certain).
    """
    used = int(np.count_nonzero(np.any(jac != 0.0, axis=1)))
    dof = max(used - jac.shape[1], 1)
    spread = float(r @ r) / dof
    info = jac.T @ jac
    ridge = 1e-9 * max(float(np.max(np.diag(info), initial=0.0)), 1.0)
    nominal = np.linalg.inv(info + ridge * np.eye(len(info)))
    meat = (jac * (r**2)[:, None]).T @ jac * (used / dof)
    return nominal @ meat @ nominal, nominal, math.sqrt(spread)


def _to_value_std(name: str, x: float, var: float, default: float) -> tuple[float, float]:
    """A fitted parameter and its std from its fit coordinate ``x``, within the bounds that
    :meth:`_Model.params` simulates with (a delay in [0, MAX_DRIVE_DELAY], a log-scale
    parameter within e^+-5 of its default), so that the value reported is the one fitted."""
    sd = math.sqrt(max(var, 0.0))
    if name == "drive_delay":
        return float(np.clip(x * _DELAY_SCALE, 0.0, MAX_DRIVE_DELAY)), sd * _DELAY_SCALE
    value = default * math.exp(float(np.clip(x, -5, 5)))
    return value, value * sd  # log scale: relative error = sd


def _common_cost(model: _Model, r: np.ndarray, slipped: np.ndarray,
                 predictions: np.ndarray, slips: np.ndarray, scale: float) -> np.ndarray:
    """Costs (K,) of predictions (K, M, 3) on the residuals where ``r`` has no outlier and
    no prediction slips."""
    keep = _inliers(r, slipped, *slips)
    rs = model.residuals(predictions, scale)
    return np.sum(rs[:, keep] ** 2, axis=1)


def _delay_profile(model: _Model, free: Sequence[str], theta: np.ndarray,
                   fixed: Mapping[str, float], scale: float, spread: float) -> (
        tuple[float, float]):
    """(lowest, highest) delay (s) on a 10 ms grid whose cost, the rest as fitted, is within
    one nominal noise std (or the residuals' spread) of the best: the delay's 1-sigma range."""
    i = list(free).index("drive_delay")
    delays = np.arange(0.0, MAX_DRIVE_DELAY / 4 + 1e-9, 0.01)
    grid = []
    for d in delays:
        t = theta.copy()
        t[i] = d / _DELAY_SCALE
        grid.append(model.params(free, t, fixed))
    predicted, slips = model.speeds(grid)
    best = int(np.argmin(np.abs(delays - theta[i] * _DELAY_SCALE)))
    base = model.residuals(predicted[best:best + 1], scale)[0]
    costs = _common_cost(model, base, slips[best], predicted, slips, scale)
    within = delays[costs <= costs.min() + max(spread**2, 1.0)]
    return float(within.min()), float(within.max())


def _default_rejected(model: _Model, free: Sequence[str], theta: np.ndarray,
                      fixed: Mapping[str, float], name: str, scale: float, r: np.ndarray,
                      spread: float) -> float:
    """How many noise std the default of ``name`` fits worse than its fitted value (the rest
    as fitted), if more than 5; else 0."""
    i = list(free).index(name)
    rest = [n for n in free if n != name]
    kept = np.delete(theta, i)
    default = dict(fixed)
    if name != "yaw_inertia":
        default[name] = model.defaults[name]
    predicted, slips = model.speeds([model.params(free, theta, fixed),
                                     model.params(rest, kept, default)])
    costs = _common_cost(model, r, slips[0], predicted, slips, scale)
    excess = math.sqrt(max(costs[1] - costs[0], 0.0) / max(spread**2, 1.0))
    return excess if excess > 5.0 else 0.0


def fit(
    recording: Recording,
    preset: str = "robotino2",
    base: Mapping[str, Any] | None = None,
    candidates: Sequence[str] = FIT_PARAMETERS,
    max_relative_error: float = MAX_RELATIVE_ERROR,
) -> CalibrationResult:
    """Fit the drive's parameters to a recording (see the module docstring).

    ``preset`` and ``base`` (RobotinoParams overrides) give the defaults the fit
    starts from and keeps for what it cannot identify.

    Args:
        recording: what :func:`record` measured (its held-out part is not fitted).
        preset: the robot preset of the defaults.
        base: RobotinoParams overrides of the preset (those of the candidates are ignored),
            or None.
        candidates: the parameters to fit, a subset of :data:`FIT_PARAMETERS`.
        max_relative_error: the largest 1-sigma relative uncertainty (at the nominal
            odometry noise) of a parameter that counts as identified.

    Returns:
        The :class:`CalibrationResult`.

    Raises:
        ValueError: for a candidate not in :data:`FIT_PARAMETERS`.
        CalibrationError: for too few samples to fit, or a robot that did not move.
    """
    unknown = sorted(set(candidates) - set(FIT_PARAMETERS))
    if unknown:
        raise ValueError(f"cannot fit {unknown}; a calibration fits {list(FIT_PARAMETERS)}")
    base = {k: v for k, v in dict(base or {}).items() if k not in candidates}
    fit_mask = ~recording.heldout
    model = _Model(recording, preset, base, fit_mask)
    if fit_mask.sum() < 20:
        raise CalibrationError("too few samples outside the held-out part to fit")
    moving = np.abs(recording.odometry[fit_mask, 3:6]).max(axis=0)
    if moving.max() < 1e-3:
        raise CalibrationError("the robot did not move during the excitation (odometry speeds "
                               "stayed at zero): is its drive powered?")
    free = list(candidates)
    fixed: dict[str, float] = {}
    # the start: the delay on a grid, with the controller as given and as identified
    # (PARAMETERS.md), everything else at the defaults: a local fit from a delay of 0 could
    # lock onto a wrong phase, and one from a soft loop could miss a stiff one
    values = {name: model.defaults[name] for name in free}
    starts = [{}]
    gains = [k for k in ("speed_kp", "speed_ki") if k in free]
    if gains:
        starts.append({k: IDENTIFIED_CONTROLLER[k] for k in gains})
    delays = np.arange(0.0, 0.42, 0.02) if "drive_delay" in free else [values.get(
        "drive_delay", model.defaults["drive_delay"])]
    grid = [(start, float(d)) for start in starts for d in delays]
    trial = [make_params(preset, {**base, **start, "drive_delay": d}) for start, d in grid]
    predicted, slips = model.speeds(trial)
    rs = [model.residuals(predicted[j:j + 1], model.best_scale(predicted[j]))[0]
          for j in range(len(grid))]
    # compared where no start slips; outliers count as the outlier limit
    limit = OUTLIER * max(1.0, min(1.4826 * float(np.median(np.abs(r))) for r in rs))
    common = ~np.any(slips, axis=0)
    costs = [float(np.sum(np.minimum(r[common] ** 2, limit**2))) for r in rs]
    start, delay = grid[int(np.argmin(costs))]
    values.update(start)
    if "drive_delay" in values:
        values["drive_delay"] = delay
    not_identified: dict[str, str] = {}
    coarse: dict[str, str] = {}  # kept at the fitted value although not to 10 %: the default
    coarse_std: dict[str, float] = {}  # fits far worse
    iterations = 0
    while True:
        theta = model.theta(free, values)
        theta, scale, jac, r, its = _lm(model, free, theta, fixed,
                                        max_iterations=30 if iterations == 0 else 15)
        iterations += its
        cov, nominal, spread = _uncertainty(jac, r)
        values, std, rel_floor = {}, {}, {}
        delay_range = None
        for i, name in enumerate(free):
            value, sd = _to_value_std(name, float(theta[i]), cov[i, i], model.defaults[name])
            # identifiable at the nominal noise, or at the residuals' if they are larger
            _, sd_floor = _to_value_std(name, float(theta[i]), max(cov[i, i], nominal[i, i]),
                                        model.defaults[name])
            values[name], std[name] = value, sd
            if name == "drive_delay":
                # and on a profile: a drive faster than the odometry period makes the response
                # step with the delay, which a derivative does not see
                delay_range = _delay_profile(model, free, theta, fixed, scale, spread)
                sd_floor = max(min(sd_floor, 0.05), 0.5 * (delay_range[1] - delay_range[0]))
                rel_floor[name] = sd_floor / DELAY_TOLERANCE * max_relative_error
            else:
                rel_floor[name] = sd_floor / abs(value) if value else math.inf
        if model.fit_scale:  # on the same footing: its tolerance is SCALE_TOLERANCE
            sd_floor = math.sqrt(max(cov[-1, -1], nominal[-1, -1]))
            rel_floor["odometry_scale_error"] = sd_floor / SCALE_TOLERANCE * max_relative_error
        worst = max(rel_floor, key=lambda n: rel_floor[n]) if rel_floor else None
        if worst is None or rel_floor[worst] <= max_relative_error:
            break
        i = free.index(worst) if worst in free else len(free)
        why = _why(worst, i, free, jac, nominal, rel_floor[worst], max_relative_error,
                   delay_range)
        if worst == "odometry_scale_error":
            not_identified[worst] = why
            model.fit_scale = False
            continue
        # a delay known only to an odometry period is still far better than a default of 0
        # (the other parameters rarely are: they can trade off, and then keep their defaults)
        rejects = (_default_rejected(model, free, theta, fixed, worst, scale, r, spread)
                   if worst == "drive_delay" else 0.0)
        free.remove(worst)
        if rejects:
            coarse[worst] = (f"{why}; its default {model.defaults[worst]:.4g} fits far worse "
                             f"(by {rejects:.0f} noise std), so the fitted value is kept")
            if worst == "drive_delay":
                coarse_std[worst] = rel_floor[worst] / max_relative_error * DELAY_TOLERANCE
            else:
                coarse_std[worst] = rel_floor[worst] * abs(values[worst])
            fixed[worst] = values.pop(worst)
        else:
            not_identified[worst] = why
            values.pop(worst)
            if worst != "yaw_inertia":  # without it: the solid disc of the fitted mass
                fixed[worst] = model.defaults[worst]
        logger.info("%s: %s", worst, coarse.get(worst) or not_identified[worst])
    values.update({n: fixed[n] for n in coarse})
    std.update(coarse_std)
    scale_std = math.sqrt(max(cov[-1, -1], 0.0)) if model.fit_scale else 0.0
    fitted = {name: values[name] for name in FIT_PARAMETERS if name in values}
    # residuals, and the held-out part with the fitted and with the default parameters
    # (which have no odometry scale error)
    best = make_params(preset, {**base, **fixed, **fitted})
    speeds, poses, _ = simulate([best, model.default_params], recording)
    predicted = speeds.copy()
    predicted[0, :, :2] *= 1.0 + scale
    measured = recording.odometry[:, 3:6]
    held = recording.heldout

    def rms(mask: np.ndarray, which: int) -> list[float]:
        d = measured[mask] - predicted[which][mask]
        return [float(v) for v in np.sqrt(np.mean(d**2, axis=0))] if mask.any() else [0.0] * 3

    track = {"fitted": _track_error(recording, poses[0], scale),
             "default": _track_error(recording, poses[1], 0.0)}
    warnings = []
    noise = model.noise
    held_fit = float(np.linalg.norm(np.array(rms(held, 0)) / noise))
    held_default = float(np.linalg.norm(np.array(rms(held, 1)) / noise))
    if held.any() and held_fit > held_default:
        warnings.append("the fitted parameters predict the held-out part worse than the "
                        "defaults do: the drive behaves unlike the model (or the excitation "
                        "does not show it), so do not use these values as they are")
    if spread > 3.0:
        warnings.append(f"the residuals are {spread:.1f} times the expected odometry noise: "
                        "the model does not explain the response well (wheel slip, an "
                        "acceleration limit or a drive unlike the model); treat the values "
                        "with care")
    return CalibrationResult(
        preset=preset, base=base, values=fitted,
        std={n: std[n] for n in fitted}, defaults={**model.defaults, "odometry_scale_error": 0.0},
        not_identified=not_identified, coarse=coarse, odometry_scale_error=scale,
        odometry_scale_std=scale_std,
        residual_rms={"fit": rms(~held, 0), "held-out": rms(held, 0),
                      "held-out default": rms(held, 1)}, warnings=warnings,
        track_error=track, residual_spread=spread, iterations=iterations,
        samples=int(fit_mask.sum()), recording=recording,
        heldout_prediction={"fitted": predicted[0], "default": predicted[1],
                            "fitted_pose": poses[0], "default_pose": poses[1]},
    )


def _why(name: str, i: int, free: Sequence[str], jac: np.ndarray, cov: np.ndarray,
         rel: float, max_relative_error: float,
         delay_range: tuple[float, float] | None = None) -> str:
    """Why ``name`` is not identified: confounded with other parameters, or too weak."""
    where = f"{rel:.0%} uncertainty at the nominal odometry noise"
    if name == "drive_delay":
        where = f"+-{rel / max_relative_error * DELAY_TOLERANCE:.3f} s at the nominal noise"
        if delay_range is not None and delay_range[1] - delay_range[0] > 2 * DELAY_TOLERANCE:
            return (f"resolved only to {delay_range[0]:.2f}..{delay_range[1]:.2f} s: the drive "
                    "answers within one odometry period, so the samples tell only in which "
                    "period it starts")
    elif name == "odometry_scale_error":
        where = f"+-{rel / max_relative_error * SCALE_TOLERANCE:.1%} at the nominal noise"
    sd = np.sqrt(np.clip(np.diag(cov), 1e-300, None))
    corr = np.clip(cov / np.outer(sd, sd), -1.0, 1.0)
    names = [*free, "the odometry scale"]
    partners = [names[j] for j in range(corr.shape[0]) if j != i and abs(corr[i, j]) > 0.95]
    if partners:
        rho = max(abs(corr[i, names.index(p)]) for p in partners)
        return (f"{where}: the response stays the same when it changes together with "
                f"{', '.join(partners)} (correlation {rho:.2f}), so they cannot all be told "
                "apart; the fitted values of those assume its default")
    effect = float(np.sqrt(np.mean((0.1 * jac[:, i]) ** 2)))
    return (f"{where}: the response hardly depends on it (a 10 % change moves the odometry "
            f"speeds by {effect:.2f} of their noise on average)")


def _relative_track(poses: np.ndarray) -> np.ndarray:
    """(M, 2) positions relative to the first pose, in its frame."""
    d = poses[:, :2] - poses[0, :2]
    c, s = math.cos(poses[0, 2]), math.sin(poses[0, 2])
    return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])


def _track_error(recording: Recording, simulated_poses: np.ndarray, scale: float) -> float:
    """The largest distance (m) between the odometry track over the held-out part and the
    simulated robot's, both from the part's start in its frame."""
    held = recording.heldout
    if held.sum() < 2:
        return 0.0
    first = int(np.flatnonzero(held)[0]) - 1  # the pose at the held-out part's start
    idx = np.concatenate([[max(first, 0)], np.flatnonzero(held)])
    measured = _relative_track(recording.odometry[idx, :3])
    simulated = _relative_track(simulated_poses[idx]) * (1.0 + scale)
    return float(np.max(np.hypot(*(measured - simulated).T)))


# ----------------------------------------------------------------------------------- output


def write_params(result: CalibrationResult, path: str | Path) -> None:
    """The fitted robot ``params`` overrides as YAML, with the uncertainty in comments.

    Args:
        result: the fit.
        path: the YAML file to write (replaced atomically).
    """
    url = result.recording.url
    lines = [
        f"# swarmsearch calibrate: {url}"
        + (" (lockstep emulator)" if result.recording.lockstep else "")
        + f", {time.strftime('%Y-%m-%d %H:%M:%S')}",
        f"# Drive parameters fitted from {result.samples} odometry samples, as overrides of "
        f"preset {result.preset}:",
        "# put them under a robot's params: in a scenario, or give this file to",
        "# swarmsearch emulate --params.",
    ]
    lines += ["#   " + line for line in result.summary().splitlines()]
    for name, value in result.overrides.items():
        if isinstance(value, tuple):
            lines.append(f"{name}: [{', '.join(repr(float(v)) for v in value)}]")
        else:
            lines.append(f"{name}: {float(value)!r}")
    _write_atomic(Path(path), "\n".join(lines) + "\n")


def report_dict(result: CalibrationResult) -> dict[str, Any]:
    """The report as plain data (what :func:`write_report` writes)."""
    rec = result.recording
    return {
        "url": rec.url, "lockstep": rec.lockstep, "preset": result.preset,
        "base": {k: v for k, v in result.base.items()},
        "fitted": {n: {"value": v, "std": result.std[n], "default": result.defaults[n],
                       "unit": _UNITS.get(n, "")} for n, v in result.values.items()},
        "not_identified": {n: {"default": result.defaults[n], "why": why}
                           for n, why in result.not_identified.items()},
        "fitted_roughly": result.coarse,
        "not_fitted": NOT_FITTED,
        "odometry_scale_error": {"value": result.odometry_scale_error,
                                 "std": result.odometry_scale_std,
                                 "identified": "odometry_scale_error" not in result.not_identified},
        "residual_rms": result.residual_rms,
        "residual_spread_over_nominal_noise": result.residual_spread,
        "heldout_track_error_m": result.track_error,
        "warnings": result.warnings,
        "iterations": result.iterations, "samples": result.samples,
        "duration_s": rec.duration,
        "params": {k: (list(v) if isinstance(v, tuple) else v)
                   for k, v in result.overrides.items()},
        "summary": result.summary().splitlines(),
    }


def write_report(result: CalibrationResult, path: str | Path) -> None:
    """The report as JSON (:func:`report_dict`).

    The recording is written beside it (``*.record.json``, for a refit) by
    :func:`write_recording`, which ``swarmsearch calibrate`` calls too.

    Args:
        result: the fit.
        path: the JSON file to write (replaced atomically).
    """
    _write_atomic(Path(path), json.dumps(report_dict(result), indent=2) + "\n")


def write_recording(recording: Recording, path: str | Path) -> None:
    _write_atomic(Path(path), json.dumps(recording.to_json()) + "\n")


def read_recording(path: str | Path) -> Recording:
    """A recording written by :func:`write_recording`; ValueError naming the file if it is
    missing, not JSON, or not a recording (a key missing or of the wrong type)."""
    where = f"--from-record {path}"
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"{where}: no such file") from None
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise ValueError(f"{where}: not a recording of swarmsearch calibrate (not JSON: "
                         f"{str(exc)[:80]})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{where}: not a recording of swarmsearch calibrate (expected a "
                         f"JSON object, got {type(data).__name__})")
    try:
        return Recording.from_json(data)
    except KeyError as exc:
        raise ValueError(f"{where}: not a recording of swarmsearch calibrate (no {exc})"
                         ) from None
    except (TypeError, ValueError, IndexError) as exc:
        raise ValueError(f"{where}: not a recording of swarmsearch calibrate ({exc})"
                         ) from None


def plot_heldout(result: CalibrationResult, path: str | Path) -> None:
    """Measured against simulated (fitted and default parameters) held-out responses.

    Args:
        result: the fit.
        path: the image file to write (a PNG; replaced atomically).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rec = result.recording
    held = rec.heldout
    t = rec.sample_times[held]
    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    names = ("vx (m/s)", "vy (m/s)", "omega (rad/s)")
    for c, ax in enumerate((axes[0, 0], axes[0, 1], axes[1, 0])):
        ax.plot(t, rec.odometry[held, 3 + c], "k.", ms=3, label="measured (odometry)")
        ax.plot(t, result.heldout_prediction["fitted"][held, c], "C0-", label="fitted")
        ax.plot(t, result.heldout_prediction["default"][held, c], "C3--", lw=1,
                label="default parameters")
        ax.set_xlabel("time (s)")
        ax.set_ylabel(names[c])
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    first = int(np.flatnonzero(held)[0]) - 1 if held.any() else 0
    idx = np.concatenate([[max(first, 0)], np.flatnonzero(held)])
    ax = axes[1, 1]
    ax.plot(*_relative_track(rec.odometry[idx, :3]).T, "k.", ms=3, label="measured")
    scale = 1.0 + result.odometry_scale_error
    for key, style in (("fitted", "C0-"), ("default", "C3--")):
        track = _relative_track(result.heldout_prediction[f"{key}_pose"][idx]) * scale
        ax.plot(*track.T, style, label=f"{key}: {100 * result.track_error[key]:.1f} cm off")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, start frame)")
    ax.set_ylabel("y (m)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.suptitle(f"held-out responses of {rec.url}")
    fig.tight_layout()
    tmp = Path(path).with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)
