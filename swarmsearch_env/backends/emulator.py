"""A Robotino emulator: the REST interface of real Robotinos, served over HTTP from the model.

It stands in for the real robots of a mixed swarm so that the real-robot path
(:class:`~swarmsearch_env.backends.proxy.RealRobotProxy` and
:class:`~swarmsearch_env.backends.rest.RobotinoClient`) runs across a real
process and network boundary without a lab, and so that a lab's own Robotino
scripts and ROS nodes run against it with nothing changed but the address.
Each emulated robot gets its own HTTP server (one port each,
``http.server.ThreadingHTTPServer``, HTTP/1.1 keep-alive) serving the interface
of the Robotino firmware (REST_API.md; the paths of the Robotino wiki's "Rest
api" page, wiki.openrobotino.org/Rest_api). Every path takes an optional query
(``?sid=NAME`` names the client session; it is accepted and not used);
``POST`` and ``PUT`` both set:

================================  =========  =================================================
``/data/omnidrive``               POST, PUT  ``[vx, vy, omega]`` body frame, m/s, rad/s
``/data/odometry``                GET        ``[x, y, phi, vx, vy, omega, seq]`` (wiki)
``/data/distancesensorarray``     GET        9 numbers (metres, or volts if configured)
``/data/bumper``                  GET        ``{"value": bool}`` (wiki)
``/data/powermanagement``         GET        ``{"voltage", "current", "ext_power",
                                             "num_chargers", "batteryType", "batteryLow",
                                             "batteryLowShutdownCounter"}``
``/data/charger0``, ``charger1``  GET        ``{"chargerNumber", "time", "batteryVoltage",
                                             "chargingCurrent", "bat1temp", "bat2temp",
                                             "state_number", "state", "version"}``
``/data/festoolcharger``          GET        no Festool pack (keys assumed, see below)
``/data/poweroutputcurrent``      GET        ``{"current": A}`` (wiki)
``/data/analoginputarray``        GET        8 numbers, V (wiki)
``/data/digitalinputarray``       GET        8 booleans (wiki)
``/data/digitaloutputstatus``     GET        8 booleans (wiki)
``/data/relaystatus``             GET        2 booleans (wiki)
``/data/digitaloutput``           POST, PUT  ``{"num": 0..7, "val": bool}``
``/data/digitaloutputarray``      POST, PUT  8 booleans
``/data/relay``                   POST, PUT  ``{"num": 0..1, "val": bool}``
``/data/relayarray``              POST, PUT  2 booleans
``/data/poweroutput``             POST, PUT  ``{"value": -100..100}`` (% of the battery)
``/data/controllerinfo``          GET        ``{"TYPE", "payload": {"hardware", "software"}}``
``/data/services``                GET        ``[{"name", "_children": [{"id", "name",
                                             "activation", "active", "load", "sub"}]}]``
``/data/servicestatus/NAME``      GET        text lines (404 for a service it has not)
``/data/imageversion``            GET        ``{"version": ..}``
``/data/scan0``                   GET        ``{"seq", "stamp", "angle_min", "angle_max",
                                             "angle_increment", "time_increment",
                                             "scan_time", "range_min", "range_max",
                                             "ranges", "intensities"}`` (wiki)
``/cam0``                         GET        ``image/jpeg``: what the camera sees (wiki)
``/sensorimage``                  GET        ``image/png``: IR rays and bumper (wiki)
``/data/pose``                    GET        localisation pose (on a real robot: port 8154;
                                             here on the robot's own port)
================================  =========  =================================================

Where the formats come from: the paths, the I/O arrays, bumper, odometry, power output
current and the scan's keys from the wiki; the keys of ``/data/powermanagement`` and
``/data/charger0|1``, the shape of ``/data/controllerinfo`` and ``/data/services`` from
the ROS 2 package ROS2_Robotino (nodes that read a real robot); the set bodies of the
digital outputs, relays and power output from ROS2_Robotino's io_node and a lab's OPC UA
bridge, which also reads ``imageversion`` and ``controllerinfo``; a fleet adapter's notes of
a real robot (Robotino OS 4.20.9) confirm 8 analog inputs, 8 and 2 booleans, the service
status as a list of text records, and a scan with 0 for beams without return. Assumed, and
configurable (:class:`EmulatorConfig`, :class:`~.firmware.FirmwareInfo`): ``"current"``
and the key names of ``/data/powermanagement`` beyond those read (``power_keys`` renames
them), the charger's state strings and version, the shutdown counter's meaning (s left), the
``/data/festoolcharger`` keys (the firmware's festoolChargerInfo message; a real lead-acid
robot was seen to answer it with an empty body), TYPE's value, the service status lines, the
scan's ``stamp`` unit (s) and the intensities (0). The I/O (:mod:`.firmware`) is a settable
state: outputs and relays as clients set them, the inputs as ``/emulator/io`` sets them; the
power output's current is the robot's drive motor type in steady state. A bad body is a
400 and an unknown path (or service) a 404, with a JSON ``{"error": ..}``.

The battery (:mod:`swarmsearch_env.battery`, figures and why there): 2 x 12 V lead-acid,
4 Ah assumed, discharged by the drive model's electrical energy plus the electronics (24 W)
and the power output; the voltage falls from 24.5 V, ``batteryLow`` rises below 22.0 V and
the counter then counts 60 s down to the shutdown (at once below 21.0 V, 10.5 V per block).
A robot that shut down stops driving and answers nothing but the ``/emulator/*`` endpoints
(its connections are closed, as a robot that is off answers nothing) until a reset
(lockstep) or a restart of the emulator.

and the emulator's own endpoints (a real robot has none of them):

- ``POST /emulator/step {"steps": n}``: lockstep mode only; advance n control
  periods (of the whole emulated fleet, whichever port is asked; n <= 100, so
  that one request holds the world, and with it every robot's replies, for
  tens of milliseconds, not seconds) and reply ``{"time": sim time in s,
  "steps": total steps}``;
- ``GET /emulator/truth``: the true arena pose ``x, y, phi`` and global velocity
  ``vx, vy, omega`` with the sim ``time``;
- ``GET|POST /emulator/faults``: faults of this robot's interface, JSON
  ``{"latency": s, "jitter": s, "drop": p, "malformed": p, "silent": bool}``
  (a POST changes the keys it gives and replies with all of them). They act on
  the robot's own endpoints only (``/data/*``, ``/cam0``, ``/sensorimage``), so that a
  test can always lift them again: latency plus a
  uniform 0..jitter delay before the reply; with probability ``drop`` the
  connection closes without a reply; with probability ``malformed`` the reply is
  truncated JSON; ``silent`` holds every request unanswered;
- ``POST /emulator/reset {"seed": n}``: lockstep only; put the whole emulated
  fleet (whichever port is asked) back to its start: sim time and steps 0,
  every robot at rest at its scenario start pose, odometry (0, 0, 0) and
  ``seq`` 0, no command held, batteries full, I/O off, the sensor, odometry,
  laser and fault noise reseeded with ``n`` (default: the emulator's
  ``--seed``); the interface faults stay
  as set. Replies ``{"time": 0.0, "steps": 0, "robots": [names]}``. Resetting
  twice gives the same state as once, so an env resets through every robot's
  port at the start of each episode (``proxy_mode="lockstep"``), and a second
  run against a running emulator starts where the first one did;
- ``POST /emulator/pause {"paused": bool}``: real-time mode stops stepping
  (odometry ``seq`` stops counting) while the watchdog clock runs on;
- ``POST /emulator/odometry/reset {"x": m, "y": m, "phi": rad}`` (keys optional);
- ``GET|POST /emulator/io {"analog": [8 numbers, 0..10 V], "digital": [8 bools]}``
  (keys optional): what the lab's wiring puts on the robot's inputs;
- ``GET|POST /emulator/battery {"state_of_charge": 0..1}``: the battery model's state
  (charge, open-circuit and terminal voltage, current, J drawn, low, counter, shut
  down); a POST sets the charge (e.g. to start a run nearly empty).

The model is the project's own: one :class:`~swarmsearch_env.world.World`
built from the scenario's arena and obstacles with only the emulated robots in
it (the lab has the real obstacles; the swarm's simulated robots are not
physically there). Each robot's drive is its scenario preset and params, with
overrides on top (``params``, ``--params [ROBOT=]FILE``: the format of a
scenario robot's ``params``, e.g. a ``swarmsearch calibrate`` result), so that
an emulated robot can move unlike the simulated default (another mass, friction,
controller, a command delay). Odometry is integrated from the wheel encoder speeds, so
wheel slip shows up as odometry error, plus a configurable scale error, drift
and noise (:class:`OdometryNoise`); like a real Robotino's it starts at
(0, 0, 0) at the robot's start pose (the odometry frame) and ``seq`` counts one
per update: one per control period, or ``odometry_rate`` updates a second
(``--odometry-rate``; the reply holds still between updates, and counts up by
several when several fall in one period); its seventh value can be a
timestamp instead (``--odometry-counter timestamp-ms|timestamp-s``: the
simulated time in lockstep, the Unix time in real time), which the proxy reads
too. IR distances come from :class:`~swarmsearch_env.sensors.IRSensors` with
noise; the laser scan (``/data/scan0``) from
:class:`~swarmsearch_env.sensors.LaserScanner` with the scenario's ``laser``
(or the Hokuyo URG-04LX) and its noise; the camera picture (``/cam0``,
:mod:`.camera`) is a simple rendering of what lies ahead of the robot. The
command watchdog stops the drive (zero command) when no omnidrive command came
for 0.2 s.

Modes: real time (a background thread steps the world every control period of
the wall clock; the watchdog counts wall time) and lockstep (the world moves
only on ``/emulator/step``; the watchdog counts simulated time).

Security: the servers bind 127.0.0.1 unless a ``host`` is given explicitly
(IPv4 only); request bodies are limited to 4 KiB (413), parsed as JSON only
(400 otherwise, also for numbers too large for a float and nesting too deep),
unknown paths give 404, wrong methods 405 (a method name HTTP does not define
501); every reply is JSON. Once a request's first byte has come, its request
line, headers and body must arrive within 2 s, or the connection is closed (a
client that drips bytes cannot hold a thread); an idle keep-alive connection is
closed after 10 s. The listen backlog takes 256 connections at once.

Logging: the logger ``swarmsearch_env.backends.emulator`` gets every request
(DEBUG), requests the server cuts off (INFO) and errors in a handler (ERROR,
with the traceback; the client gets a 500 JSON reply); ``--log-level`` sets the level.

Command line (prints ``robot_1 http://127.0.0.1:8081`` per robot when ready)::

    python -m swarmsearch_env.backends.emulator --scenario paper-interaction-4 \\
        --robots robot_1,robot_3 --base-port 8081 [--lockstep] [--host H] [--log-level L] \\
        [--params robot_1=drive.yaml]

(``swarmsearch emulate`` takes the same options.) Robot k listens on ``--base-port`` + k
(``--port`` is the same option).

A lab's script against the emulator, on port 80 as on a robot. A Robotino script talks to
``http://IP/data/...`` on port 80; serve one robot there and change nothing in the script
but the address (``IP = "127.0.0.1"``)::

    swarmsearch emulate --scenario paper-arena --robots robot_1 --port 80

Only root may bind a port below 1024. As another user, one of:

- run it as root with the environment's own python::

      sudo "$(command -v python)" -m swarmsearch_env.cli emulate --scenario paper-arena \\
          --robots robot_1 --port 80

- or let that python bind low ports (once; every program it runs may then do so; undo
  with ``sudo setcap -r`` on the same file)::

      sudo setcap cap_net_bind_service=+ep "$(readlink -f "$(command -v python)")"

  (``readlink -f``: the real binary, not a virtual environment's symlink to it);
- or serve on a port above 1024 and put it in the script's address, the only change:
  ``--port 8080`` and ``IP = "127.0.0.1:8080"`` (``"http://" + IP + "/data/odometry"``
  then reaches it);
- or keep the script's port 80 and redirect it on this machine: ``--port 8080`` and::

      sudo iptables -t nat -A OUTPUT -o lo -p tcp --dport 80 -j REDIRECT --to-ports 8080

  (``-D`` instead of ``-A`` removes the rule again).

A script that must keep even its robot's address (say 192.168.0.1): give this machine that
address on the loopback interface and serve there (``sudo ip addr add 192.168.0.1/32 dev
lo``, then ``--host 192.168.0.1 --port 80``; the emulator warns that it serves beyond
127.0.0.1, and ``sudo ip addr del 192.168.0.1/32 dev lo`` undoes it).
"""

