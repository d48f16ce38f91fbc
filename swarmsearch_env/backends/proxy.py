"""A real Robotino's stand-in in the swarm: commands out, measured pose and sensors in.

:class:`RealRobotProxy` talks to one robot (or one emulated robot) through
:class:`~swarmsearch_env.backends.rest.RobotinoClient`. Two ways to run it:

- real time: :meth:`RealRobotProxy.start` runs a background thread that
  resends the latest command at 10 Hz (the robot stops by itself about 0.2 s
  after the last one) and polls odometry, distance sensors and bumper at the
  same rate; a new :meth:`~RealRobotProxy.command` is sent at once;
- lockstep: no thread; the caller does each round trip with :meth:`push`
  (send the command), :meth:`poll` (read the robot) or :meth:`sync` (both), so
  that an env can run faster than real time against a lockstep emulator.

One lockstep env step: ``command(...)`` and :meth:`push` for every real
robot; advance each emulator process once (``proxy.client.emulator_step(1)``
on one of its robots: a step moves every robot that process serves); then
:meth:`poll` every real robot and use :meth:`reading`.

Frames:

- arena frame: the swarm's common frame (x right, y up, origin at the arena's
  centre); :attr:`RobotReading.pose` is in it;
- odometry frame: the frame of the robot's own odometry, which starts at
  (0, 0, 0) where the robot stood when its odometry was reset; the proxy is
  told that start pose in the arena frame (``initial_pose``, measured in the
  lab, as in the paper) and composes: arena = initial_pose (+) odometry, i.e.
  the odometry x, y rotated by the initial phi plus the initial x, y, and the
  angles added;
- body frame: x forward (IR sensor 1), y to the left; commands and the
  reported velocity are in it.

``pose_source="localisation"`` takes the pose from ``/data/pose`` instead (a
localisation whose map frame is the arena frame; port 8154 of a real robot;
the emulator serves it on the robot's own port, so pass ``pose_url=base_url``
there); the velocity still comes from the odometry.

Replies are stamped on receipt; ``seq`` tells fresh data from a repeat (stale,
counted and not used) or an older one (out of order, counted and ignored;
three lower numbers in a row are taken as a restart of the robot's counter).
A malformed reply is counted and ignored: the last good reading stands.

A measured pose (arena frame) that the robot cannot have is rejected, counted
(``impossible_poses``) and not used, and the last good pose stands: a pose that
is not finite; one outside ``arena_bounds`` by more than ``ARENA_TOLERANCE``
(0.2 m: a centre is at least a body radius inside the walls, so that is more
than 0.38 m of error); and one farther from the last good pose than
``max_speed`` x the time since it + ``JUMP_MARGIN`` (0.1 m: localisation noise,
placement at the start). That time is the poll rounds since the last good pose
x ``control_dt``, or the wall time if longer; in a run that goes well it is one
period. The first pose is measured against ``initial_pose``.

The proxy is ``failed`` once no valid reply came for longer than ``fail_after``
seconds of asking, or only impossible poses did; it then stops talking to the
robot and stays failed, and :attr:`~RealRobotProxy.failure` says why in the
terms of what it measured ("stopped answering" only when nothing came back;
"answers but gave no valid reply" for malformed or refused replies; "reports
impossible poses"). :meth:`~RealRobotProxy.give_up` fails it for a reason the
caller found (the env in lockstep counts silence in control periods).

The battery: every ``battery_every`` poll rounds (10: once a second at 10 Hz) the
proxy also reads ``/data/powermanagement`` (:attr:`~RealRobotProxy.battery`, a
:class:`~swarmsearch_env.backends.rest.PowerState`). When ``batteryLow`` first
comes, :attr:`~RealRobotProxy.battery_low` turns True (the env reports a
``battery_low`` event) and a warning is logged; the run goes on, as on a real
robot, whose firmware keeps driving until it shuts down. The proxy fails the
robot with a reason that begins "battery empty" when the firmware would have
shut it down: a voltage at or below ``shutdown_voltage`` (21.0 V: 10.5 V per
12 V lead-acid block, 1.75 V per cell, the end-of-discharge voltage below which
a deep discharge damages the batteries, so no firmware lets them go lower), or
a robot that stops answering after ``batteryLow`` (its shutdown counter ran
out: the robot switched itself off).

Logging (logger ``swarmsearch_env.backends.proxy``; the client's retries on a
fresh connection go to ``swarmsearch_env.backends.rest``): a rejected pose, a
malformed or refused reply and a restarted counter at WARNING, timeouts,
connection errors, stale and out-of-order readings at INFO, each kind once
until a poll round is all good again (the repeats at DEBUG, so that a 10 Hz
poll does not flood the log), that recovery at INFO and the failure at ERROR.
"""

