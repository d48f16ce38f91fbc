"""The rest of the Robotino REST interface in the emulator: power, chargers, I/O, versions,
services, laser scan, camera, odometry options, and what to do about port 80."""

from __future__ import annotations

import errno
import io
from collections.abc import Iterator

import numpy as np
import pytest
import requests
from PIL import Image

from swarmsearch_env.backends import emulator as emulator_module
from swarmsearch_env.backends.emulator import Emulator, EmulatorConfig
from swarmsearch_env.backends.proxy import RealRobotProxy
from swarmsearch_env.backends.rest import RobotinoClient
from swarmsearch_env.sensors import LaserScanner, LaserSpec


@pytest.fixture(scope="module")
def robot() -> Iterator[str]:
    with Emulator("paper-interaction-4", ["robot_1", "robot_3"], lockstep=True) as emu:
        yield emu.urls["robot_1"]


def get(url: str, path: str, sid: bool) -> requests.Response:
    reply = requests.get(url + path, params={"sid": "lab"} if sid else None, timeout=5)
    assert reply.status_code == 200, (path, reply.text)
    return reply


def is_bools(value: object, n: int) -> bool:
    return isinstance(value, list) and len(value) == n and all(isinstance(v, bool) for v in value)


@pytest.mark.parametrize("sid", [False, True])
def test_every_endpoint_answers_in_its_documented_shape(robot: str, sid: bool) -> None:
    power = get(robot, "/data/powermanagement", sid).json()
    assert set(power) == {"voltage", "current", "ext_power", "num_chargers", "batteryType",
                          "batteryLow", "batteryLowShutdownCounter"}
    assert 24.0 < power["voltage"] <= 24.5 and power["batteryLow"] is False
    assert power["current"] > 0.5 and power["batteryType"] == "Pb"
    for number in (0, 1):
        charger = get(robot, f"/data/charger{number}", sid).json()
        assert set(charger) == {"chargerNumber", "time", "batteryVoltage", "chargingCurrent",
                                "bat1temp", "bat2temp", "state_number", "state", "version"}
        assert charger["chargerNumber"] == number
        assert charger["batteryVoltage"] == pytest.approx(power["voltage"], abs=0.05)
    assert isinstance(get(robot, "/data/festoolcharger", sid).json(), dict)
    assert set(get(robot, "/data/poweroutputcurrent", sid).json()) == {"current"}
    analog = get(robot, "/data/analoginputarray", sid).json()
    assert len(analog) == 8 and all(isinstance(v, float) for v in analog)
    assert is_bools(get(robot, "/data/digitalinputarray", sid).json(), 8)
    assert is_bools(get(robot, "/data/digitaloutputstatus", sid).json(), 8)
    assert is_bools(get(robot, "/data/relaystatus", sid).json(), 2)
    info = get(robot, "/data/controllerinfo", sid).json()
    assert set(info) == {"TYPE", "payload"} and set(info["payload"]) == {"hardware", "software"}
    assert isinstance(get(robot, "/data/imageversion", sid).json()["version"], str)
    groups = get(robot, "/data/services", sid).json()
    services = [s for g in groups for s in g["_children"]]
    assert {"id", "name", "activation", "active", "load", "sub"} <= set(services[0])
    assert all(s["activation"] in ("true", "false") for s in services)
    status = get(robot, f"/data/servicestatus/{services[0]['name']}", sid).json()
    assert isinstance(status, list) and all(isinstance(line, str) for line in status)
    scan = get(robot, "/data/scan0", sid).json()
    assert set(scan) == {"seq", "stamp", "angle_min", "angle_max", "angle_increment",
                         "time_increment", "scan_time", "range_min", "range_max", "ranges",
                         "intensities"}
    n = len(scan["ranges"])
    assert n == len(scan["intensities"]) == 682
    assert scan["angle_min"] + (n - 1) * scan["angle_increment"] == pytest.approx(
        scan["angle_max"])
    assert all(v == 0.0 or scan["range_min"] <= v <= scan["range_max"] for v in scan["ranges"])
    for path, kind, fmt in (("/cam0", "image/jpeg", "JPEG"), ("/sensorimage", "image/png", "PNG")):
        reply = get(robot, path, sid)
        assert reply.headers["Content-Type"] == kind
        picture = Image.open(io.BytesIO(reply.content))
        assert picture.format == fmt and picture.size[0] >= 160
    assert Image.open(io.BytesIO(get(robot, "/cam0", sid).content)).size == (320, 240)