from __future__ import annotations

import argparse
import collections
import errno
import io
import ipaddress
import json
import logging
import math
import os
import queue
import random
import signal
import socket
import socketserver
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlsplit

import numpy as np

from ..battery import AMPERE_HOUR, Battery, BatteryParams
from ..logs import LOG_LEVELS, configure_logging
from ..robotino import wheel_speeds_to_body
from ..scenario import Scenario, check_robot_params, get_scenario, load_robot_params
from ..sensors import IRSensors, IRSpec, LaserScanner, LaserSpec, StaticGeometry, distance_to_volts
from ..world import World
from .camera import Camera, CameraSpec, encode, sensor_image
from .firmware import SERVICE_NAME, FirmwareInfo, IOBank, power_output_current

__all__ = [
    "EmulatedFleet",
    "Emulator",
    "EmulatorConfig",
    "EmulatorProcess",
    "Faults",
    "ODOMETRY_COUNTERS",
    "OdometryNoise",
    "POWER_KEYS",
    "bind_error_help",
    "main",
    "run_emulator",
]

MAX_BODY_BYTES = 4096  # request bodies are tiny JSON documents
# one /emulator/step holds the world's lock, so every robot's replies wait for it: 100
# steps take about 25 ms, well inside the 0.25 s request timeout of a proxy in real time
MAX_STEPS_PER_REQUEST = 100
REQUEST_DEADLINE = 2.0  # s for a request's line, headers and body once its first byte came
IDLE_TIMEOUT = 10.0  # s an open connection may wait for its next request
REQUEST_QUEUE_SIZE = 256  # listen backlog: 200 clients connecting at once get no SYN retry
_MOVING_WHEEL_SPEED = 1e-3  # rad/s; below it a wheel counts as standing (no odometry drift)

# by name: run as ``python -m``, this module's __name__ is "__main__"
logger = logging.getLogger("swarmsearch_env.backends.emulator")


