"""The battery model (swarmsearch_env.battery)."""

from __future__ import annotations

import numpy as np
import pytest

from swarmsearch_env.battery import AMPERE_HOUR, Battery, BatteryParams


def test_a_full_battery_reads_24_5_v_less_the_drop_under_load() -> None:
    battery = Battery(BatteryParams(), 2)
    assert battery.open_circuit_voltage() == pytest.approx([24.5, 24.5])
    # 24 W of electronics through 0.1 Ohm: U = (E + sqrt(E^2 - 4 R P)) / 2
    want = 0.5 * (24.5 + np.sqrt(24.5**2 - 4 * 0.1 * 24.0))
    assert battery.voltage == pytest.approx([want, want])
    assert battery.current == pytest.approx(24.0 / want)
    assert BatteryParams().energy == pytest.approx(4 * 3600 * 24)  # 4 Ah at 24 V: 346 kJ


def test_battery_low_latches_counts_down_and_the_robot_shuts_down() -> None:
    params = BatteryParams(capacity=0.01 * AMPERE_HOUR, shutdown_delay=3.0,
                           internal_resistance=0.0)
    battery = Battery(params, 1)
    dt, seen = 0.1, []
    for _ in range(2000):
        battery.discharge(np.zeros(1), np.zeros(1), dt)
        seen.append((battery.voltage[0], battery.low[0], battery.shutdown_counter[0],
                     battery.shut_down[0]))
        if battery.shut_down[0]:
            break
    volts = np.array([s[0] for s in seen])
    low_at = next(k for k, s in enumerate(seen) if s[1])
    assert np.all(np.diff(volts[:-1]) <= 0)  # it only falls while it runs
    assert volts[low_at] < 22.0 <= volts[low_at - 1]
    assert all(s[1] for s in seen[low_at:])  # latched
    assert seen[low_at][2] == pytest.approx(3.0)
    assert seen[-2][2] == pytest.approx(0.1, abs=1e-6) and seen[-1][3]
    assert len(seen) - 1 - low_at == 30  # 3 s after batteryLow, at 10 Hz
    assert battery.current[0] == 0.0  # off: draws nothing
    before = battery.drawn.copy()
    battery.discharge(np.ones(1), np.ones(1), dt)
    assert battery.drawn == before
    # below the shutdown voltage it goes at once, whatever the counter says
    deep = Battery(BatteryParams(shutdown_delay=1e6), 1)
    deep.drawn[:] = deep.params.energy * 1.01
    deep.discharge(np.zeros(1), np.zeros(1), dt)
    assert deep.shut_down[0] and deep.low[0]