from __future__ import annotations

import collections
import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from typing import TypeVar

import numpy as np

from .base import RobotReading
from .rest import (
    LocalisationPose,
    MalformedReply,
    Odometry,
    PowerState,
    RequestRejected,
    RobotinoClient,
    RobotinoError,
    RobotUnreachable,
)

__all__ = ["ARENA_TOLERANCE", "JUMP_MARGIN", "POSE_SOURCES", "SHUTDOWN_VOLTAGE", "ProxyReading",
           "RealRobotProxy", "compose_pose"]

POSE_SOURCES = ("odometry", "localisation")
SHUTDOWN_VOLTAGE = 21.0  # V: a 2 x 12 V lead-acid robot is off at the latest here
ARENA_TOLERANCE = 0.2  # m a measured centre may lie beyond the arena's walls
JUMP_MARGIN = 0.1  # m a measured pose may move beyond max_speed x the time since the last
STOP_TIMEOUT = 10.0  # s stop() waits for the thread (a round of cut-off requests is far less)
ProxyReading = RobotReading  # what RealRobotProxy.reading() returns
_T = TypeVar("_T")
_UNANSWERED = ("timeouts", "connection_errors")  # no reply at all
# how each bad outcome is logged: the first since the last good poll round at this level,
# the rest at DEBUG
_LEVELS = {"timeouts": logging.INFO, "connection_errors": logging.INFO,
           "malformed": logging.WARNING, "rejected": logging.WARNING,
           "stale": logging.INFO, "out_of_order": logging.INFO,
           "impossible_poses": logging.WARNING}
_NOUNS = {"timeouts": ("timeout", "timeouts"),
          "connection_errors": ("connection error", "connection errors"),
          "malformed": ("malformed reply", "malformed replies"),
          "rejected": ("refused request", "refused requests"),
          "stale": ("stale reading", "stale readings"),
          "out_of_order": ("out-of-order reading", "out-of-order readings"),
          "impossible_poses": ("impossible pose", "impossible poses")}

logger = logging.getLogger(__name__)


def _counted(counts: collections.Counter[str]) -> str:
    """E.g. "3 timeouts, 1 malformed reply"."""
    return ", ".join(f"{n} {_NOUNS[key][n != 1]}" for key, n in counts.items() if n)


def compose_pose(initial: Sequence[float] | np.ndarray, local: Sequence[float] | np.ndarray) -> (
    np.ndarray
):
    """Arena pose (3,) of a pose given in a frame whose origin sits at ``initial`` (arena frame).

    Args:
        initial: x, y (m), phi (rad) of the frame's origin in the arena frame.
        local: x, y (m), phi (rad) in that frame (e.g. the odometry).

    Returns:
        (3,) x, y (m), phi (rad, wrapped to [-pi, pi)) in the arena frame.
    """
    x0, y0, phi0 = (float(v) for v in initial)
    x, y, phi = (float(v) for v in local)
    c, s = math.cos(phi0), math.sin(phi0)
    heading = (phi0 + phi + math.pi) % (2.0 * math.pi) - math.pi
    return np.array([x0 + c * x - s * y, y0 + s * x + c * y, heading])


class _SeqTracker:
    """Classifies sequence numbers against the last fresh one."""

    RESTART_RUN = 3  # this many lower numbers in a row: the robot's counter restarted

    def __init__(self) -> None:
        self.last: int | None = None
        self.lower_run = 0

    def check(self, seq: int) -> str:
        """"fresh", "stale" (same), "out_of_order" (lower) or "restart" (taken as fresh)."""
        if self.last is None or seq > self.last:
            verdict = "fresh"
        elif seq == self.last:
            return "stale"
        else:
            self.lower_run += 1
            if self.lower_run < self.RESTART_RUN:
                return "out_of_order"
            verdict = "restart"
        self.last, self.lower_run = seq, 0
        return verdict