def _wrap(phi: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (phi + np.pi) % (2.0 * np.pi) - np.pi


def _finite_or_none(value: object) -> float | None:
    """A JSON number as a finite float, or None (booleans, non-numbers, inf, NaN, and
    integers too large for a float, which JSON allows)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        number = float(value)
    except OverflowError:
        return None
    return number if math.isfinite(number) else None


@dataclass(frozen=True)
class OdometryNoise:
    """How the emulated odometry departs from the wheel encoders' exact integral."""

    scale_error: float = 0.0  # fractional error of the linear speeds (a wheel radius error)
    relative_noise: float = 0.01  # std of a per-update multiplicative noise on vx, vy, omega
    yaw_drift: float = 0.0  # rad/s added to omega while the wheels turn

    def __post_init__(self) -> None:
        for f in fields(self):
            if not math.isfinite(getattr(self, f.name)):
                raise ValueError(f"OdometryNoise.{f.name} must be finite")
        if self.relative_noise < 0 or self.scale_error <= -1:
            raise ValueError("OdometryNoise needs relative_noise >= 0 and scale_error > -1")


ODOMETRY_COUNTERS = ("sequence", "timestamp-ms", "timestamp-s")
# the keys of /data/powermanagement: those a ROS 2 node written against real robots reads
# (ROS2_Robotino's power_node) and "current" (the wiki: "voltage and system current")
POWER_KEYS = ("voltage", "current", "ext_power", "num_chargers", "batteryType", "batteryLow",
              "batteryLowShutdownCounter")
_LASER_STREAM = 0x4C41  # seeds the laser noise apart from the IR, pose and odometry noise


@dataclass(frozen=True)
class EmulatorConfig:
    """Sensor, odometry and firmware figures of the emulated robots.

    ``odometry_rate`` (Hz; None: one update per control period) is how often the firmware
    updates ``/data/odometry``; between updates the reply holds still. Its seventh value is
    ``odometry_counter``: "sequence" (counts one per update, REST_API.md), "timestamp-ms" (an
    integer: ms on the emulator's clock) or "timestamp-s" (seconds, a float); the clock is
    the simulated time in lockstep and the Unix time in real time. ``power_keys`` renames
    keys of ``/data/powermanagement`` (e.g. ``{"ext_power": "extPower"}``) for a client that
    expects other names than those confirmed (POWER_KEYS). ``laser`` None: the scenario's
    laser, or LaserSpec(). ``scan_no_return`` is what ``/data/scan0`` gives for a beam
    without return (0, as a real Robotino's scan does).
    """

    odometry: OdometryNoise = OdometryNoise()
    ir_noise_volts: float = 0.01  # V, std of the IR sensor noise (analog sensor)
    pose_noise: tuple[float, float] = (0.005, 0.005)  # std of /data/pose: m (x, y), rad (phi)
    distance_units: str = "metres"  # what /data/distancesensorarray serves: metres or volts
    watchdog: float = 0.2  # s without an omnidrive command after which the drive stops
    odometry_rate: float | None = None  # Hz; None: once per control period
    odometry_counter: str = "sequence"  # the seventh value: one of ODOMETRY_COUNTERS
    battery: BatteryParams = BatteryParams()
    power_keys: Mapping[str, str] = field(default_factory=dict)  # renames of POWER_KEYS
    power_output_load: float = 0.0  # N m on the power output's motor (0: running free)
    laser: LaserSpec | None = None
    scan_no_return: float = 0.0  # m served for a beam without return
    camera: CameraSpec = CameraSpec()
    firmware: FirmwareInfo = FirmwareInfo()

    def __post_init__(self) -> None:
        if self.distance_units not in ("metres", "volts"):
            raise ValueError(f"distance_units must be metres or volts: {self.distance_units!r}")
        if self.odometry_counter not in ODOMETRY_COUNTERS:
            raise ValueError(f"odometry_counter must be one of {', '.join(ODOMETRY_COUNTERS)}: "
                             f"{self.odometry_counter!r}")
        numbers = (self.ir_noise_volts, *self.pose_noise, self.watchdog,
                   self.power_output_load, self.scan_no_return)
        if len(self.pose_noise) != 2 or not all(math.isfinite(v) and v >= 0 for v in numbers):
            raise ValueError("EmulatorConfig figures must be finite and >= 0")
        rate = self.odometry_rate
        if rate is not None and not (math.isfinite(rate) and 0 < rate <= 1000):
            raise ValueError(f"odometry_rate must be in (0, 1000] Hz or None, got {rate!r}")
        unknown = sorted(set(self.power_keys) - set(POWER_KEYS))
        if unknown or not all(isinstance(v, str) and v for v in self.power_keys.values()):
            raise ValueError(f"power_keys renames keys of {list(POWER_KEYS)} to non-empty "
                             f"names, got {dict(self.power_keys)}")


@dataclass(frozen=True)
class Faults:
    """Faults of one robot's interface (see the module docstring)."""

    latency: float = 0.0  # s, added before every reply
    jitter: float = 0.0  # s, plus a uniform random 0..jitter
    drop: float = 0.0  # probability that a request is answered by closing the connection
    malformed: float = 0.0  # probability that a reply is truncated JSON
    silent: bool = False  # hold every request unanswered

    def updated(self, changes: object) -> Faults:
        """A copy with the keys of a JSON object changed; ValueError names a bad key or value.

        Args:
            changes: the JSON body of ``POST /emulator/faults``: some of the fields
                (latency and jitter s, 0..60; drop and malformed probabilities, 0..1;
                silent a bool).

        Returns:
            The new Faults.

        Raises:
            ValueError: for a body that is not an object, an unknown key or a bad value.
        """
        if not isinstance(changes, dict):
            raise ValueError("faults must be a JSON object")
        known = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise ValueError(f"unknown fault(s) {unknown}; known: {sorted(known)}")
        checked: dict[str, float | bool] = {}
        for key, value in changes.items():
            if key == "silent":
                if not isinstance(value, bool):
                    raise ValueError("silent must be true or false")
                checked[key] = value
                continue
            number = _finite_or_none(value)
            if number is None or number < 0:
                raise ValueError(f"{key} must be a finite number >= 0")
            value = number
            if key in ("drop", "malformed") and value > 1:
                raise ValueError(f"{key} is a probability in [0, 1]")
            if key in ("latency", "jitter") and value > 60:
                raise ValueError(f"{key} must be at most 60 s")
            checked[key] = value
        return replace(self, **checked)


class EmulatedFleet:
    """The emulated robots' model: a World of these robots, their odometry and sensors.

    Thread-safe: every method that reads or changes the state takes the fleet's
    lock. Replies are plain Python values ready for JSON. Sensor readings are
    computed once per step (so that they do not depend on how often they are
    asked for).
    """

    def __init__(
        self,
        scenario: Scenario,
        robots: Sequence[str],
        *,
        config: EmulatorConfig | None = None,
        seed: int = 0,
        lockstep: bool = False,
        params: Mapping[str, Mapping[str, Any]] | None = None,
    ) -> None:
        """Build the emulated robots' World from the scenario, at their start.

        Args:
            scenario: the scenario whose arena, obstacles and robots are emulated.
            robots: the names of the scenario's robots to emulate (distinct, at least one);
                they are simulated here whatever their kind in the swarm.
            config: the sensor, odometry and firmware figures (default: ``EmulatorConfig()``).
            seed: the seed of the sensor, odometry and laser noise.
            lockstep: the world moves only on :meth:`step` and the watchdog counts simulated
                time (else wall time).
            params: robot name -> RobotinoParams overrides on top of the scenario's params
                (the format of a scenario robot's ``params``).

        Raises:
            ValueError: for robots that are not distinct names of the scenario's robots, or
                overrides of robots not emulated here or that are not valid parameters.
        """
        specs = {r.name: r for r in scenario.robots}
        unknown = [name for name in robots if name not in specs]
        if unknown or not robots or len(set(robots)) != len(robots):
            raise ValueError(
                f"robots to emulate must be distinct robot names of scenario {scenario.name!r} "
                f"({', '.join(sorted(specs))}), got {list(robots)}"
            )
        overrides = dict(params or {})
        strangers = sorted(set(overrides) - set(robots))
        if strangers:
            raise ValueError(f"parameter overrides for {strangers}, which are not emulated here "
                             f"({', '.join(robots)})")
        for name, values in overrides.items():
            check_robot_params(values, specs[name].preset, f"params of {name}")
        # the emulated robots are physically simulated here, whatever their kind in the swarm
        chosen = tuple(replace(specs[name], kind="sim",
                               params={**specs[name].params, **overrides.get(name, {})})
                       for name in robots)
        own = replace(scenario, robots=chosen, faults=())
        # the first World.step may load a compiled kernel (about a second): take that hit
        # on a scratch world now, not under the lock while clients wait for replies
        World(own).step(np.zeros((len(chosen), 3)))
        self._own = own
        self.names: tuple[str, ...] = tuple(robots)
        self.seed = seed
        self.config = config if config is not None else EmulatorConfig()
        self.lockstep = lockstep
        self.control_dt = float(own.timing.control_dt)
        self.lock = threading.Lock()
        self.ir_spec = IRSpec(noise_std_volts=self.config.ir_noise_volts)
        n = len(chosen)
        self.geometry = StaticGeometry.from_polygons(
            [o.vertices() for o in scenario.obstacles], scenario.arena.bounds()
        )
        self._walls = StaticGeometry.from_polygons([], scenario.arena.bounds())
        self.laser_spec = self.config.laser or scenario.laser or LaserSpec()
        self.laser = LaserScanner(self.laser_spec, n)
        self.battery = Battery(self.config.battery, n)
        self.io = IOBank(n)
        self._camera: Camera | None = None  # built on the first picture asked for
        self.paused = False
        self._start(seed)

    def _start(self, seed: int) -> None:
        """The state at the start (construction and reset; the caller holds the lock)."""
        n = len(self.names)
        self.world = World(self._own)  # a fresh Space: no contact caches survive
        self.params = self.world.params
        self.ir = IRSensors(self.ir_spec, n, mount_radius=self.world.body_radius)
        self.rng = np.random.default_rng(seed)
        self.laser_rng = np.random.default_rng([seed, _LASER_STREAM])
        self.commands = np.zeros((n, 3))
        self.command_time = np.full(n, -np.inf)  # s on the watchdog clock
        self.steps = 0
        self.odometry = np.zeros((n, 3))  # x, y, phi in each robot's odometry frame
        self.odometry_velocity = np.zeros((n, 3))  # body frame, as reported
        self.published = np.zeros((n, 6))  # the odometry as /data/odometry serves it
        self.published_time = 0.0  # s on the emulator's clock of the last odometry update
        self._updates_due = 0.0  # odometry updates owed (odometry_rate), fractional
        self.seq = np.zeros(n, dtype=np.int64)
        self._encoder_velocity = np.zeros((n, 3))  # body velocity from the encoders, last step
        self.scan_seq = 0
        self.battery.reset()
        self.io.reset()
        self.output_current = np.zeros(n)  # A of the power output
        self._t0 = time.monotonic()
        self._sense()

    # ------------------------------------------------------------------ model
    def now(self) -> float:
        """The watchdog clock (s): simulated time in lockstep, wall time in real time.

        Returns:
            s: the simulated time in lockstep, else the wall-clock seconds since the start
            or the last reset.
        """
        if self.lockstep:
            return self.steps * self.control_dt
        return time.monotonic() - self._t0

    def set_command(self, index: int, command: Sequence[float]) -> None:
        """Hold an omnidrive command (body frame), capped at the robot's speed limits.

        Args:
            index: the robot's index in :attr:`names`.
            command: vx, vy (m/s) and omega (rad/s), body frame.
        """
        p = self.params[index]
        vx, vy, omega = (float(v) for v in command)
        speed = math.hypot(vx, vy)
        if speed > p.max_linear_speed:
            vx, vy = vx * p.max_linear_speed / speed, vy * p.max_linear_speed / speed
        omega = min(max(omega, -p.max_angular_speed), p.max_angular_speed)
        with self.lock:
            self.commands[index] = (vx, vy, omega)
            self.command_time[index] = self.now()

    def clock(self) -> float:
        """The emulator's clock of odometry and scan stamps (s): simulated time in lockstep,
        the Unix time in real time.

        Returns:
            s: the simulated time in lockstep, else the Unix time (``time.time()``).
        """
        return self.steps * self.control_dt if self.lockstep else time.time()

    def step(self, steps: int = 1) -> float:
        """Advance ``steps`` control periods; returns the sim time (s).

        Args:
            steps: the number of control periods.

        Returns:
            The simulated time after them, s.
        """
        with self.lock:
            for _ in range(steps):
                alive = self.now() - self.command_time < self.config.watchdog - 1e-9
                alive &= ~self.battery.shut_down  # a robot that shut down does not drive
                energy = self.world.drive_state.energy.copy()
                self.world.step(np.where(alive[:, None], self.commands, 0.0))
                self.steps += 1
                self._discharge(self.world.drive_state.energy - energy)
                self._integrate_odometry()
                self._publish_odometry()
                self._sense()
            return self.world.time

    def reset(self, seed: int | None = None) -> None:
        """Back to the start (see ``POST /emulator/reset``); ``seed`` None: the fleet's own.

        Args:
            seed: the seed the noise restarts from (None: :attr:`seed`).
        """
        with self.lock:
            self._start(self.seed if seed is None else seed)

    def _discharge(self, drive_energy: np.ndarray) -> None:
        """The batteries over the last control period: the drive's electrical energy, the
        power output's motor and the electronics (see :mod:`swarmsearch_env.battery`)."""
        battery, dt = self.battery, self.control_dt
        percent = np.where(battery.shut_down, 0.0, self.io.power_output)
        current = power_output_current(self.params, percent, battery.voltage,
                                       self.config.power_output_load)
        output_power = np.abs(percent) / 100.0 * battery.voltage * np.abs(current)
        drive_power = np.maximum(self.world.drive_state.power, 0.0)
        battery.discharge(drive_energy + output_power * dt, drive_power + output_power, dt)
        self.output_current = np.where(battery.shut_down, 0.0, current)

    def _publish_odometry(self) -> None:
        """The odometry update of the firmware: every control period, or at odometry_rate
        (several updates in one period count the sequence up by as many)."""
        rate = self.config.odometry_rate
        if rate is None:
            updates = 1
        else:
            self._updates_due += rate * self.control_dt
            updates = int(math.floor(self._updates_due + 1e-9))
            self._updates_due -= updates
        if updates:
            self.seq += updates
            self.published = np.concatenate([self.odometry, self.odometry_velocity], axis=1)
            self.published_time = self.clock()

    def _integrate_odometry(self) -> None:
        """Dead reckoning from the wheel encoders over the last control period (trapezoid)."""
        world, cfg, dt = self.world, self.config.odometry, self.control_dt
        wheel_speed = world.drive_state.wheel_speed
        encoder = wheel_speeds_to_body(wheel_speed, world.drive.s_l, world.drive.radius[:, 0])
        gain = 1.0 + self.rng.normal(0.0, cfg.relative_noise, size=encoder.shape)
        gain[:, :2] *= 1.0 + cfg.scale_error
        drift = cfg.yaw_drift * np.any(np.abs(wheel_speed) > _MOVING_WHEEL_SPEED, axis=1)
        mean = 0.5 * (self._encoder_velocity + encoder) * gain
        mean[:, 2] += drift
        self._encoder_velocity = encoder
        self.odometry_velocity = encoder * gain
        self.odometry_velocity[:, 2] += drift
        phi = self.odometry[:, 2]
        dphi = mean[:, 2] * dt
        mid = phi + 0.5 * dphi
        c, s = np.cos(mid), np.sin(mid)
        self.odometry[:, 0] += (c * mean[:, 0] - s * mean[:, 1]) * dt
        self.odometry[:, 1] += (s * mean[:, 0] + c * mean[:, 1]) * dt
        self.odometry[:, 2] = _wrap(phi + dphi)

    def _sense(self) -> None:
        """IR distances, laser scan and localisation pose of the current state, with noise."""
        world = self.world
        distances = self.ir.read(
            world.poses, self.geometry, world.poses[:, :2], world.body_radius, self.rng
        )
        if self.config.distance_units == "volts":
            distances = distance_to_volts(distances, self.ir_spec)
        self.distances = distances
        sxy, sphi = self.config.pose_noise
        pose = world.poses + self.rng.normal(0.0, 1.0, size=world.poses.shape) * (sxy, sxy, sphi)
        pose[:, 2] = _wrap(pose[:, 2])
        self.localisation = pose
        # the laser's noise has its own stream: the IR and pose noise stay as they were
        self.scan = self.laser.scan(world.poses, self.geometry, world.body_radius,
                                    self.laser_rng)
        self.scan_seq += 1
        self.scan_time = self.clock()

    def reset_odometry(self, index: int, pose: Sequence[float]) -> None:
        """Set a robot's odometry pose (x, y, phi).

        Args:
            index: the robot's index in :attr:`names`.
            pose: x, y (m) and phi (rad, wrapped to [-pi, pi)) in the odometry frame.
        """
        with self.lock:
            self.odometry[index] = pose
            self.odometry[index, 2] = _wrap(self.odometry[index, 2])
            self.published[index, :3] = self.odometry[index]

    # ------------------------------------------------------------------ replies
    def odometry_reply(self, index: int) -> list[float | int]:
        """``[x, y, phi, vx, vy, omega, counter]`` as of the last odometry update.

        Args:
            index: the robot's index in :attr:`names`.

        Returns:
            ``/data/odometry``: pose in the odometry frame (m, rad), velocity in the body
            frame (m/s, rad/s), and the counter ``config.odometry_counter`` says (an int
            sequence number, an int of ms or a float of s).
        """
        with self.lock:
            counter = self.config.odometry_counter
            if counter == "sequence":
                last: float | int = int(self.seq[index])
            elif counter == "timestamp-ms":
                last = int(round(self.published_time * 1000.0))
            else:
                last = float(self.published_time)
            return [*self.published[index].tolist(), last]

    def distances_reply(self, index: int) -> list[float]:
        """``/data/distancesensorarray``: the robot's 9 IR readings of the last step.

        Args:
            index: the robot's index in :attr:`names`.

        Returns:
            9 numbers: m, or V if ``config.distance_units`` is "volts".
        """
        with self.lock:
            return [float(v) for v in self.distances[index]]

    def bumper_reply(self, index: int) -> dict[str, bool]:
        """``/data/bumper``: whether the robot's bumper is pressed.

        Args:
            index: the robot's index in :attr:`names`.

        Returns:
            ``{"value": bool}``.
        """
        with self.lock:
            return {"value": bool(self.world.bumper[index])}

    def shut_down(self, index: int) -> bool:
        """True once the robot's firmware shut it down (battery empty).

        Args:
            index: the robot's index in :attr:`names`.

        Returns:
            Whether the robot shut down.
        """
        with self.lock:
            return bool(self.battery.shut_down[index])

    def power_reply(self, index: int) -> dict[str, Any]:
        """``/data/powermanagement``: the battery's terminal voltage (V), the system current
        (A), no external power, two chargers, the battery type, ``batteryLow`` and the shutdown
        counter (s left once low, else 0). Keys: POWER_KEYS, renamed by ``power_keys``.

        Args:
            index: the robot's index in :attr:`names`.

        Returns:
            The reply object.
        """
        with self.lock:
            b = self.battery
            values = {
                "voltage": float(b.voltage[index]),
                "current": float(b.current[index]),
                "ext_power": False,
                "num_chargers": 2,
                "batteryType": self.config.battery.battery_type,
                "batteryLow": bool(b.low[index]),
                "batteryLowShutdownCounter": int(math.ceil(b.shutdown_counter[index])),
            }
            keys = self.config.power_keys
            return {keys.get(key, key): value for key, value in values.items()}

    def charger_reply(self, index: int, number: int) -> dict[str, Any]:
        """``/data/charger0|1``: keys as ROS2_Robotino's power_node reads them; on battery,
        not charging (state strings and version assumed, FirmwareInfo).

        Args:
            index: the robot's index in :attr:`names`.
            number: the charger, 0 or 1 (its ``chargerNumber``).

        Returns:
            The reply object (``time`` in whole s of sim time, ``batteryVoltage`` V,
            ``chargingCurrent`` A, the temperatures deg C).
        """
        firmware = self.config.firmware
        with self.lock:
            return {"chargerNumber": number, "time": int(self.steps * self.control_dt),
                    "batteryVoltage": float(self.battery.voltage[index]),
                    "chargingCurrent": 0.0, "bat1temp": firmware.battery_temperature,
                    "bat2temp": firmware.battery_temperature,
                    "state_number": firmware.charger_state_number,
                    "state": firmware.charger_state, "version": firmware.charger_version}

    def festool_reply(self, index: int) -> dict[str, Any]:
        """``/data/festoolcharger``: no Festool Li-ion pack in a lead-acid robot. The keys are
        those of the firmware's festoolChargerInfo message (its REST form is unconfirmed).

        Args:
            index: the robot's index in :attr:`names` (the reply is the same for all).

        Returns:
            The reply object (``time`` in whole s of sim time).
        """
        with self.lock:
            return {"time": int(self.steps * self.control_dt), "loadingAccu": -1,
                    "accuConnected": [False, False], "externalPower": False,
                    "chargerConnected": False, "voltages": [0.0, 0.0], "capacities": [0, 0],
                    "message": "no Festool battery: this robot runs on lead-acid batteries"}

    def battery_reply(self, index: int) -> dict[str, Any]:
        """``/emulator/battery``: the model's state (emulator only).

        Args:
            index: the robot's index in :attr:`names`.

        Returns:
            ``{"state_of_charge": 0..1, "open_circuit_voltage": V, "voltage": V,
            "current": A, "drawn": J, "low": bool, "shutdown_counter": s,
            "shut_down": bool}``.
        """
        with self.lock:
            b = self.battery
            return {"state_of_charge": float(b.state_of_charge[index]),
                    "open_circuit_voltage": float(b.open_circuit_voltage()[index]),
                    "voltage": float(b.voltage[index]), "current": float(b.current[index]),
                    "drawn": float(b.drawn[index]), "low": bool(b.low[index]),
                    "shutdown_counter": float(b.shutdown_counter[index]),
                    "shut_down": bool(b.shut_down[index])}

    def set_state_of_charge(self, index: int, soc: float) -> None:
        """Set a battery's charge (emulator only), e.g. to start a run nearly empty.

        Args:
            index: the robot's index in :attr:`names`.
            soc: the state of charge, 1 full, 0 empty (the endpoint takes 0..1).
        """
        with self.lock:
            self.battery.drawn[index] = (1.0 - soc) * self.battery.params.energy

    def io_reply(self, index: int, what: str) -> list:
        """The I/O arrays of ``/data/analoginputarray`` and the like.

        Args:
            index: the robot's index in :attr:`names`.
            what: "analog" (inputs), "digital" (inputs), "outputs" (digital) or "relays".

        Returns:
            The array: 8 numbers (V) for "analog", else booleans (8, or 2 relays).
        """
        with self.lock:
            io = self.io
            array = {"analog": io.analog_inputs, "digital": io.digital_inputs,
                     "outputs": io.digital_outputs, "relays": io.relays}[what]
            return array[index].tolist()

    def set_io(self, index: int, setter: str, *args: object) -> None:
        """Call an IOBank setter under the lock; ValueError (a 400) for a bad body.

        Args:
            index: the robot's index in :attr:`names`.
            setter: the name of the :class:`~.firmware.IOBank` method ("set_one", "set_all",
                "set_power_output" or "set_inputs").
            *args: that method's arguments after the index (e.g. the kind and the body).

        Raises:
            ValueError: the setter's, for a body it refuses.
        """
        with self.lock:
            getattr(self.io, setter)(index, *args)

    def inputs_reply(self, index: int) -> dict[str, list]:
        """``/emulator/io``: what is on the robot's inputs.

        Args:
            index: the robot's index in :attr:`names`.

        Returns:
            ``{"analog": [8 numbers, V], "digital": [8 bools]}``.
        """
        with self.lock:
            return self.io.inputs_reply(index)

    def output_current_reply(self, index: int) -> dict[str, float]:
        """``/data/poweroutputcurrent``: the power output's current over the last step.

        Args:
            index: the robot's index in :attr:`names`.

        Returns:
            ``{"current": A}`` (0 once the robot shut down).
        """
        with self.lock:
            return {"current": float(self.output_current[index])}

    def scan_reply(self, index: int) -> dict[str, Any]:
        """``/data/scan0`` (the wiki's keys): the last scan, ranges in m (4 decimals), the
        beams without return as ``scan_no_return``; intensities 0 (no reflectivity model);
        ``stamp`` in s on the emulator's clock; ``angle_max`` the last beam's angle.

        Args:
            index: the robot's index in :attr:`names`.

        Returns:
            The reply object (angles rad, times s, ranges m).
        """
        spec = self.laser_spec
        with self.lock:
            ranges = np.round(self.scan[index], 4)
            ranges[self.scan[index] >= spec.max_range] = self.config.scan_no_return
            n = spec.n_beams
            return {"seq": self.scan_seq, "stamp": self.scan_time,
                    "angle_min": spec.angle_min,
                    "angle_max": spec.angle_min + (n - 1) * spec.resolution,
                    "angle_increment": spec.resolution,
                    "time_increment": spec.scan_time * spec.resolution / (2.0 * math.pi),
                    "scan_time": spec.scan_time, "range_min": spec.min_range,
                    "range_max": spec.max_range, "ranges": ranges.tolist(),
                    "intensities": [0.0] * n}

    def camera_image(self, index: int) -> bytes:
        """``/cam0``: JPEG of what the robot's camera sees (a simple rendering).

        Args:
            index: the robot's index in :attr:`names`.

        Returns:
            The JPEG file's bytes (``config.camera`` gives its size and quality).
        """
        with self.lock:
            if self._camera is None:
                self._camera = Camera(self.config.camera, len(self.names), self.geometry,
                                      self._walls)
            frame = self._camera.frame(index, self.world.poses, self.world.body_radius)
        return encode(frame, "jpeg", self.config.camera.quality)

    def sensor_image(self, index: int) -> bytes:
        """``/sensorimage``: PNG of the IR rays and the bumper.

        Args:
            index: the robot's index in :attr:`names`.

        Returns:
            The PNG file's bytes (200 x 200 px; the IR distances without noise).
        """
        with self.lock:
            ir = self.ir.read(self.world.poses, self.geometry, self.world.poses[:, :2],
                              self.world.body_radius)[index]  # without noise: a picture
            bumper = bool(self.world.bumper[index])
            radius = float(self.world.body_radius[index])
        image = sensor_image(ir, self.ir_spec.max_range, bumper, self.ir_spec.spacing, radius)
        return encode(image, "png")

    def pose_reply(self, index: int) -> dict[str, float | int]:
        """``/data/pose``: the localisation pose of the last step (arena frame, with noise).

        Args:
            index: the robot's index in :attr:`names`.

        Returns:
            ``{"x": m, "y": m, "phi": rad, "errx": m, "erry": m, "errphi": rad, "seq": int}``:
            the errors are the configured ``pose_noise`` stds, ``seq`` the steps so far.
        """
        with self.lock:
            x, y, phi = self.localisation[index].tolist()
            sxy, sphi = self.config.pose_noise
            return {"x": x, "y": y, "phi": phi, "errx": sxy, "erry": sxy, "errphi": sphi,
                    "seq": self.steps}

    def truth_reply(self, index: int) -> dict[str, float]:
        """``/emulator/truth``: the robot's true state (emulator only).

        Args:
            index: the robot's index in :attr:`names`.

        Returns:
            ``{"x": m, "y": m, "phi": rad, "vx": m/s, "vy": m/s, "omega": rad/s,
            "time": s}``: arena-frame pose and global velocity, and the sim time.
        """
        with self.lock:
            x, y, phi = self.world.poses[index].tolist()
            vx, vy, omega = self.world.velocities[index].tolist()
            return {"x": x, "y": y, "phi": phi, "vx": vx, "vy": vy, "omega": omega,
                    "time": self.world.time}


# ---------------------------------------------------------------------------- HTTP


class _BadRequest(ValueError):
    """A request body that is JSON but not what the endpoint takes (400)."""


def _reject_constant(name: str) -> float:
    raise ValueError(f"non-finite number {name}")


def _finite_numbers(value: object, n: int, what: str) -> list[float]:
    problem = _BadRequest(f"{what} must be a JSON array of {n} finite numbers")
    if not isinstance(value, list) or len(value) != n:
        raise problem
    numbers = []
    for v in value:
        number = _finite_or_none(v)
        if number is None:
            raise problem
        numbers.append(number)
    return numbers


class _RobotServer(ThreadingHTTPServer):
    """The HTTP server of one emulated robot."""

    daemon_threads = True
    request_queue_size = REQUEST_QUEUE_SIZE

    def __init__(self, address: tuple[str, int], emulator: Emulator, index: int) -> None:
        self.emulator = emulator
        self.fleet = emulator.fleet
        self.index = index
        self.faults = Faults()
        self.reseed(emulator.seed)
        self._connections: set[socket.socket] = set()
        self._handlers: set[threading.Thread] = set()  # threads of connections, maybe ended
        self._connections_lock = threading.Lock()
        super().__init__(address, _Handler)

    def server_bind(self) -> None:
        # HTTPServer.server_bind looks the host name up (getfqdn), which can stall
        socketserver.TCPServer.server_bind(self)
        host, port = self.server_address[:2]
        self.server_name = str(host)
        self.server_port = int(port)

    def reseed(self, seed: int) -> None:
        """Restart the random draws of this robot's interface faults from ``seed``."""
        self.fault_random = random.Random(f"{seed}-{self.index}")

    def chance(self, probability: float) -> bool:
        return probability > 0 and self.fault_random.random() < probability

    def track(self, connection: socket.socket, open_: bool) -> None:
        with self._connections_lock:
            (self._connections.add if open_ else self._connections.discard)(connection)
            if open_:
                self._handlers = {t for t in self._handlers if t.is_alive()}
                self._handlers.add(threading.current_thread())

    def join_handlers(self, timeout: float) -> None:
        """Wait for the threads of the connections (cut by :meth:`drop_connections`) to end."""
        with self._connections_lock:
            handlers = list(self._handlers)
        deadline = time.monotonic() + timeout
        for thread in handlers:
            if thread is not threading.current_thread():
                thread.join(max(0.0, deadline - time.monotonic()))

    def drop_connections(self) -> None:
        """Cut every open keep-alive connection, as a dying robot would."""
        with self._connections_lock:
            for connection in self._connections:
                try:
                    connection.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass

    def handle_error(self, request: Any, client_address: Any) -> None:
        """A connection's handler raised: a client gone is routine, anything else is logged."""
        if not isinstance(sys.exc_info()[1], (ConnectionError, TimeoutError)):
            logger.error("port %d: error serving %s", self.server_port, client_address,
                         exc_info=True)


class _DeadlineReader(io.RawIOBase):
    """The raw reads of one connection: the idle timeout while it waits for a request, and
    one deadline for all of a request (line, headers, body) once its first byte came."""

    def __init__(self, connection: socket.socket) -> None:
        self._connection = connection
        self.deadline: float | None = None  # None: waiting for a request

    def readable(self) -> bool:
        return True

    def readinto(self, buffer: Any) -> int:
        if self.deadline is None:
            self._connection.settimeout(IDLE_TIMEOUT)
        else:
            remaining = self.deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(f"the request took longer than {REQUEST_DEADLINE} s")
            self._connection.settimeout(remaining)
        return self._connection.recv_into(buffer)


@dataclass(frozen=True)
class _Binary:
    """A reply that is not JSON (a picture)."""

    content_type: str
    data: bytes


_Reply = tuple[int, object]
_SET = ("POST", "PUT")  # the firmware takes either for what it sets
SERVICE_STATUS = "/data/servicestatus/"  # + a service name

# path -> (methods, handler method name)
_ROUTES: dict[str, tuple[tuple[str, ...], str]] = {
    "/data/omnidrive": (_SET, "_omnidrive"),
    "/data/odometry": (("GET",), "_odometry"),
    "/data/distancesensorarray": (("GET",), "_distances"),
    "/data/bumper": (("GET",), "_bumper"),
    "/data/powermanagement": (("GET",), "_power"),
    "/data/pose": (("GET",), "_pose"),
    "/data/festoolcharger": (("GET",), "_festool"),
    "/data/charger0": (("GET",), "_charger0"),
    "/data/charger1": (("GET",), "_charger1"),
    "/data/poweroutputcurrent": (("GET",), "_output_current"),
    "/data/analoginputarray": (("GET",), "_analog_inputs"),
    "/data/digitalinputarray": (("GET",), "_digital_inputs"),
    "/data/digitaloutputstatus": (("GET",), "_digital_outputs"),
    "/data/relaystatus": (("GET",), "_relays"),
    "/data/digitaloutput": (_SET, "_set_digital_output"),
    "/data/digitaloutputarray": (_SET, "_set_digital_outputs"),
    "/data/relay": (_SET, "_set_relay"),
    "/data/relayarray": (_SET, "_set_relays"),
    "/data/poweroutput": (_SET, "_set_power_output"),
    "/data/controllerinfo": (("GET",), "_controller_info"),
    "/data/services": (("GET",), "_services"),
    SERVICE_STATUS: (("GET",), "_service_status"),
    "/data/imageversion": (("GET",), "_image_version"),
    "/data/scan0": (("GET",), "_scan"),
    "/cam0": (("GET",), "_camera"),
    "/sensorimage": (("GET",), "_sensor_image"),
    "/emulator/io": (("GET", "POST"), "_inputs"),
    "/emulator/battery": (("GET", "POST"), "_battery"),
    "/emulator/step": (("POST",), "_step"),
    "/emulator/truth": (("GET",), "_truth"),
    "/emulator/faults": (("GET", "POST"), "_faults"),
    "/emulator/reset": (("POST",), "_reset"),
    "/emulator/pause": (("POST",), "_pause"),
    "/emulator/odometry/reset": (("POST",), "_reset_odometry"),
}


class _Handler(BaseHTTPRequestHandler):
    """Requests of one connection to one emulated robot."""

    protocol_version = "HTTP/1.1"  # keep-alive
    server_version = "RobotinoEmulator/1"
    disable_nagle_algorithm = True  # small replies must not wait for delayed ACKs
    timeout = IDLE_TIMEOUT  # s, the socket's timeout while it writes a reply
    server: _RobotServer

    def setup(self) -> None:
        super().setup()
        self.rfile.close()  # reads go through the deadline instead (the socket stays open)
        self._reader = _DeadlineReader(self.connection)
        self.rfile = io.BufferedReader(self._reader)
        self.server.track(self.connection, True)

    def finish(self) -> None:
        self.server.track(self.connection, False)
        super().finish()

    def handle_one_request(self) -> None:
        """One request; its deadline starts with its first byte, not with the idle wait."""
        self._reader.deadline = None
        try:
            started = bool(self.rfile.peek(1))
        except OSError:  # idle for too long, or the client went away
            self.close_connection = True
            return
        if started:
            self._reader.deadline = time.monotonic() + REQUEST_DEADLINE
        super().handle_one_request()

    def log_message(self, format: str, *args: Any) -> None:
        """Every request line, at DEBUG: a 10 Hz client would flood the terminal."""
        logger.debug("port %d: %s " + format, self.server.server_port,
                     self.address_string(), *args)

    def log_error(self, format: str, *args: Any) -> None:
        """What http.server itself refuses or cuts off (bad request line, timeouts)."""
        logger.info("port %d: %s " + format, self.server.server_port,
                    self.address_string(), *args)

    def send_error(self, code: int, message: str | None = None,
                   explain: str | None = None) -> None:
        """Errors that http.server finds itself (bad request line, unknown method, headers
        too long): a JSON reply as every other one, and the connection closed."""
        self.log_error("code %d, message %s", code, message)
        self.close_connection = True
        short = self.responses.get(code, ("error",))[0]
        self._send(code, {"error": message or short})

    def do_GET(self) -> None:
        self._handle("GET")

    def do_POST(self) -> None:
        self._handle("POST")

    def do_PUT(self) -> None:
        self._handle("PUT")

    # the other methods of HTTP get 405 and the Allow header, as a wrong method does
    def do_HEAD(self) -> None:
        self._handle("HEAD")

    def do_DELETE(self) -> None:
        self._handle("DELETE")

    def do_PATCH(self) -> None:
        self._handle("PATCH")

    def do_OPTIONS(self) -> None:
        self._handle("OPTIONS")

    def do_TRACE(self) -> None:
        self._handle("TRACE")

    def do_CONNECT(self) -> None:
        self._handle("CONNECT")

    # ------------------------------------------------------------------ plumbing
    def _handle(self, method: str) -> None:
        if self.server.emulator.stopping.is_set():
            self.close_connection = True
            return
        path = urlsplit(self.path).path  # a query (?sid=NAME, ?stamp=..) is accepted and unused
        is_data = not path.startswith("/emulator/")  # what a real robot serves
        if is_data and self._fleet.shut_down(self._index):  # battery empty: the robot is off
            self.close_connection = True
            return
        route = _ROUTES.get(SERVICE_STATUS if path.startswith(SERVICE_STATUS) else path)
        methods, name = route if route is not None else ((), "")
        if method == "GET" or method not in methods:
            # no body is read here: a connection with one unread cannot be reused
            self.close_connection = self.close_connection or self._has_body()
        if route is None:
            self._send(404, {"error": f"unknown path {path}"})
            return
        if method not in methods:
            self._send(405, {"error": f"{path} takes {', '.join(methods)}"},
                       {"Allow": ", ".join(methods)})
            return
        body = None
        if method != "GET":
            ok, body = self._read_json()
            if not ok:
                return
        if is_data and not self._survive_faults():
            self.close_connection = True
            return
        handler: Callable[[object], _Reply] = getattr(self, name)
        try:
            status, reply = handler(body)
        except _BadRequest as exc:
            status, reply = 400, {"error": str(exc)}
        except Exception as exc:  # a bug here: log it, and still reply (and keep serving)
            logger.exception("port %d: %s %s failed", self.server.server_port, method, path)
            status, reply = 500, {"error": f"internal error: {type(exc).__name__}"}
        self._send(status, reply, malformed=is_data and self.server.chance(
            self.server.faults.malformed))

    def _content_length(self) -> int | None:
        """The declared body length, or None (after a 400/411 reply) if unusable."""
        if self.headers.get("Transfer-Encoding"):
            self.close_connection = True
            self._send(411, {"error": "send a Content-Length, not chunked bodies"})
            return None
        text = self.headers.get("Content-Length", "0")
        try:
            length = int(text)
        except ValueError:
            length = -1
        if length < 0:
            self.close_connection = True
            self._send(400, {"error": f"bad Content-Length {text!r}"})
            return None
        return length

    def _has_body(self) -> bool:
        length = self.headers.get("Content-Length", "0").strip()
        return bool(self.headers.get("Transfer-Encoding")) or length not in ("", "0")

    def _read_json(self) -> tuple[bool, object]:
        """(True, value) for a JSON body; (False, None) after replying 400, 411 or 413."""
        length = self._content_length()
        if length is None:
            return False, None
        if length > MAX_BODY_BYTES:
            self.close_connection = True  # the unread body would be taken for the next request
            self._send(413, {"error": f"body longer than {MAX_BODY_BYTES} bytes"})
            return False, None
        raw = self.rfile.read(length)
        try:
            return True, json.loads(raw.decode("utf-8"), parse_constant=_reject_constant)
        except (UnicodeDecodeError, ValueError, RecursionError):  # RecursionError: "[[[[..."
            self._send(400, {"error": "the body must be JSON (arrays and objects nested "
                                      "at most a few hundred deep)"})
            return False, None

    def _survive_faults(self) -> bool:
        """Apply this robot's faults; False if the request goes unanswered."""
        server, stopping = self.server, self.server.emulator.stopping
        faults = server.faults
        if faults.silent:
            while server.faults.silent and not stopping.wait(0.02):
                pass
            return False
        delay = faults.latency + faults.jitter * server.fault_random.random()
        if delay > 0 and stopping.wait(delay):
            return False
        return not server.chance(faults.drop)

    def _send(self, status: int, reply: object, headers: dict[str, str] | None = None, *,
              malformed: bool = False) -> None:
        if isinstance(reply, _Binary):
            data, content_type = reply.data, reply.content_type
        else:
            data, content_type = json.dumps(reply, allow_nan=False).encode(), "application/json"
        if malformed:
            data = data[: len(data) // 2]  # every reply is an array or object: never valid JSON
        self.connection.settimeout(IDLE_TIMEOUT)  # not the rest of the request's deadline
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(data)))
        for key, value in (headers or {}).items():
            self.send_header(key, value)
        if self.close_connection:
            self.send_header("Connection", "close")
        self.end_headers()
        if self.command != "HEAD":  # a reply to HEAD has the headers only
            self.wfile.write(data)

    # ------------------------------------------------------------------ endpoints
    @property
    def _fleet(self) -> EmulatedFleet:
        return self.server.fleet

    @property
    def _index(self) -> int:
        return self.server.index

    def _omnidrive(self, body: object) -> _Reply:
        self._fleet.set_command(self._index, _finite_numbers(body, 3, "the omnidrive command"))
        return 200, {}

    def _odometry(self, body: object) -> _Reply:
        return 200, self._fleet.odometry_reply(self._index)

    def _distances(self, body: object) -> _Reply:
        return 200, self._fleet.distances_reply(self._index)

    def _bumper(self, body: object) -> _Reply:
        return 200, self._fleet.bumper_reply(self._index)

    def _power(self, body: object) -> _Reply:
        return 200, self._fleet.power_reply(self._index)

    def _pose(self, body: object) -> _Reply:
        return 200, self._fleet.pose_reply(self._index)

    def _festool(self, body: object) -> _Reply:
        return 200, self._fleet.festool_reply(self._index)

    def _charger0(self, body: object) -> _Reply:
        return 200, self._fleet.charger_reply(self._index, 0)

    def _charger1(self, body: object) -> _Reply:
        return 200, self._fleet.charger_reply(self._index, 1)

    def _output_current(self, body: object) -> _Reply:
        return 200, self._fleet.output_current_reply(self._index)

    def _analog_inputs(self, body: object) -> _Reply:
        return 200, self._fleet.io_reply(self._index, "analog")

    def _digital_inputs(self, body: object) -> _Reply:
        return 200, self._fleet.io_reply(self._index, "digital")

    def _digital_outputs(self, body: object) -> _Reply:
        return 200, self._fleet.io_reply(self._index, "outputs")

    def _relays(self, body: object) -> _Reply:
        return 200, self._fleet.io_reply(self._index, "relays")

    def _set_io(self, setter: str, *args: object) -> None:
        """An IOBank setter on this robot; a body it refuses is a 400."""
        try:
            self._fleet.set_io(self._index, setter, *args)
        except ValueError as exc:
            raise _BadRequest(str(exc)) from exc

    def _set_digital_output(self, body: object) -> _Reply:
        self._set_io("set_one", "digitaloutput", body)
        return 200, {}

    def _set_digital_outputs(self, body: object) -> _Reply:
        self._set_io("set_all", "digitaloutputarray", body)
        return 200, {}

    def _set_relay(self, body: object) -> _Reply:
        self._set_io("set_one", "relay", body)
        return 200, {}

    def _set_relays(self, body: object) -> _Reply:
        self._set_io("set_all", "relayarray", body)
        return 200, {}

    def _set_power_output(self, body: object) -> _Reply:
        self._set_io("set_power_output", body)
        return 200, {}

    def _controller_info(self, body: object) -> _Reply:
        firmware = self._fleet.config.firmware
        return 200, {"TYPE": firmware.controller_type,
                     "payload": {"hardware": firmware.hardware, "software": firmware.software}}

    def _image_version(self, body: object) -> _Reply:
        return 200, {"version": self._fleet.config.firmware.image_version}

    def _services(self, body: object) -> _Reply:
        return 200, self._fleet.config.firmware.services_reply()

    def _service_status(self, body: object) -> _Reply:
        name = unquote(urlsplit(self.path).path[len(SERVICE_STATUS):])
        if not SERVICE_NAME.fullmatch(name):
            raise _BadRequest(f"a service name is 1 to 100 of A-Z a-z 0-9 _ . @ -, got {name!r}")
        status = self._fleet.config.firmware.service_status(name)
        if status is None:
            return 404, {"error": f"no service {name!r}; see /data/services"}
        return 200, status

    def _scan(self, body: object) -> _Reply:
        return 200, self._fleet.scan_reply(self._index)

    def _camera(self, body: object) -> _Reply:
        return 200, _Binary("image/jpeg", self._fleet.camera_image(self._index))

    def _sensor_image(self, body: object) -> _Reply:
        return 200, _Binary("image/png", self._fleet.sensor_image(self._index))

    def _inputs(self, body: object) -> _Reply:
        if body is not None:
            self._set_io("set_inputs", body)
        return 200, self._fleet.inputs_reply(self._index)

    def _battery(self, body: object) -> _Reply:
        if body is not None:
            soc = body.get("state_of_charge") if isinstance(body, dict) and set(body) == {
                "state_of_charge"} else None
            number = _finite_or_none(soc)
            if number is None or not 0.0 <= number <= 1.0:
                raise _BadRequest('expected {"state_of_charge": 0..1}')
            self._fleet.set_state_of_charge(self._index, number)
        return 200, self._fleet.battery_reply(self._index)

    def _truth(self, body: object) -> _Reply:
        return 200, self._fleet.truth_reply(self._index)

    def _step(self, body: object) -> _Reply:
        if not self._fleet.lockstep:
            return 409, {"error": "the emulator runs in real time; start it with --lockstep"}
        steps = body.get("steps") if isinstance(body, dict) else None
        if isinstance(steps, bool) or not isinstance(steps, int):
            raise _BadRequest('expected {"steps": n} with an integer n')
        if not 1 <= steps <= MAX_STEPS_PER_REQUEST:
            raise _BadRequest(f"steps must be in 1..{MAX_STEPS_PER_REQUEST}")
        sim_time = self._fleet.step(steps)
        return 200, {"time": sim_time, "steps": self._fleet.steps}

    def _reset(self, body: object) -> _Reply:
        if not self._fleet.lockstep:
            return 409, {"error": "the emulator runs in real time; only a lockstep emulator "
                                  "(--lockstep) can be reset"}
        if not isinstance(body, dict) or not set(body) <= {"seed"}:
            raise _BadRequest('expected {"seed": n} (the key optional)')
        seed = body.get("seed")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)
                                 or not 0 <= seed < 2**63):
            raise _BadRequest("seed must be an integer in 0..2**63-1")
        self.server.emulator.reset(seed)
        return 200, {"time": 0.0, "steps": 0, "robots": list(self._fleet.names)}

    def _faults(self, body: object) -> _Reply:
        if body is not None:
            try:
                self.server.faults = self.server.faults.updated(body)
            except ValueError as exc:
                raise _BadRequest(str(exc)) from exc
        faults = self.server.faults
        return 200, {f.name: getattr(faults, f.name) for f in fields(faults)}

    def _pause(self, body: object) -> _Reply:
        paused = body.get("paused") if isinstance(body, dict) else None
        if not isinstance(paused, bool):
            raise _BadRequest('expected {"paused": true or false}')
        self._fleet.paused = paused
        return 200, {"paused": paused}

    def _reset_odometry(self, body: object) -> _Reply:
        if not isinstance(body, dict) or not set(body) <= {"x", "y", "phi"}:
            raise _BadRequest('expected {"x": m, "y": m, "phi": rad} (keys optional)')
        pose = [body.get(key, 0.0) for key in ("x", "y", "phi")]
        self._fleet.reset_odometry(self._index, _finite_numbers(pose, 3, "the odometry pose"))
        return 200, {}


