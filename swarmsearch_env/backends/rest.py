"""A client of the Robotino REST interface (HTTP, one keep-alive connection).

The interface is the one a real Robotino 3/4 serves on port 80 and that
:mod:`swarmsearch_env.backends.emulator` serves too (see REST_API.md in the
project's shared notes): ``POST /data/omnidrive [vx, vy, omega]`` (body frame,
m/s and rad/s), ``GET /data/odometry [x, y, phi, vx, vy, omega, seq]``,
``GET /data/distancesensorarray`` (9 numbers), ``GET /data/bumper
{"value": bool}``, ``GET /data/powermanagement`` (an object with ``voltage``
and ``batteryLow``; :meth:`RobotinoClient.battery` reads it as a
:class:`PowerState`) and, where a localisation is installed, ``GET /data/pose``
on port 8154.

The odometry's seventh value is a sequence number (REST_API.md) or, on some
firmware, a timestamp: ``odometry_counter`` says which ("sequence",
"timestamp-ms": an integer of ms, "timestamp-s": seconds, a number).
:attr:`Odometry.seq` is then the sequence number or the timestamp in whole ms,
either of which counts up with every update, and :attr:`Odometry.robot_time`
the timestamp in s (None for a sequence number).

Replies carry no time stamp, so every reply is stamped with
:func:`time.monotonic` on receipt. Errors are :class:`RobotUnreachable`
(connection refused, reset or timed out), :class:`MalformedReply` (not JSON,
wrong shape, non-finite numbers) and :class:`RequestRejected` (an HTTP error
status), all :class:`RobotinoError`. A connection the robot dropped is
reopened transparently: a request that fails on a reused keep-alive
connection is retried once on a fresh one (all requests here are idempotent;
logged at INFO by the logger ``swarmsearch_env.backends.rest``).

The methods under "emulator only" talk to endpoints that the emulator adds;
a real robot answers them with 404 (:class:`RequestRejected`).

Standard library only (``http.client``); one client is safe to share between
threads (a lock serialises its requests).
"""

from __future__ import annotations

import http.client
import json
import logging
import math
import socket
import threading
import time
from dataclasses import dataclass
from typing import Any
from urllib.parse import quote, urlsplit

import numpy as np

from ..sensors import IRSpec, volts_to_distance

__all__ = [
    "DISTANCE_UNITS",
    "ODOMETRY_COUNTERS",
    "LocalisationPose",
    "MalformedReply",
    "Odometry",
    "PowerState",
    "RequestRejected",
    "RobotUnreachable",
    "RobotinoClient",
    "RobotinoError",
]

DISTANCE_UNITS = ("metres", "volts")
ODOMETRY_COUNTERS = ("sequence", "timestamp-ms", "timestamp-s")
LOCALISATION_PORT = 8154  # a real Robotino serves /data/pose here (where installed)
MAX_REPLY_BYTES = 65536  # a longer reply is not one of the small JSON documents expected

logger = logging.getLogger(__name__)


class RobotinoError(Exception):
    """Any failure of a request to a Robotino."""


class RobotUnreachable(RobotinoError):
    """No reply: connection refused, reset or closed without a reply, or timed out."""

    def __init__(self, message: str, *, timed_out: bool = False) -> None:
        """The error with its message.

        Args:
            message: what failed, e.g. ``"GET host:80/data/odometry: timed out after 0.25 s"``.
            timed_out: the request timed out (kept as :attr:`timed_out`).
        """
        super().__init__(message)
        self.timed_out = timed_out


class MalformedReply(RobotinoError):
    """A reply that is not the documented JSON: bad JSON, wrong shape, non-finite values."""


class RequestRejected(RobotinoError):
    """The robot answered with an HTTP error status (e.g. 404 for an unknown endpoint)."""

    def __init__(self, status: int, message: str) -> None:
        """The error as ``"HTTP <status>: <message>"``.

        Args:
            status: the HTTP status code (kept as :attr:`status`).
            message: the request and the start of the reply body.
        """
        super().__init__(f"HTTP {status}: {message}")
        self.status = status


