"""What a Robotino's firmware serves besides the drive: I/O, power output, versions, services.

The emulator (:mod:`.emulator`) keeps one :class:`IOBank` for its robots and builds the
replies of the REST endpoints below from it and from :class:`FirmwareInfo`. Formats, and
where they come from (the Robotino wiki's REST API page, wiki.openrobotino.org/Rest_api,
gives the paths and a few shapes; the rest is read off public clients written against real
robots, and what none of them confirms is marked "assumed" and can be changed in
:class:`FirmwareInfo`):

- ``GET /data/analoginputarray``: 8 numbers (V) -- wiki;
- ``GET /data/digitalinputarray``, ``/data/digitaloutputstatus``: 8 booleans; ``GET
  /data/relaystatus``: 2 booleans -- wiki;
- ``POST|PUT /data/digitaloutput {"num": 0..7, "val": bool}``, ``/data/relay {"num": 0..1,
  "val": bool}``, ``/data/digitaloutputarray [8 bools]``, ``/data/relayarray [2 bools]``,
  ``/data/poweroutput {"value": -100..100}`` -- the ROS 2 package ROS2_Robotino (io_node) and
  a lab's OPC UA bridge; 0 and 1 are taken for false and true (MATLAB's webwrite sends
  numbers);
- ``GET /data/poweroutputcurrent {"current": A}`` -- wiki; the current of the power output
  (the "motor 4" output) is the steady state of a DC motor of the robot's drive motor type
  (RobotinoParams) at value % of the battery voltage against ``power_output_load`` N m
  (0: running free);
- ``GET /data/controllerinfo {"TYPE": .., "payload": {"hardware": .., "software": ..}}`` --
  ROS2_Robotino (controller_node); the value of TYPE is assumed;
- ``GET /data/imageversion {"version": ..}`` -- a lab's OPC UA bridge;
- ``GET /data/services``: a list of groups ``{"name", "_children": [{"id", "name",
  "activation": "true"|"false", "active", "load", "sub"}]}`` -- ROS2_Robotino
  (service_node); the group and service names are those a Robotino 4 image lists, the
  values of active / load / sub (systemd's words) assumed;
- ``GET /data/servicestatus/NAME``: a list of text lines (the shape seen on a real robot;
  the lines, as ``systemctl status`` prints them, assumed); an unknown NAME is 404.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..robotino import RobotinoParams

__all__ = ["FirmwareInfo", "IOBank", "N_ANALOG", "N_DIGITAL", "N_RELAYS", "power_output_current"]

N_ANALOG = 8  # analog inputs AIN0..7, 0..10 V
N_DIGITAL = 8  # digital inputs and outputs DI0..7, DO0..7
N_RELAYS = 2
ANALOG_RANGE = (0.0, 10.0)  # V an analog input reads
SERVICE_NAME = re.compile(r"[A-Za-z0-9_.@-]{1,100}")

# the services of a Robotino 4 image (as its /data/services lists them), with whether this
# emulated robot runs them; the laser and camera daemons run since /data/scan0 and /cam0 answer
_SERVICES: tuple[tuple[str, tuple[tuple[str, bool], ...]], ...] = (
    ("robotino-daemons", (
        ("restapid", True), ("controld3", True), ("camd2", True), ("laserd3_serial", True),
        ("gyrod", False), ("realsensed", False),
    )),
    ("robotino-smartsoft-master", (
        ("SmartAmcl", False), ("SmartMapperGridMap", False),
        ("SmartPurePursuitNavigation", False),
    )),
)


@dataclass(frozen=True)
class FirmwareInfo:
    """The version strings and service list an emulated robot reports (see the module doc)."""

    controller_type: str = "controllerinfo"  # TYPE of /data/controllerinfo (assumed)
    hardware: str = "3.0.0"  # controller board hardware version (as a real robot reported)
    software: str = "1.2.3"  # controller firmware version (as a real robot reported)
    image_version: str = "4.20.9"  # Robotino OS image (as a real robot reported)
    charger_version: str = "1.0.0"  # /data/charger0|1 "version" (assumed)
    charger_state: str = "discharging"  # /data/charger0|1 "state" on battery (assumed)
    charger_state_number: int = 0  # its "state_number" (assumed)
    battery_temperature: int = 25  # deg C of bat1temp and bat2temp (assumed)
    services: tuple[tuple[str, tuple[tuple[str, bool], ...]], ...] = field(
        default=_SERVICES)

    def services_reply(self) -> list[dict[str, Any]]:
        """``/data/services``: the groups with their services.

        Returns:
            One dict per group, ``{"name": group, "_children": [...]}``, a child per
            service (``id``, ``name``, ``activation``, ``active``, ``load``, ``sub``).
        """
        reply, next_id = [], 1
        for group, services in self.services:
            children = []
            for name, running in services:
                children.append({"id": next_id, "name": name, "activation": "true"
                                 if running else "false", "active": "active" if running
                                 else "inactive", "load": "loaded",
                                 "sub": "running" if running else "dead"})
                next_id += 1
            reply.append({"name": group, "_children": children})
        return reply

    def service_status(self, name: str) -> list[str] | None:
        """``/data/servicestatus/NAME``: text lines, or None for a service it does not have.

        Args:
            name: the service's name, e.g. "restapid".

        Returns:
            The status lines (as ``systemctl status`` prints them), or None.
        """
        for _, services in self.services:
            for service, running in services:
                if service == name:
                    state = "active (running)" if running else "inactive (dead)"
                    return [f"* {name}.service - {name}",
                            f"   Loaded: loaded (/lib/systemd/system/{name}.service; "
                            f"{'enabled' if running else 'disabled'})",
                            f"   Active: {state}"]
        return None


def _flag(value: object, what: str) -> bool:
    """A JSON boolean, or 0 / 1 (MATLAB sends numbers); ValueError otherwise."""
    if isinstance(value, bool):
        return value
    if isinstance(value, int) and value in (0, 1):
        return bool(value)
    if isinstance(value, float) and value in (0.0, 1.0):
        return bool(value)
    raise ValueError(f"{what} must be true or false (or 1 or 0), got {value!r}")


def _index(value: object, n: int, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
            isinstance(value, int) or (math.isfinite(value) and value.is_integer())):
        raise ValueError(f"{what} must be an integer in 0..{n - 1}, got {value!r}")
    index = int(value)
    if not 0 <= index < n:
        raise ValueError(f"{what} must be in 0..{n - 1}, got {index}")
    return index


def _flags(value: object, n: int, what: str) -> list[bool]:
    if not isinstance(value, list) or len(value) != n:
        raise ValueError(f"{what} must be a JSON array of {n} booleans, got {value!r}")
    return [_flag(v, f"{what}[{k}]") for k, v in enumerate(value)]


class IOBank:
    """The I/O of N robots: analog and digital inputs (set by the lab, here through
    ``/emulator/io``), digital outputs, relays and the power output (set by clients).

    The setters validate a request body and raise ValueError (a 400) naming what is wrong.
    """

    def __init__(self, n: int) -> None:
        """Everything off (see :meth:`reset`).

        Args:
            n: N, the number of robots.
        """
        self.n = int(n)
        self.reset()

    def reset(self) -> None:
        """Everything off, inputs at 0 V and false."""
        self.analog_inputs = np.zeros((self.n, N_ANALOG))
        self.digital_inputs = np.zeros((self.n, N_DIGITAL), dtype=bool)
        self.digital_outputs = np.zeros((self.n, N_DIGITAL), dtype=bool)
        self.relays = np.zeros((self.n, N_RELAYS), dtype=bool)
        self.power_output = np.zeros(self.n)  # % of the battery voltage, -100..100

    def set_one(self, index: int, kind: str, body: object) -> None:
        """``{"num": k, "val": bool}`` for a digital output or relay (``kind``).

        Args:
            index: the robot, 0..N-1.
            kind: "digitaloutput" for a digital output; anything else sets a relay ("relay").
            body: the request's JSON body.

        Raises:
            ValueError: for a body that is not ``{"num": k, "val": bool}`` with k in range.
        """
        target, n = ((self.digital_outputs, N_DIGITAL) if kind == "digitaloutput"
                     else (self.relays, N_RELAYS))
        if not isinstance(body, dict) or set(body) != {"num", "val"}:
            raise ValueError(f'expected {{"num": 0..{n - 1}, "val": true or false}}, '
                             f"got {body!r}")
        target[index, _index(body["num"], n, "num")] = _flag(body["val"], "val")

    def set_all(self, index: int, kind: str, body: object) -> None:
        """A JSON array of booleans for all digital outputs or relays (``kind``).

        Args:
            index: the robot, 0..N-1.
            kind: "digitaloutputarray" for the digital outputs; anything else sets the relays
                ("relayarray").
            body: the request's JSON body: 8 booleans (outputs) or 2 (relays).

        Raises:
            ValueError: for a body that is not an array of as many booleans (or 0 / 1).
        """
        target, n = ((self.digital_outputs, N_DIGITAL) if kind == "digitaloutputarray"
                     else (self.relays, N_RELAYS))
        target[index] = _flags(body, n, "the body")

    def set_power_output(self, index: int, body: object) -> None:
        """``{"value": -100..100}`` (% of the battery voltage).

        Args:
            index: the robot, 0..N-1.
            body: the request's JSON body.

        Raises:
            ValueError: for a body that is not ``{"value": v}`` with a number v in -100..100.
        """
        value = body.get("value") if isinstance(body, dict) and set(body) == {"value"} else None
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                math.isfinite(value) and -100.0 <= value <= 100.0):
            raise ValueError(f'expected {{"value": -100..100}}, got {body!r}')
        self.power_output[index] = float(value)

    def set_inputs(self, index: int, body: object) -> None:
        """``/emulator/io {"analog": [8 numbers in 0..10 V], "digital": [8 bools]}``, keys
        optional: what the lab's wiring puts on the inputs.

        Args:
            index: the robot, 0..N-1.
            body: the request's JSON body.

        Raises:
            ValueError: for unknown keys, or values not 8 numbers in 0..10 V / 8 booleans.
        """
        if not isinstance(body, dict) or not set(body) <= {"analog", "digital"}:
            raise ValueError('expected {"analog": [8 numbers], "digital": [8 booleans]} '
                             "(keys optional)")
        if "analog" in body:
            analog = body["analog"]
            lo, hi = ANALOG_RANGE
            if not isinstance(analog, list) or len(analog) != N_ANALOG or not all(
                    not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)
                    and lo <= v <= hi for v in analog):
                raise ValueError(f"analog must be {N_ANALOG} numbers in {lo:g}..{hi:g} V")
            self.analog_inputs[index] = analog
        if "digital" in body:
            self.digital_inputs[index] = _flags(body["digital"], N_DIGITAL, "digital")

    def inputs_reply(self, index: int) -> dict[str, list]:
        """``/emulator/io``: the inputs of one robot.

        Args:
            index: the robot, 0..N-1.

        Returns:
            ``{"analog": [8 numbers, V], "digital": [8 bools]}``.
        """
        return {"analog": self.analog_inputs[index].tolist(),
                "digital": self.digital_inputs[index].tolist()}


def power_output_current(params: Sequence[RobotinoParams], percent: np.ndarray,
                         battery_voltage: np.ndarray, load: float = 0.0) -> np.ndarray:
    """(N,) A of a DC motor (the robots' drive motor type) on the power output, steady state.

    U = percent / 100 x the battery voltage; the shaft turns against Coulomb and viscous
    friction and ``load`` N m: k_t I = k_c + k_l w + load with U = R I + k_m w, so w = (k_t U
    / R - k_c - load) / (k_t k_m / R + k_l) if that is positive, else the motor stalls and I =
    U / R. Symmetric in the sign of U.

    Args:
        params: the N robots' parameters (their drive motor's resistance, constants and
            friction).
        percent: (N,) the power output's setting, % of the battery voltage, -100..100.
        battery_voltage: (N,) the batteries' terminal voltage, V.
        load: N m on the motor's shaft (0: running free).

    Returns:
        (N,) the current, A, with the sign of ``percent``.
    """
    res = np.array([p.resistance for p in params])
    k_t = np.array([p.torque_constant for p in params])
    k_m = np.array([p.back_emf_constant for p in params])
    k_l = np.array([p.viscous_friction for p in params])
    k_c = np.array([p.coulomb_friction for p in params])
    u = np.abs(np.asarray(percent, float)) / 100.0 * np.asarray(battery_voltage, float)
    speed = np.maximum((k_t * u / res - k_c - load) / (k_t * k_m / res + k_l), 0.0)
    current = (u - k_m * speed) / res
    return np.sign(percent) * current