# ---------------------------------------------------------------------------- the emulator


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass
class Emulator:
    """In-process emulator: one HTTP server per robot, plus the stepping thread in real time.

    ``base_port`` 0 picks free ports (see :attr:`ports` / :attr:`urls` after
    :meth:`start`); otherwise robot k listens on ``base_port + k``.
    """

    scenario: Scenario | str
    robots: Sequence[str] | None = None  # None: the scenario's robots of kind "real"
    base_port: int = 0
    host: str = "127.0.0.1"
    lockstep: bool = False
    seed: int = 0
    config: EmulatorConfig = field(default_factory=EmulatorConfig)
    # robot name -> RobotinoParams overrides on top of the scenario's (see EmulatedFleet)
    params: Mapping[str, Mapping[str, Any]] | None = None

    def __post_init__(self) -> None:
        scenario = get_scenario(self.scenario) if isinstance(self.scenario, str) else self.scenario
        robots = list(self.robots) if self.robots is not None else [
            r.name for r in scenario.robots if r.kind == "real"
        ]
        if not robots:
            raise ValueError(f"scenario {scenario.name!r} has no real robots: name the robots")
        if not 0 <= self.base_port <= 65535 - len(robots):
            raise ValueError(f"base_port out of range: {self.base_port}")
        self.fleet = EmulatedFleet(
            scenario, robots, config=self.config, seed=self.seed, lockstep=self.lockstep,
            params=self.params,
        )
        self.stopping = threading.Event()
        self._servers: list[_RobotServer] = []
        self._threads: list[threading.Thread] = []

    def __enter__(self) -> Emulator:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def addresses(self) -> dict[str, tuple[str, int]]:
        """Robot name -> (address, port) its socket is bound to (after start)."""
        return {name: tuple(s.socket.getsockname()[:2])
                for name, s in zip(self.fleet.names, self._servers, strict=True)}

    @property
    def ports(self) -> dict[str, int]:
        """Robot name -> port it listens on (after start)."""
        return {name: port for name, (_, port) in self.addresses.items()}

    @property
    def urls(self) -> dict[str, str]:
        """Robot name -> base URL of its REST interface (after start)."""
        return {name: f"http://{self.host}:{port}" for name, port in self.ports.items()}

    def start(self) -> None:
        """Bind every robot's port and serve; in real time, start stepping the world."""
        if self._servers:
            raise RuntimeError("the emulator is already running")
        self.stopping.clear()
        if not _is_loopback(self.host):
            print(f"warning: the emulator serves on {self.host}: anyone who reaches it can "
                  "drive the emulated robots", file=sys.stderr)
        try:
            for k in range(len(self.fleet.names)):
                port = 0 if self.base_port == 0 else self.base_port + k
                self._servers.append(_RobotServer((self.host, port), self, k))
        except OSError:
            for server in self._servers:
                server.server_close()
            self._servers.clear()
            raise
        for server in self._servers:
            thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.1},
                                      name=f"emulator-{server.server_port}", daemon=True)
            thread.start()
            self._threads.append(thread)
        if not self.lockstep:
            thread = threading.Thread(target=self._run_real_time, name="emulator-clock",
                                      daemon=True)
            thread.start()
            self._threads.append(thread)

    def step(self, steps: int = 1) -> float:
        """Lockstep only: advance ``steps`` control periods in-process; returns the sim time.

        Args:
            steps: the number of control periods.

        Returns:
            The simulated time after them, s.

        Raises:
            RuntimeError: for an emulator in real time.
        """
        if not self.lockstep:
            raise RuntimeError("step() is for lockstep emulators; this one runs in real time")
        return self.fleet.step(steps)

    def reset(self, seed: int | None = None) -> None:
        """Lockstep only: the fleet back to its start, noise reseeded (``POST /emulator/reset``).

        Args:
            seed: the seed the noise restarts from, the fleet's and the interface faults'
                (None: :attr:`seed`).

        Raises:
            RuntimeError: for an emulator in real time.
        """
        if not self.lockstep:
            raise RuntimeError("reset() is for lockstep emulators; this one runs in real time")
        self.fleet.reset(seed)
        for server in self._servers:
            server.reseed(self.seed if seed is None else seed)

    def stop(self) -> None:
        """Stop serving, cut open connections and join the threads."""
        self.stopping.set()
        for server in self._servers:
            server.shutdown()
            server.drop_connections()
            server.server_close()
        for server in self._servers:
            server.join_handlers(timeout=5.0)
        for thread in self._threads:
            thread.join(timeout=5.0)
        self._servers.clear()
        self._threads.clear()

    def _run_real_time(self) -> None:
        """Step the world once per control period of the wall clock."""
        dt = self.fleet.control_dt
        deadline = time.monotonic() + dt
        while not self.stopping.wait(max(0.0, deadline - time.monotonic())):
            if not self.fleet.paused:
                self.fleet.step(1)
            deadline += dt
            if time.monotonic() - deadline > 10 * dt:  # far behind (suspended?): skip, no burst
                deadline = time.monotonic() + dt