@dataclass(frozen=True)
class Odometry:
    """One odometry reply: pose in the odometry frame, velocity in the body frame.

    x, y (m) and phi (rad) are relative to where the odometry was last reset
    (the robot's start pose); vx, vy (m/s) and omega (rad/s) are body-frame
    speeds; seq counts up with every odometry update (the sequence number, or the
    robot's timestamp in whole ms); robot_time is that timestamp in s (None when the
    robot sends a sequence number); stamp is ``time.monotonic()`` when the reply arrived.
    """

    x: float
    y: float
    phi: float
    vx: float
    vy: float
    omega: float
    seq: int
    stamp: float
    robot_time: float | None = None


@dataclass(frozen=True)
class PowerState:
    """One ``/data/powermanagement`` reply: the battery as the firmware sees it.

    voltage (V) and battery_low are required; current (A) is NaN, shutdown_counter and
    ext_power None, battery_type "" when the reply does not give them (the Robotino wiki
    names only "voltage and system current"; the other keys are those of nodes written
    against real robots, with their camelCase variants accepted). stamp as for odometry.
    """

    voltage: float
    current: float
    battery_low: bool
    shutdown_counter: int | None
    battery_type: str
    ext_power: bool | None
    stamp: float


@dataclass(frozen=True)
class LocalisationPose:
    """One ``/data/pose`` reply: pose in the localisation (map) frame with its error estimate.

    errx, erry (m) and errphi (rad) are NaN when the reply does not give them.
    """

    x: float
    y: float
    phi: float
    errx: float
    erry: float
    errphi: float
    seq: int
    stamp: float


def _reject_constant(name: str) -> float:
    raise ValueError(f"non-finite number {name}")