def test_outputs_are_a_state_that_clients_set_and_read_back(robot: str) -> None:
    def post(path: str, body: object) -> None:
        reply = requests.post(robot + path, json=body, timeout=2)
        assert reply.status_code == 200, reply.text

    post("/data/digitaloutputarray", [True, False] * 4)
    post("/data/digitaloutput", {"num": 1, "val": True})
    requests.put(robot + "/data/digitaloutput", json={"num": 0, "val": 0}, timeout=2)
    assert get(robot, "/data/digitaloutputstatus", False).json() == [False, True] + [
        True, False] * 3
    post("/data/relayarray", [False, True])
    post("/data/relay", {"num": 0, "val": True})
    assert get(robot, "/data/relaystatus", True).json() == [True, True]
    # the lab's wiring sets the inputs
    post("/emulator/io", {"analog": [1.5] + [0.0] * 7, "digital": [True] + [False] * 7})
    assert get(robot, "/data/analoginputarray", False).json()[0] == 1.5
    assert get(robot, "/data/digitalinputarray", False).json()[0] is True
    # the power output's motor draws current from the drive motor model, more with more volts
    post("/data/poweroutput", {"value": 40})
    requests.post(robot + "/emulator/step", json={"steps": 1}, timeout=2)
    low = get(robot, "/data/poweroutputcurrent", False).json()["current"]
    post("/data/poweroutput", {"value": -100})
    requests.post(robot + "/emulator/step", json={"steps": 1}, timeout=2)
    full = get(robot, "/data/poweroutputcurrent", False).json()["current"]
    assert 0.1 < low < -full < 1.0  # a free-running GR 42x25: friction current only
    post("/data/poweroutput", {"value": 0})


@pytest.mark.parametrize(("path", "body"), [
    ("/data/digitaloutput", {"num": 8, "val": True}),
    ("/data/digitaloutput", {"num": 1}),
    ("/data/digitaloutput", {"num": 1.5, "val": True}),
    ("/data/digitaloutput", {"num": 1, "val": "on"}),
    ("/data/digitaloutput", [1, True]),
    ("/data/digitaloutputarray", [True] * 7),
    ("/data/digitaloutputarray", [2] * 8),
    ("/data/relay", {"num": 2, "val": False}),
    ("/data/relayarray", {"relays": [True, False]}),
    ("/data/poweroutput", {"value": 101}),
    ("/data/poweroutput", {"value": "50"}),
    ("/data/poweroutput", 50),
    ("/emulator/io", {"analog": [11.0] * 8}),
    ("/emulator/io", {"voltages": [1.0] * 8}),
    ("/emulator/battery", {"state_of_charge": 2}),
])
def test_bad_bodies_get_400_json(robot: str, path: str, body: object) -> None:
    reply = requests.post(robot + path, json=body, timeout=2)
    assert reply.status_code == 400 and "error" in reply.json()


def test_bad_paths_and_services_get_json_and_the_connection_stays(robot: str) -> None:
    with requests.Session() as session:
        for path, status in (("/data/servicestatus/no-such-service", 404),
                             ("/data/servicestatus/bad%20name", 400),
                             ("/data/servicestatus/", 400), ("/data/scan1", 404),
                             ("/cam1", 404), ("/data/charger2", 404)):
            reply = session.get(robot + path, params={"sid": "x"}, timeout=2)
            assert reply.status_code == status and "error" in reply.json(), path
        for path in ("/data/scan0", "/cam0", "/data/relaystatus"):
            assert session.post(robot + path, json=[], timeout=2).status_code == 405
        assert session.post(robot + "/data/relayarray", data="[true,", timeout=2).status_code \
            == 400
        assert len(session.get(robot + "/data/odometry", timeout=2).json()) == 7