class EmulatorProcess:
    """The emulator in a child process (a real process boundary), for tests and scripts.

    Runs ``python -m swarmsearch_env.backends.emulator`` with this package on
    its PYTHONPATH, waits for the ready lines and gives the robots' :attr:`urls`.
    The child's output is drained into :attr:`output` (the last lines).
    """

    def __init__(
        self,
        scenario: str,
        robots: Sequence[str],
        *,
        base_port: int = 0,
        lockstep: bool = False,
        seed: int = 0,
        extra_args: Sequence[str] = (),
        ready_timeout: float = 30.0,
    ) -> None:
        """Prepare the child's command line (:meth:`start` runs it).

        Args:
            scenario: a scenario name or YAML file (``--scenario``).
            robots: the names of the robots to emulate (``--robots``).
            base_port: the first robot's port, the next ones count up (0: free ports).
            lockstep: move only on ``POST /emulator/step`` (``--lockstep``).
            seed: the seed of the sensor and odometry noise (``--seed``).
            extra_args: more command line options of the emulator, e.g.
                ``("--odometry-rate", "20")``.
            ready_timeout: s that :meth:`start` waits for the ready lines.
        """
        self.robots = list(robots)
        self.args = [
            sys.executable, "-m", "swarmsearch_env.backends.emulator", "--scenario", scenario,
            "--robots", ",".join(self.robots), "--base-port", str(base_port), "--seed", str(seed),
            *(["--lockstep"] if lockstep else []), *extra_args,
        ]
        self.ready_timeout = ready_timeout
        self.urls: dict[str, str] = {}
        self.output: collections.deque[str] = collections.deque(maxlen=200)
        self.process: subprocess.Popen[str] | None = None

    def __enter__(self) -> EmulatorProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> EmulatorProcess:
        """Start the child and wait for one ready line per robot; RuntimeError if it fails.

        Returns:
            This EmulatorProcess, its :attr:`urls` filled in (robot name -> base URL).

        Raises:
            RuntimeError: the child did not report every robot ready within
                ``ready_timeout`` (it is stopped; the message holds its output).
        """
        root = str(Path(__file__).resolve().parents[2])
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
        self.process = subprocess.Popen(
            self.args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            text=True, env=env,
        )
        lines: queue.Queue[str | None] = queue.Queue()
        threading.Thread(target=self._drain, args=(self.process, lines), daemon=True).start()
        deadline = time.monotonic() + self.ready_timeout
        while len(self.urls) < len(self.robots):
            try:
                line = lines.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                line = None
            if line is None:  # timed out or the child's output ended
                self.stop()
                raise RuntimeError("emulator did not start:\n" + "\n".join(self.output))
            name, _, url = line.partition(" ")
            if name in self.robots and url.startswith("http://"):
                self.urls[name] = url
        return self

    def _drain(self, process: subprocess.Popen[str], lines: queue.Queue[str | None]) -> None:
        assert process.stdout is not None
        for line in process.stdout:
            self.output.append(line.rstrip())
            lines.put(line.strip())
        lines.put(None)

    def kill(self) -> None:
        """Kill the child at once (SIGKILL): the robots vanish mid-conversation."""
        if self.process is not None and self.process.poll() is None:
            self.process.kill()
            self.process.wait(timeout=10)

    def stop(self) -> None:
        """Terminate the child (SIGTERM, then SIGKILL after 5 s)."""
        if self.process is not None and self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.kill()