def _finite(value: object, what: str) -> float:
    """A finite JSON number (booleans are not numbers here)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MalformedReply(f"{what}: expected a number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise MalformedReply(f"{what}: non-finite number {value!r}")
    return number


def _sequence_number(value: object, what: str) -> int:
    """An integer sequence number; an integral float (e.g. 12.0) is accepted."""
    if isinstance(value, int) and not isinstance(value, bool):
        return value
    if isinstance(value, float) and math.isfinite(value) and value.is_integer():
        return int(value)
    raise MalformedReply(f"{what}: expected an integer sequence number, got {value!r}")


def _numbers(value: object, n: int, what: str) -> list[float]:
    if not isinstance(value, list) or len(value) != n:
        raise MalformedReply(f"{what}: expected a JSON array of {n} numbers, got {value!r}")
    return [_finite(v, f"{what}[{i}]") for i, v in enumerate(value)]


def _mapping(value: object, what: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise MalformedReply(f"{what}: expected a JSON object, got {value!r}")
    return value


class RobotinoClient:
    """A keep-alive HTTP client of one Robotino (or one emulated robot).

    The arguments are those of ``__init__``.
    """

    def __init__(
        self,
        base_url: str,
        timeout: float = 0.25,
        sid: str | None = None,
        *,
        distance_units: str = "metres",
        ir_spec: IRSpec | None = None,
        pose_url: str | None = None,
        odometry_counter: str = "sequence",
    ) -> None:
        """Set up the client; the connection opens with the first request.

        Args:
            base_url: e.g. ``"http://192.168.0.1"`` (port 80) or ``"http://127.0.0.1:8081"``.
            timeout: s that bound each socket operation (connect, send, each wait for reply
                data), so a robot that stops answering raises :class:`RobotUnreachable`
                after about ``timeout``; a whole request, however slowly its reply drips
                in, is cut off after ``REQUEST_TIMEOUTS * timeout``.
            sid: names the client session (``?sid=NAME`` on every request; None: no query).
            distance_units: what ``/data/distancesensorarray`` gives: "metres" (used as is)
                or "volts" (mapped to metres through the IR characteristic of ``ir_spec``).
            ir_spec: the IR sensors' characteristic (default: ``IRSpec()``).
            pose_url: where ``/data/pose`` is served; None means the robot's host on port
                8154 (the emulator serves it on its own port: pass ``base_url``).
            odometry_counter: what the odometry's seventh value is: "sequence",
                "timestamp-ms" or "timestamp-s" (see the module docstring).

        Raises:
            ValueError: for an unknown ``odometry_counter`` or ``distance_units``, a
                timeout that is not a positive number, or a URL that is not http(s)://.
        """
        if odometry_counter not in ODOMETRY_COUNTERS:
            raise ValueError(f"odometry_counter must be one of {ODOMETRY_COUNTERS}, got "
                             f"{odometry_counter!r}")
        if not (math.isfinite(timeout) and timeout > 0):
            raise ValueError(f"timeout must be a positive number of seconds, got {timeout!r}")
        if distance_units not in DISTANCE_UNITS:
            raise ValueError(
                f"distance_units must be one of {DISTANCE_UNITS}, got {distance_units!r}"
            )
        self.base_url = base_url
        self.timeout = float(timeout)
        self.sid = sid
        self.distance_units = distance_units
        self.odometry_counter = odometry_counter
        self.ir_spec = ir_spec if ir_spec is not None else IRSpec()
        self._main = _Connection(base_url, self.timeout, None)
        if pose_url is None:
            self._pose = _Connection(base_url, self.timeout, LOCALISATION_PORT)
        else:
            self._pose = _Connection(pose_url, self.timeout, None)
        self._lock = threading.Lock()

    def __repr__(self) -> str:
        return f"RobotinoClient({self.base_url!r}, timeout={self.timeout})"

    def __enter__(self) -> RobotinoClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the connections (the next request opens a new one)."""
        with self._lock:
            self._main.close()
            self._pose.close()

    # ------------------------------------------------------------------ requests
    def _path(self, path: str) -> str:
        return path if self.sid is None else f"{path}?sid={quote(self.sid, safe='')}"

    def _send(self, method: str, path: str, payload: object = None, *, pose: bool = False) -> (
        tuple[bytes, float]
    ):
        """Send one request; return the reply body and its receipt stamp."""
        body = None if payload is None else json.dumps(payload, allow_nan=False).encode()
        connection = self._pose if pose else self._main
        with self._lock:
            data = connection.request(method, self._path(path), body)
        return data, time.monotonic()

    def _call(self, method: str, path: str, payload: object = None, *, pose: bool = False) -> (
        tuple[Any, float]
    ):
        """Send one request; return the parsed JSON reply and its receipt stamp."""
        data, stamp = self._send(method, path, payload, pose=pose)
        try:
            return json.loads(data.decode("utf-8"), parse_constant=_reject_constant), stamp
        except (UnicodeDecodeError, ValueError, RecursionError) as exc:  # nested too deep too
            raise MalformedReply(f"{path}: reply is not JSON: {data[:80]!r}") from exc

    def set_omnidrive(self, vx: float, vy: float, omega: float) -> None:
        """Command body-frame velocity (m/s, m/s, rad/s); the robot stops ~0.2 s after the last.

        Args:
            vx: forward speed, m/s.
            vy: leftward speed, m/s.
            omega: turn rate, rad/s (counter-clockwise).

        Raises:
            ValueError: for a command that is not finite.
            RobotinoError: the request failed (:class:`RobotUnreachable`,
                :class:`MalformedReply`, :class:`RequestRejected`).
        """
        command = [float(vx), float(vy), float(omega)]
        if not all(math.isfinite(v) for v in command):
            raise ValueError(f"omnidrive command must be finite, got {command}")
        self._send("POST", "/data/omnidrive", command)  # the reply body is not used

    def odometry(self) -> Odometry:
        """The odometry: pose in the odometry frame, body-frame velocity, seq, receipt stamp.

        Returns:
            An :class:`Odometry`: x, y (m), phi (rad), vx, vy (m/s), omega (rad/s), seq,
            stamp (``time.monotonic()``, s) and robot_time (s, or None).

        Raises:
            RobotinoError: the request failed (:class:`RobotUnreachable`,
                :class:`MalformedReply`, :class:`RequestRejected`).
        """
        value, stamp = self._call("GET", "/data/odometry")
        if not isinstance(value, list) or len(value) != 7:
            raise MalformedReply(f"/data/odometry: expected an array of 7 numbers, got {value!r}")
        x, y, phi, vx, vy, omega = _numbers(value[:6], 6, "/data/odometry")
        if self.odometry_counter == "sequence":
            return Odometry(x, y, phi, vx, vy, omega,
                            _sequence_number(value[6], "/data/odometry[6]"), stamp)
        robot = _finite(value[6], "/data/odometry[6] (a timestamp)")
        if robot < 0:
            raise MalformedReply(f"/data/odometry[6]: a negative timestamp {robot!r}")
        seconds = robot / 1000.0 if self.odometry_counter == "timestamp-ms" else robot
        return Odometry(x, y, phi, vx, vy, omega, int(round(seconds * 1000.0)), stamp, seconds)

    def distances(self) -> np.ndarray:
        """The 9 IR distances (9,) in metres, converted from volts if so configured.

        Returns:
            (9,) IR distances, m.

        Raises:
            RobotinoError: the request failed (:class:`RobotUnreachable`,
                :class:`MalformedReply`, :class:`RequestRejected`).
        """
        value, _ = self._call("GET", "/data/distancesensorarray")
        readings = np.array(_numbers(value, 9, "/data/distancesensorarray"))
        if self.distance_units == "volts":
            return volts_to_distance(readings, self.ir_spec)
        return readings

    def bumper(self) -> bool:
        """True while the bumper strip is pressed.

        Returns:
            True while the bumper strip is pressed.

        Raises:
            RobotinoError: the request failed (:class:`RobotUnreachable`,
                :class:`MalformedReply`, :class:`RequestRejected`).
        """
        value, _ = self._call("GET", "/data/bumper")
        state = _mapping(value, "/data/bumper").get("value")
        if not isinstance(state, bool):
            raise MalformedReply(f"/data/bumper: expected {{'value': bool}}, got {value!r}")
        return state

    def power(self) -> dict[str, Any]:
        """The power management object (voltage, current, batteryLow, ...) as the robot gives it.

        Returns:
            The reply's JSON object, as given (its ``batteryLow`` checked to be a bool).

        Raises:
            RobotinoError: the request failed (:class:`RobotUnreachable`,
                :class:`MalformedReply`, :class:`RequestRejected`).
        """
        value, _ = self._call("GET", "/data/powermanagement")
        power = _mapping(value, "/data/powermanagement")
        if not isinstance(power.get("batteryLow"), bool):
            raise MalformedReply(f"/data/powermanagement: no boolean batteryLow in {value!r}")
        return power

    def battery(self) -> PowerState:
        """The battery state of ``/data/powermanagement`` (see :class:`PowerState`).

        Returns:
            A :class:`PowerState`: voltage (V), current (A, NaN if not given), battery_low,
            shutdown_counter, battery_type, ext_power and stamp (s).

        Raises:
            RobotinoError: the request failed (:class:`RobotUnreachable`,
                :class:`MalformedReply`, :class:`RequestRejected`).
        """
        value, stamp = self._call("GET", "/data/powermanagement")
        power = _mapping(value, "/data/powermanagement")
        low = power.get("batteryLow")
        if not isinstance(low, bool):
            raise MalformedReply(f"/data/powermanagement: no boolean batteryLow in {value!r}")
        voltage = _finite(power.get("voltage"), "/data/powermanagement.voltage")
        current = power.get("current", power.get("system_current"))
        counter = power.get("batteryLowShutdownCounter")
        ext = power.get("ext_power", power.get("extPower"))
        kind = power.get("batteryType", power.get("battery_type", ""))
        return PowerState(
            voltage=voltage,
            current=math.nan if current is None else _finite(current,
                                                             "/data/powermanagement.current"),
            battery_low=low,
            shutdown_counter=None if counter is None else _sequence_number(
                counter, "/data/powermanagement.batteryLowShutdownCounter"),
            battery_type=kind if isinstance(kind, str) else str(kind),
            ext_power=ext if isinstance(ext, bool) else None,
            stamp=stamp,
        )

    def pose(self) -> LocalisationPose:
        """The localisation pose (``/data/pose``, port 8154 on a real robot) in the map frame.

        Returns:
            A :class:`LocalisationPose`: x, y (m), phi (rad), map frame, their error
            estimates errx, erry (m), errphi (rad) (NaN if not given), seq and stamp (s).

        Raises:
            RobotinoError: the request failed (:class:`RobotUnreachable`,
                :class:`MalformedReply`, :class:`RequestRejected`).
        """
        value, stamp = self._call("GET", "/data/pose", pose=True)
        pose = _mapping(value, "/data/pose")
        missing = [key for key in ("x", "y", "phi", "seq") if key not in pose]
        if missing:
            raise MalformedReply(f"/data/pose: missing {missing} in {value!r}")
        x, y, phi = (_finite(pose[key], f"/data/pose.{key}") for key in ("x", "y", "phi"))
        errors = []
        for key in ("errx", "erry", "errphi"):
            errors.append(_finite(pose[key], f"/data/pose.{key}") if key in pose else math.nan)
        seq = _sequence_number(pose["seq"], "/data/pose.seq")
        return LocalisationPose(x, y, phi, errors[0], errors[1], errors[2], seq, stamp)

    # ------------------------------------------------------------------ emulator only
    def reset_odometry(self, x: float = 0.0, y: float = 0.0, phi: float = 0.0) -> None:
        """Set the odometry pose (emulator: ``POST /emulator/odometry/reset``).

        A real robot's REST interface has no such endpoint (404, RequestRejected);
        reset a real robot's odometry with Festo's own tools before a run.

        Args:
            x: m, odometry frame.
            y: m, odometry frame.
            phi: rad.

        Raises:
            RobotinoError: the request failed (:class:`RobotUnreachable`,
                :class:`MalformedReply`, :class:`RequestRejected`).
        """
        self._send("POST", "/emulator/odometry/reset", {"x": x, "y": y, "phi": phi})

    def emulator_step(self, steps: int = 1) -> float:
        """Advance a lockstep emulator by ``steps`` control periods; returns its sim time (s).

        Args:
            steps: the number of control periods (the emulator takes 1..100 a request).

        Returns:
            The emulator's simulated time after them, s.

        Raises:
            RobotinoError: the request failed (:class:`RobotUnreachable`,
                :class:`MalformedReply`, :class:`RequestRejected`).
        """
        value, _ = self._call("POST", "/emulator/step", {"steps": int(steps)})
        return _finite(_mapping(value, "/emulator/step").get("time"), "/emulator/step.time")

    def emulator_reset(self, seed: int | None = None) -> list[str]:
        """Put a lockstep emulator's robots back to their start, noise reseeded with ``seed``
        (``POST /emulator/reset``); returns the names of the robots it serves.

        Args:
            seed: the seed of the emulator's noise (None: the emulator's ``--seed``).

        Returns:
            The names of the robots the emulator serves.

        Raises:
            RobotinoError: the request failed (:class:`RobotUnreachable`,
                :class:`MalformedReply`, :class:`RequestRejected`).
        """
        value, _ = self._call("POST", "/emulator/reset", {} if seed is None else {"seed": seed})
        robots = _mapping(value, "/emulator/reset").get("robots")
        if not isinstance(robots, list) or not all(isinstance(r, str) for r in robots):
            raise MalformedReply(f"/emulator/reset: expected a list of robot names, got {value!r}")
        return robots

    def emulator_truth(self) -> dict[str, float]:
        """The emulated robot's true arena pose and global velocity (``GET /emulator/truth``).

        Returns:
            ``{"x": m, "y": m, "phi": rad, "vx": m/s, "vy": m/s, "omega": rad/s,
            "time": s}``, as the emulator replies (every value a finite float).

        Raises:
            RobotinoError: the request failed (:class:`RobotUnreachable`,
                :class:`MalformedReply`, :class:`RequestRejected`).
        """
        value, _ = self._call("GET", "/emulator/truth")
        truth = _mapping(value, "/emulator/truth")
        return {key: _finite(v, f"/emulator/truth.{key}") for key, v in truth.items()}

    def emulator_faults(self, **faults: float | bool) -> dict[str, Any]:
        """Set some faults (latency, jitter, drop, malformed, silent); returns all of them.

        Args:
            **faults: the faults to change: ``latency`` and ``jitter`` (s), ``drop`` and
                ``malformed`` (probabilities), ``silent`` (bool).

        Returns:
            All the robot's interface faults after the change, as the emulator replies.

        Raises:
            RobotinoError: the request failed (:class:`RobotUnreachable`,
                :class:`MalformedReply`, :class:`RequestRejected`).
        """
        value, _ = self._call("POST", "/emulator/faults", faults)
        return _mapping(value, "/emulator/faults")


