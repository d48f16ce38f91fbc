"""The Robotino's battery: 2 x 12 V lead-acid in series, discharged by what the robot draws.

A :class:`Battery` holds the state of charge of N robots' batteries (vectorised, (N,)
arrays). It is discharged by energy: the drive model's electrical energy
(:attr:`~swarmsearch_env.robotino.DriveState.energy`, J, regeneration not recovered) plus
the electronics and any other load, so that the voltage falls at the rate the motor model
implies. The open-circuit voltage is a function of the state of charge (linear between the
points of ``soc_table`` / ``volts_table``), and the terminal voltage is that less the drop
over the internal resistance at the current drawn: with the load a power P, U = E - R P / U,
so U = (E + sqrt(E^2 - 4 R P)) / 2.

Figures (PARAMETERS.md: 2 x 12 V lead-acid, 24 V nominal, about 22 V empty, 24.5 V full):

- capacity 4 Ah (assumed, unconfirmed): two 12 V lead-gel blocks of the size that fits a
  Robotino 2, which with the electronics' ~24 W and a moving drive gives the 2 to 3 hours of
  running commonly quoted; the energy counted is the capacity at the nominal 24 V (346 kJ);
- 24.5 V full, 22.0 V at 10 % charge ("empty": the usable charge ends there and the firmware
  raises ``batteryLow``), 21.0 V at 0 %: 10.5 V per 12 V block (1.75 V per cell), the usual
  end-of-discharge voltage of lead-acid batteries, below which a deep discharge damages them,
  so the firmware shuts the robot down there at the latest;
- internal resistance 0.1 Ohm for the pair (about 50 mOhm per 4 Ah block, unconfirmed);
- electronics (PC, controller board) 24 W, 1 A at 24 V (unconfirmed).

The firmware's side (the model of ``/data/powermanagement``): ``batteryLow`` rises when the
terminal voltage first falls below ``low_voltage`` and stays up (a lead-acid battery under
load does not recover its charge by resting); from then on a shutdown counter counts
``shutdown_delay`` seconds down, and the robot shuts down when it reaches 0 or, at once, when
the voltage falls below ``shutdown_voltage``. How long the real firmware waits is
unconfirmed (60 s assumed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

__all__ = ["Battery", "BatteryParams"]

AMPERE_HOUR = 3600.0  # A s


@dataclass(frozen=True)
class BatteryParams:
    """The battery and the firmware's thresholds (see the module docstring); SI units."""

    capacity: float = 4.0 * AMPERE_HOUR  # A s (4 Ah, assumed)
    nominal_voltage: float = 24.0  # V, the energy counted is capacity x this
    soc_table: tuple[float, ...] = (0.0, 0.1, 1.0)  # state of charge, ascending
    volts_table: tuple[float, ...] = (21.0, 22.0, 24.5)  # V open-circuit at those charges
    internal_resistance: float = 0.1  # Ohm, both blocks (unconfirmed)
    electronics_power: float = 24.0  # W drawn at rest by the PC and boards (unconfirmed)
    low_voltage: float = 22.0  # V: batteryLow below this ("about 22 V empty")
    shutdown_voltage: float = 21.0  # V: shut down at once below this (10.5 V per block)
    shutdown_delay: float = 60.0  # s from batteryLow to the shutdown (unconfirmed)
    battery_type: str = "Pb"  # what /data/powermanagement calls it ("Pb" or "NiMH")

    def __post_init__(self) -> None:
        numbers = [f.name for f in fields(self) if f.name not in ("soc_table", "volts_table",
                                                                  "battery_type")]
        for name in numbers:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                    math.isfinite(value) and value >= 0):
                raise ValueError(f"BatteryParams.{name} must be a finite number >= 0, "
                                 f"got {value!r}")
        if self.capacity <= 0 or self.nominal_voltage <= 0:
            raise ValueError("BatteryParams needs capacity > 0 and nominal_voltage > 0")
        soc, volts = np.asarray(self.soc_table, float), np.asarray(self.volts_table, float)
        if (soc.shape != volts.shape or soc.size < 2 or np.any(np.diff(soc) <= 0)
                or np.any(np.diff(volts) < 0) or not np.all(np.isfinite(volts))):
            raise ValueError("BatteryParams: soc_table must ascend and volts_table (as long) "
                             "must not descend")
        if not self.shutdown_voltage <= self.low_voltage:
            raise ValueError("BatteryParams needs shutdown_voltage <= low_voltage")

    @property
    def energy(self) -> float:
        """J that a full battery delivers down to 0 % charge."""
        return self.capacity * self.nominal_voltage

    @property
    def full_voltage(self) -> float:
        """V open-circuit when full."""
        return float(self.volts_table[-1])