def run_emulator(
    scenario_name_or_path: str,
    robots: Sequence[str] | None,
    base_port: int,
    host: str = "127.0.0.1",
    lockstep: bool = False,
    seed: int = 0,
    *,
    config: EmulatorConfig | None = None,
    params: Mapping[str, Mapping[str, Any]] | None = None,
) -> None:
    """Serve the emulated robots until interrupted (Ctrl-C or SIGTERM).

    Prints ``<robot> <url>`` per robot, flushed, once all ports are bound.
    ``params``: robot name -> RobotinoParams overrides (see EmulatedFleet).

    Args:
        scenario_name_or_path: a scenario name or YAML file.
        robots: the names of the robots to emulate (None: the scenario's robots of kind
            "real").
        base_port: the first robot's port, the next ones count up (0: free ports).
        host: the address to bind.
        lockstep: move only on ``POST /emulator/step`` instead of in real time.
        seed: the seed of the sensor and odometry noise.
        config: the sensor, odometry and firmware figures (default: ``EmulatorConfig()``).
        params: robot name -> RobotinoParams overrides on top of the scenario's.

    Raises:
        ValueError: for a bad scenario, robots, port range or overrides.
        OSError: when a port cannot be bound.
    """
    emulator = Emulator(scenario_name_or_path, robots, base_port=base_port, host=host,
                        lockstep=lockstep, seed=seed, config=config or EmulatorConfig(),
                        params=params)
    done = threading.Event()
    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: done.set()) if in_main else None
    emulator.start()
    try:
        for name, url in emulator.urls.items():
            print(f"{name} {url}", flush=True)
        while not done.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        emulator.stop()
        if in_main:
            signal.signal(signal.SIGTERM, previous)


