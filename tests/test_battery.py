"""The battery model, the emulator's /data/powermanagement, and what the proxy and env make of
a battery running low."""

from __future__ import annotations

import time

import numpy as np
import pytest
import requests

from swarmsearch_env import parallel_env
from swarmsearch_env.backends.emulator import Emulator, EmulatorConfig
from swarmsearch_env.backends.proxy import RealRobotProxy
from swarmsearch_env.backends.rest import RobotinoClient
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


def test_emulator_battery_falls_at_the_rate_the_motor_models_energy_implies() -> None:
    params = BatteryParams(internal_resistance=0.0, capacity=0.5 * AMPERE_HOUR)
    config = EmulatorConfig(battery=params)
    with Emulator("paper-interaction-4", ["robot_1"], lockstep=True, config=config) as emu:
        url = emu.urls["robot_1"]
        client = RobotinoClient(url)
        start = client.battery()
        assert start.voltage == pytest.approx(24.5) and not start.battery_low
        steps = 0
        for k in range(300):  # 30 s of driving, turning now and then
            client.set_omnidrive(0.3, 0.0, 1.0 if (k // 20) % 2 else -1.0)
            emu.step(1)
            steps += 1
        fleet = emu.fleet
        drive = float(fleet.world.drive_state.energy[0])
        end = client.battery()
    assert drive > 100.0  # the motors drew energy worth seeing (J)
    drawn = drive + params.electronics_power * steps * 0.1
    soc = 1.0 - drawn / params.energy
    want = np.interp(soc, params.soc_table, params.volts_table)
    assert end.voltage == pytest.approx(want, abs=1e-6)
    # and that is more than the electronics alone would have drawn
    idle = np.interp(1.0 - params.electronics_power * steps * 0.1 / params.energy,
                     params.soc_table, params.volts_table)
    assert start.voltage - end.voltage > 1.5 * (start.voltage - idle)
    assert end.current > 0.9


def test_proxy_warns_at_battery_low_and_fails_when_the_firmware_switches_off() -> None:
    params = BatteryParams(shutdown_delay=1.0)
    with Emulator("paper-interaction-4", ["robot_1"], lockstep=True,
                  config=EmulatorConfig(battery=params)) as emu:
        url = emu.urls["robot_1"]
        proxy = RealRobotProxy("robot_1", url, (0.0, 0.0, 0.0), battery_every=1,
                               fail_after=0.3)
        assert proxy.poll() and not proxy.battery_low
        assert proxy.battery.voltage == pytest.approx(24.4, abs=0.05)
        requests.post(f"{url}/emulator/battery", json={"state_of_charge": 0.1005}, timeout=2)
        emu.step(1)
        proxy.poll()
        assert proxy.battery_low and not proxy.failed
        assert proxy.battery.battery_low and proxy.battery.shutdown_counter == 1
        emu.step(11)  # the counter runs out: the robot switches itself off and goes silent
        assert not proxy.poll()
        deadline = time.monotonic() + 3.0  # fail_after is wall time without a reply
        while not proxy.failed and time.monotonic() < deadline:
            proxy.poll()
            time.sleep(0.02)
        assert proxy.failed and proxy.failure.startswith("battery empty: batteryLow at")
        assert "stopped answering" in proxy.failure
        proxy.client.close()
    # a reading at or below the shutdown voltage fails it at once
    deep = BatteryParams(shutdown_voltage=20.0, low_voltage=20.5)
    with Emulator("paper-interaction-4", ["robot_1"], lockstep=True,
                  config=EmulatorConfig(battery=deep)) as emu:
        url = emu.urls["robot_1"]
        proxy = RealRobotProxy("robot_1", url, (0.0, 0.0, 0.0), battery_every=1)
        requests.post(f"{url}/emulator/battery", json={"state_of_charge": 0.0}, timeout=2)
        emu.step(1)
        assert not proxy.poll()
        assert proxy.failed and proxy.failure.startswith("battery empty: 20.")
        assert "21 V" in proxy.failure
        proxy.client.close()


def test_env_reports_battery_low_and_drops_the_robot_with_an_empty_battery() -> None:
    # a battery of 90 J: low after about 3 s, off 1 s later
    params = BatteryParams(capacity=90.0 / 24.0, shutdown_delay=1.0)
    with Emulator("paper-interaction-4", ["robot_1"], lockstep=True,
                  config=EmulatorConfig(battery=params)) as emu:
        env = parallel_env("paper-interaction-4", real_robots=emu.urls, proxy_mode="lockstep",
                           max_time=10.0, proxy_options={"battery_every": 1})
        env.reset(seed=0)
        events = []
        while "robot_1" in env.agents:
            _, _, _, _, infos = env.step({a: np.array([0.1, 0.0, 0.3]) for a in env.agents})
            events += infos["robot_1"]["events"]
        env.close()
    kinds = [e["kind"] for e in events]
    assert kinds == ["battery_low", "dropout"]
    low, out = events
    assert low["voltage"] < 22.0 and 2.0 < low["time"] < 5.0
    assert "battery empty" in out["reason"] and out["time"] > low["time"] + 0.9
    assert "robot_1" in env.episode_metrics()["failed"]