class Battery:
    """The batteries of N robots; :meth:`discharge` once per control period.

    Attributes are (N,) arrays: ``drawn`` (J since full), ``voltage`` (V at the terminals
    under the last load), ``current`` (A), ``low`` (bool, latched), ``shutdown_counter`` (s
    left once low) and ``shut_down`` (bool, latched).
    """

    def __init__(self, params: BatteryParams, n: int) -> None:
        """N full batteries at rest (see :meth:`reset`).

        Args:
            params: the battery's figures and the firmware's thresholds (all robots alike).
            n: N, the number of robots.
        """
        self.params = params
        self.n = int(n)
        self._soc = np.asarray(params.soc_table, dtype=float)
        self._volts = np.asarray(params.volts_table, dtype=float)
        self.reset()

    def reset(self) -> None:
        """Every battery full, at rest (the electronics' load only), nothing raised."""
        self.drawn = np.zeros(self.n)
        self.low = np.zeros(self.n, dtype=bool)
        self.shut_down = np.zeros(self.n, dtype=bool)
        self.shutdown_counter = np.zeros(self.n)
        self._load(np.full(self.n, self.params.electronics_power))

    @property
    def state_of_charge(self) -> np.ndarray:
        """(N,) 1 when full, 0 at the shutdown voltage (may go below 0 if not shut down)."""
        return 1.0 - self.drawn / self.params.energy

    def open_circuit_voltage(self) -> np.ndarray:
        """(N,) V at no load, from the state of charge (clamped at the table's ends).

        Returns:
            (N,) open-circuit voltages, V.
        """
        return np.interp(self.state_of_charge, self._soc, self._volts)

    def _load(self, power: np.ndarray) -> None:
        """Terminal voltage and current under a load of ``power`` W (N,)."""
        e = self.open_circuit_voltage()
        r = self.params.internal_resistance
        disc = np.maximum(e * e - 4.0 * r * power, 0.0)  # past the maximum power: U = E / 2
        self.voltage = 0.5 * (e + np.sqrt(disc))
        self.current = power / self.voltage

    def discharge(self, energy: np.ndarray, power: np.ndarray, dt: float) -> None:
        """One period of ``dt`` s: draw ``energy`` J (N,) of the loads (besides the
        electronics, which this adds) whose power is now ``power`` W (N,), then update the
        voltage, batteryLow and the shutdown. A robot that has shut down draws nothing.

        Args:
            energy: (N,) J the loads drew over the period (negative values count as 0).
            power: (N,) W the loads draw at the period's end (negative values count as 0).
            dt: the period, s.
        """
        p = self.params
        on = ~self.shut_down
        self.drawn += np.where(on, np.maximum(energy, 0.0) + p.electronics_power * dt, 0.0)
        self._load(np.where(on, np.maximum(power, 0.0) + p.electronics_power, 0.0))
        newly_low = on & ~self.low & (self.voltage < p.low_voltage)
        self.shutdown_counter[newly_low] = p.shutdown_delay
        self.low |= newly_low
        counting = on & self.low & ~newly_low
        self.shutdown_counter[counting] = np.maximum(self.shutdown_counter[counting] - dt, 0.0)
        empty = on & ((self.voltage < p.shutdown_voltage)
                      | (self.low & (self.shutdown_counter <= 1e-9)))
        self.shut_down |= empty
        self.shutdown_counter[empty] = 0.0
        self.current[self.shut_down] = 0.0