PORT_80_HELP = """\
a lab's script, as on a robot (port 80), with only its address changed to 127.0.0.1:
  %(prog)s --scenario paper-arena --robots robot_1 --port 80
ports below 1024 need root; otherwise one of:
  sudo "$(command -v python)" -m swarmsearch_env.cli emulate ... --port 80
  sudo setcap cap_net_bind_service=+ep "$(readlink -f "$(command -v python)")"   (once)
  --port 8080, and 127.0.0.1:8080 as the script's address
  --port 8080, and: sudo iptables -t nat -A OUTPUT -o lo -p tcp --dport 80 \\
                      -j REDIRECT --to-ports 8080
(python -m pydoc swarmsearch_env.backends.emulator: the whole recipe)"""


def _params_overrides(items: Sequence[str], scenario_name: str,
                      robots: Sequence[str] | None) -> dict[str, dict[str, Any]]:
    """``--params [ROBOT=]FILE`` items -> robot name -> overrides (files read and checked)."""
    if not items:
        return {}
    scenario = get_scenario(scenario_name)
    emulated = list(robots) if robots else [r.name for r in scenario.robots if r.kind == "real"]
    presets = {r.name: r.preset for r in scenario.robots}
    out: dict[str, dict[str, Any]] = {}
    for item in items:
        robot, sep, path = item.partition("=")
        if not sep:
            robot, path = "", item
        elif robot and not robot.startswith("robot_") and robot.isdigit():
            robot = f"robot_{robot}"
        targets = [robot] if robot else emulated
        for name in targets:
            if name not in emulated:
                raise ValueError(f"--params {item}: {name} is not emulated here "
                                 f"({', '.join(emulated)})")
            if not Path(path).is_file():
                raise ValueError(f"--params {item}: no such file {path!r}")
            preset = presets.get(name, "robotino2")  # an unknown robot: the fleet says so
            out[name] = {**out.get(name, {}), **load_robot_params(path, preset)}
    return out