REQUEST_TIMEOUTS = 4  # a whole request is cut off after this many socket timeouts


def _shut(conn: http.client.HTTPConnection, aborted: threading.Event) -> None:
    """The watchdog of one request: shut its socket, so that a blocked read returns."""
    aborted.set()
    sock = conn.sock
    if sock is not None:
        try:
            sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass


class _Connection:
    """One keep-alive HTTP connection to one host:port, reopened when it drops."""

    def __init__(self, url: str, timeout: float, port: int | None) -> None:
        parts = urlsplit(url)
        if parts.scheme not in ("http", "https") or not parts.hostname:
            raise ValueError(f"expected an http:// or https:// URL, got {url!r}")
        self.https = parts.scheme == "https"
        self.host = parts.hostname
        default_port = 443 if self.https else 80
        self.port = port if port is not None else (parts.port or default_port)
        self.prefix = parts.path.rstrip("/")
        self.timeout = timeout
        self._conn: http.client.HTTPConnection | None = None

    def close(self) -> None:
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    def _open(self) -> http.client.HTTPConnection:
        if self._conn is None:
            cls = http.client.HTTPSConnection if self.https else http.client.HTTPConnection
            self._conn = cls(self.host, self.port, timeout=self.timeout)
        return self._conn

    def request(self, method: str, path: str, body: bytes | None) -> bytes:
        """The reply body of one request; retried once if a reused connection was dropped."""
        headers = {"Connection": "keep-alive", "Accept": "application/json"}
        if body is not None:
            headers["Content-Type"] = "application/json"
        where = f"{method} {self.host}:{self.port}{path}"
        limit = REQUEST_TIMEOUTS * self.timeout
        for attempt in range(2):
            conn = self._open()
            reused = conn.sock is not None
            aborted = threading.Event()
            # the socket timeout bounds each read; this bounds the whole request (a reply
            # that drips in a byte at a time): the socket is shut, the read returns
            watchdog = threading.Timer(limit, _shut, (conn, aborted))
            watchdog.daemon = True
            watchdog.start()
            error: Exception | None = None
            try:
                conn.request(method, self.prefix + path, body, headers)
                response = conn.getresponse()
                data = response.read(MAX_REPLY_BYTES + 1)
            except (OSError, http.client.HTTPException) as exc:
                error = exc
            finally:
                watchdog.cancel()
            if aborted.is_set() or isinstance(error, TimeoutError):
                self.close()
                waited = (f"{limit:g} s (no whole reply)" if aborted.is_set()
                          else f"{self.timeout} s")
                raise RobotUnreachable(f"{where}: timed out after {waited}",
                                       timed_out=True) from error
            if isinstance(error, OSError):  # refused, reset, closed without a reply
                self.close()
                if reused and attempt == 0:
                    logger.info("%s: %s on a reused connection: retrying on a fresh one", where,
                                error or type(error).__name__)
                    continue
                raise RobotUnreachable(f"{where}: {error or type(error).__name__}") from error
            if error is not None:  # not HTTP at all
                self.close()
                raise MalformedReply(f"{where}: bad HTTP reply: {error!r}") from error
            if len(data) > MAX_REPLY_BYTES:
                self.close()
                raise MalformedReply(f"{where}: reply longer than {MAX_REPLY_BYTES} bytes")
            if response.length:  # its Content-Length promised more than came before EOF
                self.close()
                raise MalformedReply(f"{where}: reply cut short: {len(data)} bytes, "
                                     f"{response.length} missing")
            if response.will_close:
                self.close()
            if not 200 <= response.status < 300:
                text = data[:200].decode("utf-8", "replace")
                raise RequestRejected(response.status, f"{where}: {text}")
            return data
        raise AssertionError("unreachable")  # the loop returns or raises