def test_scan0_is_the_laser_scanner_of_the_model_with_zero_for_no_return() -> None:
    spec = LaserSpec(resolution=0.05, noise_std=0.0, max_range=1.5)
    config = EmulatorConfig(laser=spec, ir_noise_volts=0.0)
    with Emulator("paper-interaction-4", ["robot_1"], lockstep=True, config=config) as emu:
        fleet = emu.fleet
        scan = requests.get(emu.urls["robot_1"] + "/data/scan0", timeout=2).json()
        want = LaserScanner(spec, 1).scan(fleet.world.poses, fleet.geometry,
                                          fleet.world.body_radius)[0]
    ranges = np.array(scan["ranges"])
    assert ranges.size == spec.n_beams and scan["range_max"] == 1.5
    assert np.any(ranges == 0.0) and np.any(ranges > 0.0)  # some beams see nothing in 1.5 m
    np.testing.assert_allclose(ranges, np.where(want >= 1.5, 0.0, want), atol=1e-4)


def test_odometry_rate_and_counter_are_configurable_and_the_proxy_reads_both() -> None:
    fast = EmulatorConfig(odometry_rate=50.0)  # 5 updates per 0.1 s control period
    slow = EmulatorConfig(odometry_rate=5.0, odometry_counter="timestamp-ms")
    seconds = EmulatorConfig(odometry_counter="timestamp-s")
    with Emulator("paper-interaction-4", ["robot_1"], lockstep=True, config=fast) as a, \
            Emulator("paper-interaction-4", ["robot_1"], lockstep=True, config=slow) as b, \
            Emulator("paper-interaction-4", ["robot_1"], lockstep=True, config=seconds) as c:
        a.step(3)
        assert RobotinoClient(a.urls["robot_1"]).odometry().seq == 15
        client = RobotinoClient(b.urls["robot_1"], odometry_counter="timestamp-ms")
        stamps = []
        for _ in range(4):
            b.step(1)
            raw = requests.get(b.urls["robot_1"] + "/data/odometry", timeout=2).json()[6]
            stamps.append((raw, client.odometry().robot_time))
        # one update every 0.2 s: the stamp (ms of sim time) holds still in between
        assert stamps == [(0, 0.0), (200, 0.2), (200, 0.2), (400, 0.4)]
        for emu, counter in ((b, "timestamp-ms"), (c, "timestamp-s")):
            proxy = RealRobotProxy("robot_1", emu.urls["robot_1"], (0.0, 0.0, 0.0),
                                   odometry_counter=counter)
            fresh = []
            for _ in range(4):
                proxy.push()
                emu.step(2)
                fresh.append(proxy.poll())
            assert all(fresh) and proxy.stats["malformed"] == 0
            assert proxy.stats["stale"] == 0
            proxy.client.close()
        assert isinstance(requests.get(c.urls["robot_1"] + "/data/odometry",
                                       timeout=2).json()[6], float)
    with pytest.raises(ValueError, match="odometry_counter"):
        EmulatorConfig(odometry_counter="clock")


def test_port_80_refused_says_what_to_do(monkeypatch, capsys) -> None:
    def refuse(*args, **kwargs):
        raise PermissionError(errno.EACCES, "Permission denied")

    monkeypatch.setattr(emulator_module, "run_emulator", refuse)
    assert emulator_module.main(["--scenario", "paper-arena", "--robots", "robot_1",
                                 "--port", "80"]) == 1
    said = capsys.readouterr().err
    assert "cannot serve on 127.0.0.1:80" in said
    for hint in ("sudo", "setcap cap_net_bind_service=+ep", "--port 8080",
                 "iptables -t nat -A OUTPUT -o lo -p tcp --dport 80 -j REDIRECT"):
        assert hint in said
    with pytest.raises(SystemExit):
        emulator_module.main(["--help"], prog="swarmsearch emulate")
    helped = capsys.readouterr().out
    assert "swarmsearch emulate --scenario paper-arena --robots robot_1 --port 80" in helped
    assert "setcap cap_net_bind_service=+ep" in helped and "iptables" in helped
    used = OSError(errno.EADDRINUSE, "Address already in use")
    assert "another --port" in emulator_module.bind_error_help("127.0.0.1", 8081, used)


def test_one_robot_on_the_port_it_is_given() -> None:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with Emulator("paper-arena", ["robot_1"], base_port=port, lockstep=True) as emu:
        assert emu.urls == {"robot_1": f"http://127.0.0.1:{port}"}
        assert requests.get(f"http://127.0.0.1:{port}/data/bumper", timeout=2).ok