def main(argv: Sequence[str] | None = None,
         prog: str = "python -m swarmsearch_env.backends.emulator") -> int:
    """Command line entry point; returns the exit status (``prog`` names it in the help).

    Args:
        argv: the arguments (None: ``sys.argv[1:]``).
        prog: the program's name in the usage and help.

    Returns:
        0 after a clean stop, 1 when the ports cannot be bound (the reason on stderr).

    Raises:
        SystemExit: for bad arguments (argparse's usage error, status 2).
    """
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Serve emulated Robotinos over their REST interface (one port per robot).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=PORT_80_HELP,
    )
    parser.add_argument("--scenario", required=True, help="scenario name or YAML file")
    parser.add_argument("--robots", default=None,
                        help="comma-separated robot names (default: the scenario's real robots)")
    parser.add_argument("--base-port", "--port", dest="base_port", type=int, default=8081,
                        help="port of the first robot, the next robots count up (0: free "
                             "ports; 80 as on a robot: see below)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to bind (default loopback only)")
    parser.add_argument("--lockstep", action="store_true",
                        help="move only on POST /emulator/step instead of in real time")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the sensor and odometry noise (in lockstep an env "
                             "reseeds it from its own seed at each reset)")
    parser.add_argument("--distance-units", choices=("metres", "volts"), default="metres",
                        help="what /data/distancesensorarray serves")
    parser.add_argument("--ir-noise", type=float, default=EmulatorConfig.ir_noise_volts,
                        help="IR noise std in volts")
    parser.add_argument("--odometry-noise", type=float,
                        default=OdometryNoise.relative_noise,
                        help="relative odometry speed noise std")
    parser.add_argument("--odometry-rate", type=float, default=None, metavar="HZ",
                        help="odometry updates a second (default: one per control period)")
    parser.add_argument("--odometry-counter", choices=ODOMETRY_COUNTERS,
                        default=EmulatorConfig.odometry_counter,
                        help="the seventh value of /data/odometry")
    parser.add_argument("--battery-capacity", type=float, metavar="AH",
                        default=BatteryParams.capacity / AMPERE_HOUR,
                        help="battery capacity in Ah (small values drain it within a test)")
    parser.add_argument("--log-level", choices=LOG_LEVELS, default="WARNING",
                        help="log at this level and above to stderr (DEBUG: every request)")
    parser.add_argument("--params", action="append", default=[], metavar="[ROBOT=]FILE",
                        help="robot parameter overrides from a YAML file in the format of a "
                             "scenario robot's params (e.g. what swarmsearch calibrate wrote), "
                             "for every emulated robot or, with ROBOT=, for that one; repeat "
                             "for more robots (default: the scenario's parameters)")
    args = parser.parse_args(argv)
    configure_logging(args.log_level)
    robots = [r for r in args.robots.split(",") if r] if args.robots else None
    try:
        if not (math.isfinite(args.battery_capacity) and args.battery_capacity > 0):
            raise ValueError(f"--battery-capacity must be > 0 Ah, got {args.battery_capacity}")
        config = EmulatorConfig(
            odometry=OdometryNoise(relative_noise=args.odometry_noise),
            ir_noise_volts=args.ir_noise,
            distance_units=args.distance_units,
            odometry_rate=args.odometry_rate,
            odometry_counter=args.odometry_counter,
            battery=BatteryParams(capacity=args.battery_capacity * AMPERE_HOUR),
        )
        params = _params_overrides(args.params, args.scenario, robots)
        run_emulator(args.scenario, robots, args.base_port, args.host, args.lockstep,
                     args.seed, config=config, params=params)
    except ValueError as exc:  # includes ScenarioError
        parser.error(str(exc))
    except OSError as exc:
        print(bind_error_help(args.host, args.base_port, exc), file=sys.stderr)
        return 1
    return 0


def bind_error_help(host: str, port: int, exc: OSError) -> str:
    """What to do when the emulator cannot bind ``host:port`` (the message of ``main``).

    Args:
        host: the address it tried to bind.
        port: the (first) port it tried to bind.
        exc: the error that binding raised.

    Returns:
        The message: the error and, for a port below 1024 without permission, a port in use
        or an address not of this machine, what to do about it.
    """
    message = f"error: cannot serve on {host}:{port}: {exc}"
    if exc.errno in (errno.EACCES, errno.EPERM) and 0 < port < 1024:
        python = os.path.realpath(sys.executable)
        message += (
            f"\nPorts below 1024 need root. Either run as root:\n"
            f"    sudo {sys.executable} -m swarmsearch_env.cli emulate ... --port {port}\n"
            f"or let this python bind low ports (once; undo with sudo setcap -r {python}):\n"
            f"    sudo setcap cap_net_bind_service=+ep {python}\n"
            f"or serve above 1024 and change only the address in your script:\n"
            f"    --port 8080 and http://127.0.0.1:8080/\n"
            f"or keep port {port} in the script and redirect it to 8080 (with --port 8080):\n"
            f"    sudo iptables -t nat -A OUTPUT -o lo -p tcp --dport {port} -j REDIRECT "
            f"--to-ports 8080")
    elif exc.errno == errno.EADDRINUSE:
        message += ("\nSomething listens there already (another emulator, a web server?): "
                    "stop it or choose another --port.")
    elif exc.errno == errno.EADDRNOTAVAIL:
        message += f"\n{host} is not an address of this machine (--host)."
    return message


if __name__ == "__main__":
    sys.exit(main())
