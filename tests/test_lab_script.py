"""A script written against a real Robotino runs unchanged against the emulator.

``LAB_SCRIPT`` is in the style of the scripts labs keep next to their robots: module-level
``requests`` calls on ``http://IP/data/...``, a 10 Hz loop paced by ``time.sleep``. The test
changes nothing in it but the address, and runs it against a lockstep emulator whose clock
advances by what the script sleeps, so that its minute of driving takes a few seconds.
"""

from __future__ import annotations

import io
import math
import runpy
import time
from pathlib import Path

import pytest
from PIL import Image

from swarmsearch_env.backends.emulator import Emulator

LAB_SCRIPT = '''\
"""Drive the Robotino back and forth for a minute, switch its outputs, log what it reports."""
import json
import time

import requests

IP = "192.168.0.1"
SID = {"sid": "labscript"}


def get(path):
    reply = requests.get("http://" + IP + path, params=SID, timeout=1.0)
    reply.raise_for_status()
    return reply


def put(path, payload):
    reply = requests.put("http://" + IP + path, params=SID, data=json.dumps(payload),
                         timeout=1.0)
    reply.raise_for_status()


def post(path, payload):
    reply = requests.post("http://" + IP + path, data=json.dumps(payload), timeout=1.0)
    reply.raise_for_status()


print("controller", get("/data/controllerinfo").json()["payload"])
print("image", get("/data/imageversion").json()["version"])
services = [s["name"] for g in get("/data/services").json() for s in g["_children"]]
status = get("/data/servicestatus/" + services[0]).json()
post("/data/digitaloutputarray", [False] * 8)
post("/data/relayarray", [False, False])

log = []
for i in range(600):
    direction = 1.0 if (i // 50) % 2 == 0 else -1.0
    put("/data/omnidrive", [0.15 * direction, 0.0, 0.3 * direction])
    odometry = get("/data/odometry").json()
    if i % 10 == 0:
        second = i // 10
        post("/data/digitaloutput", {"num": second % 8, "val": True})
        post("/data/relay", {"num": second % 2, "val": second % 4 < 2})
        post("/data/poweroutput", {"value": 30 if second % 2 else 0})
        power = get("/data/powermanagement").json()
        log.append({
            "odometry": odometry, "bumper": get("/data/bumper").json()["value"],
            "distances": get("/data/distancesensorarray").json(),
            "voltage": power["voltage"], "battery_low": power["batteryLow"],
            "charger0": get("/data/charger0").json()["batteryVoltage"],
            "charger1": get("/data/charger1").json()["state"],
            "festool": get("/data/festoolcharger").json(),
            "motor4": get("/data/poweroutputcurrent").json()["current"],
            "analog": get("/data/analoginputarray").json(),
            "inputs": get("/data/digitalinputarray").json(),
            "outputs": get("/data/digitaloutputstatus").json(),
            "relays": get("/data/relaystatus").json(),
            "scan": get("/data/scan0").json(),
        })
    if i % 50 == 0:
        log[-1]["camera"] = get("/cam0").content
        log[-1]["sensors"] = get("/sensorimage").content
    time.sleep(0.1)
put("/data/omnidrive", [0.0, 0.0, 0.0])
print("done", len(log), "records, battery at", log[-1]["voltage"], "V")
'''


def test_a_lab_script_runs_unchanged_for_a_minute_of_driving(tmp_path: Path,
                                                            monkeypatch) -> None:
    with Emulator("paper-interaction-4", ["robot_1"], lockstep=True) as emu:
        port = int(emu.urls["robot_1"].rsplit(":", 1)[1])
        script = tmp_path / "drive_and_log.py"
        changed = LAB_SCRIPT.replace('IP = "192.168.0.1"', f'IP = "127.0.0.1:{port}"')
        assert changed.count("\n") == LAB_SCRIPT.count("\n") and changed != LAB_SCRIPT
        script.write_text(changed)
        slept: list[float] = []

        def sleep(seconds: float) -> None:  # the emulator's clock moves instead of the wall's
            slept.append(seconds)
            emu.step(max(1, round(seconds / emu.fleet.control_dt)))

        monkeypatch.setattr(time, "sleep", sleep)
        result = runpy.run_path(str(script), run_name="__main__")
        assert emu.fleet.steps == 600
    log = result["log"]
    assert len(log) == 60 and sum(slept) == pytest.approx(60.0)
    seq = [r["odometry"][6] for r in log]
    assert seq == list(range(0, 600, 10))  # one odometry update per 0.1 s, none lost
    assert max(abs(r["odometry"][0]) for r in log) > 0.3  # it drove
    volts = [r["voltage"] for r in log]
    assert volts[-1] < volts[0] - 0.005 and not any(r["battery_low"] for r in log)
    assert all(math.isclose(r["charger0"], r["voltage"], abs_tol=0.05) for r in log)
    assert log[-1]["outputs"] == [True] * 8 and log[0]["relays"] == [True, False]
    assert any(r["motor4"] > 0.05 for r in log) and any(r["motor4"] == 0 for r in log)
    assert all(len(r["scan"]["ranges"]) == 682 and len(r["distances"]) == 9 for r in log)
    pictures = [r for r in log if "camera" in r]
    assert len(pictures) == 12
    for r in pictures:
        assert Image.open(io.BytesIO(r["camera"])).format == "JPEG"
        assert Image.open(io.BytesIO(r["sensors"])).format == "PNG"