class RealRobotProxy:
    """Stands in the swarm for one real robot reached over its REST interface.

    The arguments are those of ``__init__``; the checks and the failure rules are in the
    module docstring.
    """

    def __init__(
        self,
        name: str,
        base_url: str,
        initial_pose: Sequence[float],
        control_dt: float = 0.1,
        timeout: float = 0.25,
        fail_after: float = 1.0,
        distance_units: str = "metres",
        pose_source: str = "odometry",
        *,
        pose_url: str | None = None,
        sid: str | None = None,
        command_timeout: float = 1.0,
        arena_bounds: Sequence[float] | None = None,
        max_speed: float | None = None,
        odometry_counter: str = "sequence",
        battery_every: int = 10,
        shutdown_voltage: float = SHUTDOWN_VOLTAGE,
    ) -> None:
        """Set up the proxy and its client; no request is sent yet.

        Args:
            name: the robot's name (in the swarm and in the log).
            base_url: the robot's REST interface, e.g. ``"http://192.168.0.1"``.
            initial_pose: x, y (m), phi (rad): the robot's arena pose where its odometry
                starts.
            control_dt: s, the resend and poll period of the background thread (and the
                period a poll round counts in the jump check).
            timeout: s per request.
            fail_after: s without a valid reply (or with only impossible poses) before the
                robot counts as lost.
            distance_units: what ``/data/distancesensorarray`` gives, "metres" or "volts"
                (for the :class:`RobotinoClient`).
            pose_source: "odometry" (composed with ``initial_pose``) or "localisation"
                (``/data/pose``, in the arena frame).
            pose_url: where ``/data/pose`` is served (for the :class:`RobotinoClient`; None:
                the robot's host on port 8154).
            sid: the client session's name (for the :class:`RobotinoClient`).
            command_timeout: s: the thread sends zero instead of a command that was not
                renewed for this long (so a stalled env does not leave the robot driving).
            arena_bounds: (xmin, xmax, ymin, ymax), m, that a measured pose is checked
                against (None: no such check).
            max_speed: m/s that a measured pose's jump is checked against (None: no such
                check).
            odometry_counter: what the odometry's seventh value is (for the
                :class:`RobotinoClient`).
            battery_every: poll rounds between battery readings (0: never).
            shutdown_voltage: V: a battery reading at or below it fails the robot ("battery
                empty").

        Raises:
            ValueError: for an initial pose that is not 3 finite numbers, an unknown pose
                source, periods, speeds, voltages or bounds out of range, or a bad client
                argument.
        """
        pose = np.asarray(initial_pose, dtype=float)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise ValueError(f"initial_pose must be 3 finite numbers, got {initial_pose!r}")
        if pose_source not in POSE_SOURCES:
            raise ValueError(f"pose_source must be one of {POSE_SOURCES}, got {pose_source!r}")
        for label, value in (("control_dt", control_dt), ("fail_after", fail_after),
                             ("command_timeout", command_timeout)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{label} must be a positive number of seconds, got {value!r}")
        if isinstance(battery_every, bool) or not isinstance(battery_every, int) or (
                battery_every < 0):
            raise ValueError(f"battery_every must be an integer >= 0, got {battery_every!r}")
        if not (math.isfinite(shutdown_voltage) and shutdown_voltage >= 0):
            raise ValueError(f"shutdown_voltage must be a number of volts >= 0, got "
                             f"{shutdown_voltage!r}")
        if max_speed is not None and not (math.isfinite(max_speed) and max_speed > 0):
            raise ValueError(f"max_speed must be a positive number of m/s, got {max_speed!r}")
        bounds = None if arena_bounds is None else tuple(float(v) for v in arena_bounds)
        if bounds is not None and not (len(bounds) == 4 and all(map(math.isfinite, bounds))
                                       and bounds[0] < bounds[1] and bounds[2] < bounds[3]):
            raise ValueError(f"arena_bounds must be xmin < xmax, ymin < ymax, got {arena_bounds!r}")
        self.name = name
        self.initial_pose = pose
        self.control_dt = float(control_dt)
        self.fail_after = float(fail_after)
        self.command_timeout = float(command_timeout)
        self.pose_source = pose_source
        self.arena_bounds = bounds
        self.max_speed = None if max_speed is None else float(max_speed)
        self.client = RobotinoClient(base_url, timeout, sid, distance_units=distance_units,
                                     pose_url=pose_url, odometry_counter=odometry_counter)
        self.battery_every = battery_every
        self.shutdown_voltage = float(shutdown_voltage)
        self._lock = threading.Lock()  # guards everything below
        self._command = (0.0, 0.0, 0.0)
        self._command_time = -math.inf
        self._pose = pose.copy()
        self._velocity = np.zeros(3)
        self._ir = np.full(9, self.client.ir_spec.max_range)
        self._bumper = False
        self._stamp = time.monotonic()
        self._seq = -1
        self._unanswered_since: float | None = None  # start of the first request since a reply
        self._bad_run: collections.Counter[str] = collections.Counter()  # since the last reply
        self._log_run: collections.Counter[str] = collections.Counter()  # since a good round
        self._good_pose_time = self._stamp  # wall time of the last good pose
        self._polls_since_good_pose = 0
        self._impossible_since: float | None = None  # first rejected pose since a good one
        self._no_pose_since: float | None = None  # first poll round without a good pose
        self._impossible_run = 0
        self._impossible: str | None = None  # why the latest pose was rejected
        self._failed = False
        self._failure: str | None = None
        self._battery: PowerState | None = None
        self._battery_low: PowerState | None = None  # the first reading with batteryLow
        self._rounds = 0  # poll rounds, for battery_every
        self._odometry_seq = _SeqTracker()
        self._pose_seq = _SeqTracker()
        self._stats = dict.fromkeys(
            ("requests", "replies", "timeouts", "connection_errors", "malformed", "rejected",
             "stale", "out_of_order", "seq_restarts", "impossible_poses"), 0)
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._wake = threading.Event()

    def __repr__(self) -> str:
        return f"RealRobotProxy({self.name!r}, {self.client.base_url!r})"

    def __enter__(self) -> RealRobotProxy:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ the env's side
    def command(self, vx: float, vy: float, omega: float) -> None:
        """Set the omnidrive command (body frame, m/s and rad/s); the thread sends it at once.

        Args:
            vx: forward speed, m/s.
            vy: leftward speed, m/s.
            omega: turn rate, rad/s (counter-clockwise).

        Raises:
            ValueError: for a command that is not finite.
        """
        command = (float(vx), float(vy), float(omega))
        if not all(math.isfinite(v) for v in command):
            raise ValueError(f"{self.name}: command must be finite, got {command}")
        with self._lock:
            self._command = command
            self._command_time = time.monotonic()
        self._wake.set()

    def reading(self) -> RobotReading:
        """The latest good measurement (arena-frame pose); ``age`` counts from its arrival.

        Returns:
            A :class:`RobotReading` (copies: pose, velocity, IR, bumper, stamp, seq, age).
        """
        with self._lock:
            return RobotReading(
                pose=self._pose.copy(),
                velocity=self._velocity.copy(),
                ir=self._ir.copy(),
                bumper=self._bumper,
                stamp=self._stamp,
                seq=self._seq,
                age=time.monotonic() - self._stamp,
            )

    @property
    def failed(self) -> bool:
        """True once no valid reply, or only impossible poses, came for longer than
        ``fail_after`` (or after :meth:`give_up`); it stays True."""
        with self._lock:
            if not self._failed:
                now = time.monotonic()
                unanswered, impossible = self._unanswered_since, self._impossible_since
                if unanswered is not None and now - unanswered > self.fail_after:
                    seen = _counted(self._bad_run)
                    if set(self._bad_run) <= set(_UNANSWERED) and self._battery_low:
                        self._fail(self._battery_off_reason(seen))
                    elif set(self._bad_run) <= set(_UNANSWERED):
                        self._fail(f"stopped answering (no valid reply for {self.fail_after:g} "
                                   f"s: {seen})")
                    else:
                        self._fail(f"answers but gave no valid reply for {self.fail_after:g} s "
                                   f"({seen})")
                elif impossible is not None and now - impossible > self.fail_after:
                    self._fail(f"reports impossible poses: {self._impossible_run} rejected in "
                               f"{now - impossible:.1f} s, the last: {self._impossible}")
                elif (self._no_pose_since is not None and unanswered is None
                      and impossible is None and now - self._no_pose_since > self.fail_after):
                    # its other endpoints answer, but without a pose it cannot take part
                    self._fail(f"answers but gave no valid {self.pose_source} pose for "
                               f"{self.fail_after:g} s")
            return self._failed

    @property
    def failure(self) -> str | None:
        """Why the proxy failed (None while it has not)."""
        with self._lock:
            return self._failure

    @property
    def battery(self) -> PowerState | None:
        """The latest battery reading (None before the first)."""
        with self._lock:
            return self._battery

    @property
    def battery_low(self) -> bool:
        """True once the robot reported ``batteryLow`` (it stays True)."""
        with self._lock:
            return self._battery_low is not None

    def battery_off_reason(self) -> str | None:
        """If the robot reported batteryLow: why its silence now means an empty battery.

        Returns:
            The reason, a sentence, or None if the robot has not reported batteryLow.
        """
        with self._lock:
            return self._battery_off_reason("") if self._battery_low else None

    def _battery_off_reason(self, seen: str) -> str:
        """(caller holds the lock)"""
        low = self._battery_low
        assert low is not None
        counter = "" if low.shutdown_counter is None else (
            f", shutdown counter {low.shutdown_counter}")
        silence = f" ({seen})" if seen else ""
        return (f"battery empty: batteryLow at {low.voltage:.2f} V{counter}, then it stopped "
                f"answering{silence}: the firmware switched the robot off")

    @property
    def impossible_pose(self) -> str | None:
        """Why the latest measured pose was rejected; None once a good one came."""
        with self._lock:
            return self._impossible

    def give_up(self, reason: str) -> None:
        """Fail the proxy for a reason found by the caller; it stops talking to the robot.

        Args:
            reason: why (what :attr:`failure` then says); ignored if it failed already.
        """
        with self._lock:
            if not self._failed:
                self._fail(reason)

    def _fail(self, reason: str) -> None:
        """Mark the proxy failed (caller holds the lock)."""
        self._failed, self._failure = True, reason
        logger.error("%s: given up: %s", self.name, reason)

    @property
    def stats(self) -> dict[str, int]:
        """Counts of requests, replies, timeouts, connection errors, malformed and rejected
        replies, stale and out-of-order sequence numbers, counter restarts and rejected
        (impossible) poses."""
        with self._lock:
            return dict(self._stats)

    # ------------------------------------------------------------------ real time
    def start(self) -> None:
        """Start the background thread (resend the command and poll at 1 / control_dt)."""
        if self._thread is not None:
            raise RuntimeError(f"{self.name}: the proxy is already running")
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=f"proxy-{self.name}",
                                        daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the thread and send a zero command (unless the robot stopped answering)."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            # a round's requests are each cut off (REQUEST_TIMEOUTS socket timeouts), so the
            # thread ends within a round; a join that still times out is logged, not waited on
            self._thread.join(timeout=STOP_TIMEOUT)
            if self._thread.is_alive():
                logger.warning("%s: the proxy thread did not stop within %g s", self.name,
                               STOP_TIMEOUT)
            self._thread = None
        with self._lock:
            self._command = (0.0, 0.0, 0.0)
            answering = self._unanswered_since is None
        if answering:
            try:
                self.client.set_omnidrive(0.0, 0.0, 0.0)
            except RobotinoError:
                pass
        self.client.close()

    def _run(self) -> None:
        next_round = time.monotonic()
        while not self._stop.is_set() and not self.failed:
            self._wake.clear()  # this round sends the latest command anyway
            self.push()
            self.poll()
            next_round += self.control_dt
            # until the next round, send a new command as soon as one is set
            while not self._stop.is_set():
                remaining = next_round - time.monotonic()
                if remaining <= 0 or not self._wake.wait(remaining):
                    break
                self._wake.clear()
                if not self._stop.is_set():
                    self.push()
            if time.monotonic() - next_round > self.control_dt:  # fell behind: no burst
                next_round = time.monotonic()

    # ------------------------------------------------------------------ round trips
    def sync(self) -> bool:
        """Lockstep: send the command and poll once, in the caller's thread; True if all good.

        Returns:
            True if the robot answered the command and every reply of the poll was good;
            False otherwise (at once if the proxy has failed).

        Raises:
            RuntimeError: called from outside the thread of a proxy that runs one.
        """
        return self.push() and self.poll()

    def push(self) -> bool:
        """Send the current command once (zero if it expired); True if the robot answered.

        Returns:
            True if the robot answered; False if it did not, or the proxy has failed.

        Raises:
            RuntimeError: called from outside the thread of a proxy that runs one.
        """
        if self._thread is not None and threading.current_thread() is not self._thread:
            raise RuntimeError(f"{self.name}: push/poll/sync are for a proxy without a thread")
        if self.failed:
            return False
        with self._lock:
            fresh = time.monotonic() - self._command_time <= self.command_timeout
            command = self._command if fresh else (0.0, 0.0, 0.0)

        def send() -> bool:
            self.client.set_omnidrive(*command)
            return True

        try:
            return self._ask(send) is not None
        except RobotUnreachable:
            return False

    def poll(self) -> bool:
        """Read pose, velocity, IR and bumper once; True if every reply was good.

        Returns:
            True if every reply was good; False otherwise, or if the proxy has failed.

        Raises:
            RuntimeError: called from outside the thread of a proxy that runs one.
        """
        if self._thread is not None and threading.current_thread() is not self._thread:
            raise RuntimeError(f"{self.name}: push/poll/sync are for a proxy without a thread")
        if self.failed:
            return False
        with self._lock:
            self._polls_since_good_pose += 1
        with self._lock:
            self._rounds += 1
            ask_battery = self.battery_every > 0 and (self._rounds - 1) % self.battery_every == 0
        started = time.monotonic()
        pose_good = False
        try:
            good = True
            if ask_battery:
                battery = self._ask(self.client.battery)  # slow news: not part of "good"
                if battery is not None:
                    self._take_battery(battery)
                    if self.failed:
                        return False
            if self.pose_source == "localisation":
                pose = self._ask(self.client.pose)
                good = pose_good = pose is not None and self._take_pose(pose)
            odometry = self._ask(self.client.odometry)
            odometry_good = odometry is not None and self._take_odometry(odometry)
            if self.pose_source == "odometry":
                pose_good = odometry_good
            good = odometry_good and good
            ir = self._ask(self.client.distances)
            bumper = self._ask(self.client.bumper)
        except RobotUnreachable:  # the rest of the round would only wait for timeouts
            return False
        finally:
            with self._lock:  # a round without a good pose starts (or continues) that clock
                if pose_good:
                    self._no_pose_since = None
                elif self._no_pose_since is None:
                    self._no_pose_since = started
        good = good and ir is not None and bumper is not None
        with self._lock:
            if ir is not None:
                self._ir = ir
            if bumper is not None:
                self._bumper = bumper
            if good and self._log_run:
                logger.info("%s: good readings again after %s", self.name,
                            _counted(self._log_run))
                self._log_run.clear()
        return good

    def _ask(self, request: Callable[[], _T]) -> _T | None:
        """One request: its value, or None if the reply was malformed or rejected.

        Counts the outcome; re-raises RobotUnreachable after counting it.
        """
        started = time.monotonic()
        try:
            value = request()
        except RobotUnreachable as exc:
            self._count("timeouts" if exc.timed_out else "connection_errors", started, exc)
            raise
        except MalformedReply as exc:
            self._count("malformed", started, exc)
            return None
        except RequestRejected as exc:
            self._count("rejected", started, exc)
            return None
        self._count("replies", started)
        return value

    def _count(self, outcome: str, started: float, error: Exception | None = None) -> None:
        """Count one request's outcome; a bad one starts (or continues) the unanswered time."""
        with self._lock:
            self._stats["requests"] += 1
            self._stats[outcome] += 1
            if outcome == "replies":
                self._unanswered_since = None
                self._bad_run.clear()
                return
            if self._unanswered_since is None:
                self._unanswered_since = started
            self._bad_run[outcome] += 1
            self._note(outcome, "%s: %s", _NOUNS[outcome][0], error)

    def _note(self, kind: str, message: str, *args: object) -> None:
        """Log a bad outcome: the first of its kind since the last good poll round at its
        level, the rest at DEBUG (caller holds the lock)."""
        self._log_run[kind] += 1
        level = _LEVELS[kind] if self._log_run[kind] == 1 else logging.DEBUG
        logger.log(level, "%s: " + message, self.name, *args)

    def _check_seq(self, tracker: _SeqTracker, seq: int, what: str) -> bool:
        """Count a stale or out-of-order seq (caller holds the lock); True if fresh."""
        verdict = tracker.check(seq)
        if verdict == "restart":
            self._stats["seq_restarts"] += 1
            logger.warning("%s: %s seq went back to %d three times in a row: taken as a "
                           "restart of the robot's counter", self.name, what, seq)
        elif verdict != "fresh":
            self._stats[verdict] += 1
            self._note(verdict, "%s %s (seq %d, the last fresh one %s)", what,
                       verdict.replace("_", " "), seq, tracker.last)
            return False
        return True

    def _impossible_reason(self, pose: np.ndarray) -> str | None:
        """Why the robot cannot be at this measured arena pose, or None (caller holds the
        lock; see the module docstring)."""
        x, y = float(pose[0]), float(pose[1])
        if not np.all(np.isfinite(pose)):
            return f"the pose ({x:.3g}, {y:.3g}, {float(pose[2]):.3g}) is not finite"
        if self.arena_bounds is not None:
            xmin, xmax, ymin, ymax = self.arena_bounds
            tol = ARENA_TOLERANCE
            if not (xmin - tol <= x <= xmax + tol and ymin - tol <= y <= ymax + tol):
                return (f"({x:.3g}, {y:.3g}) m is outside the arena ({xmin:g}..{xmax:g}, "
                        f"{ymin:g}..{ymax:g}) by more than {tol:g} m")
        if self.max_speed is not None:
            elapsed = max(self._polls_since_good_pose * self.control_dt,
                          time.monotonic() - self._good_pose_time)
            reach = self.max_speed * elapsed + JUMP_MARGIN
            jump = math.hypot(x - self._pose[0], y - self._pose[1])
            if jump > reach:
                return (f"it jumped {jump:.2f} m to ({x:.3g}, {y:.3g}) in {elapsed:.2f} s, "
                        f"farther than it can drive ({self.max_speed:g} m/s x {elapsed:.2f} s "
                        f"+ {JUMP_MARGIN:g} m = {reach:.2f} m)")
        return None

    def _take_arena_pose(self, pose: np.ndarray, seq: int, stamp: float) -> bool:
        """Use a measured arena pose unless it is impossible (caller holds the lock)."""
        why = self._impossible_reason(pose)
        if why is not None:
            self._stats["impossible_poses"] += 1
            self._impossible_run += 1
            if self._impossible_since is None:
                self._impossible_since = time.monotonic()
            self._impossible = why
            self._note("impossible_poses", "rejected an impossible pose (the last good one "
                       "stands): %s", why)
            return False
        self._pose = pose
        self._seq, self._stamp = seq, stamp
        self._good_pose_time = time.monotonic()
        self._polls_since_good_pose = 0
        self._impossible_since, self._impossible_run, self._impossible = None, 0, None
        return True

    def _take_battery(self, battery: PowerState) -> None:
        """Note a battery reading: warn at the first batteryLow, fail at the shutdown voltage."""
        with self._lock:
            self._battery = battery
            if battery.battery_low and self._battery_low is None:
                self._battery_low = battery
                counter = ("" if battery.shutdown_counter is None
                           else f"; shutdown counter {battery.shutdown_counter}")
                logger.warning("%s: battery low: %.2f V%s", self.name, battery.voltage, counter)
            if battery.voltage <= self.shutdown_voltage and not self._failed:
                self._fail(f"battery empty: {battery.voltage:.2f} V, at or below the "
                           f"{self.shutdown_voltage:g} V at which the firmware switches the "
                           "robot off")

    def _take_odometry(self, odometry: Odometry) -> bool:
        with self._lock:
            if not self._check_seq(self._odometry_seq, odometry.seq, "odometry"):
                return False
            if self.pose_source == "odometry":
                local = (odometry.x, odometry.y, odometry.phi)
                pose = compose_pose(self.initial_pose, local)
                if not self._take_arena_pose(pose, odometry.seq, odometry.stamp):
                    return False  # the whole reply: its velocity is as doubtful
            self._velocity = np.array([odometry.vx, odometry.vy, odometry.omega])
            return True

    def _take_pose(self, pose: LocalisationPose) -> bool:
        with self._lock:
            if not self._check_seq(self._pose_seq, pose.seq, "localisation pose"):
                return False
            heading = (pose.phi + math.pi) % (2.0 * math.pi) - math.pi
            return self._take_arena_pose(np.array([pose.x, pose.y, heading]), pose.seq,
                                         pose.stamp)
