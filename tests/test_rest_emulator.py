"""The Robotino emulator across a real process boundary, and the REST client against it.

The emulator runs as a child process (``python -m swarmsearch_env.backends.emulator
--lockstep``) on loopback; plain ``requests`` calls check the documented formats,
:class:`RobotinoClient` checks the error mapping.
"""

from __future__ import annotations

import re
import socket
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest
import requests

from swarmsearch_env.backends.emulator import Emulator, EmulatorConfig, EmulatorProcess
from swarmsearch_env.backends.rest import MalformedReply, RobotinoClient, RobotUnreachable

ROBOTS = ["robot_1", "robot_3"]


def free_port_pair() -> int:
    """A loopback port p with p + 1 free too (robots listen on base_port + index)."""
    for _ in range(50):
        with socket.socket() as a:
            a.bind(("127.0.0.1", 0))
            port = a.getsockname()[1]
            if port >= 65535:
                continue
            with socket.socket() as b:
                try:
                    b.bind(("127.0.0.1", port + 1))
                except OSError:
                    continue
        return port
    raise RuntimeError("no two consecutive free ports")


@pytest.fixture(scope="module")
def emulator() -> Iterator[EmulatorProcess]:
    process = EmulatorProcess("paper-interaction-4", ROBOTS, base_port=free_port_pair(),
                              lockstep=True)
    try:
        yield process.start()
    finally:
        process.stop()


@pytest.fixture(autouse=True)
def no_faults(request: pytest.FixtureRequest) -> Iterator[None]:
    """Every test leaves the shared emulator without faults."""
    yield
    if "emulator" in request.fixturenames:
        for url in request.getfixturevalue("emulator").urls.values():
            requests.post(f"{url}/emulator/faults", timeout=2,
                          json={"latency": 0, "jitter": 0, "drop": 0, "malformed": 0,
                                "silent": False})


def step(url: str, steps: int = 1) -> float:
    reply = requests.post(f"{url}/emulator/step", json={"steps": steps}, timeout=5)
    reply.raise_for_status()
    return reply.json()["time"]


def odometry(url: str) -> list:
    return requests.get(f"{url}/data/odometry", timeout=2).json()


def test_ready_lines_give_base_port_plus_index_on_loopback(emulator: EmulatorProcess) -> None:
    ports = [int(emulator.urls[name].rsplit(":", 1)[1]) for name in ROBOTS]
    assert ports[1] == ports[0] + 1
    assert all(emulator.urls[name].startswith("http://127.0.0.1:") for name in ROBOTS)


def test_server_binds_loopback_by_default() -> None:
    with Emulator("paper-interaction-4", ["robot_1"], lockstep=True) as emu:
        assert emu.host == "127.0.0.1"
        assert emu.addresses["robot_1"][0] == "127.0.0.1"


def test_documented_formats(emulator: EmulatorProcess) -> None:
    url = emulator.urls["robot_1"]
    odo = odometry(url)
    assert isinstance(odo, list) and len(odo) == 7
    assert all(isinstance(v, float) for v in odo[:6])
    assert isinstance(odo[6], int) and not isinstance(odo[6], bool)

    distances = requests.get(f"{url}/data/distancesensorarray?sid=test", timeout=2).json()
    assert len(distances) == 9 and all(0.04 <= d <= 0.30 for d in distances)

    bumper = requests.get(f"{url}/data/bumper", timeout=2).json()
    assert set(bumper) == {"value"} and isinstance(bumper["value"], bool)

    power = requests.get(f"{url}/data/powermanagement", timeout=2).json()
    assert isinstance(power, dict) and power["batteryLow"] is False
    assert power["voltage"] > 20

    pose = requests.get(f"{url}/data/pose", timeout=2).json()
    assert set(pose) == {"x", "y", "phi", "errx", "erry", "errphi", "seq"}
    truth = requests.get(f"{url}/emulator/truth", timeout=2).json()
    assert abs(pose["x"] - truth["x"]) < 0.05 and abs(pose["y"] - truth["y"]) < 0.05


def test_forward_command_moves_odometry_forward(emulator: EmulatorProcess) -> None:
    url = emulator.urls["robot_1"]
    client = RobotinoClient(url)
    client.reset_odometry()
    before_truth = client.emulator_truth()
    seq0 = odometry(url)[6]
    steps = 20  # 2 s
    for _ in range(steps):
        assert requests.post(f"{url}/data/omnidrive", json=[0.2, 0, 0], timeout=2).ok
        step(url)
    x, y, phi, vx, vy, omega, seq = odometry(url)
    assert seq == seq0 + steps
    # 0.2 m/s for 2 s, less the speed-up of the drive (time constant ~0.1 s)
    assert x == pytest.approx(0.2 * steps * 0.1, abs=0.05)
    assert abs(y) < 0.01 and abs(phi) < 0.02
    assert vx == pytest.approx(0.2, abs=0.01)
    # robot_1 starts facing +y in the arena: the truth moved up by as much
    truth = client.emulator_truth()
    assert truth["y"] - before_truth["y"] == pytest.approx(x, abs=0.01)
    requests.post(f"{url}/data/omnidrive", json=[0, 0, 0], timeout=2)
    step(url, 10)
    client.close()


def test_watchdog_stops_the_drive_after_0_2_s_of_sim_time(emulator: EmulatorProcess) -> None:
    url = emulator.urls["robot_3"]  # turning on the spot: nothing in the way
    for _ in range(10):
        requests.post(f"{url}/data/omnidrive", json=[0, 0, 1.0], timeout=2)
        step(url)
    # the last command came 0.1 s ago; the drive holds it until 0.2 s have passed
    step(url)
    assert odometry(url)[5] > 0.95
    step(url)  # from 0.2 s on the drive is commanded zero and brakes
    assert odometry(url)[5] < 0.6
    step(url, 10)
    assert abs(odometry(url)[5]) < 0.05


def test_bad_requests_get_client_errors(emulator: EmulatorProcess) -> None:
    url = emulator.urls["robot_1"]
    omnidrive = f"{url}/data/omnidrive"
    json_header = {"Content-Type": "application/json"}
    assert requests.post(omnidrive, data="[0.2, 0", headers=json_header, timeout=2).status_code \
        == 400
    assert requests.post(omnidrive, data="hello", timeout=2).status_code == 400
    assert requests.post(omnidrive, json=[0.2, 0], timeout=2).status_code == 400
    assert requests.post(omnidrive, data="[NaN, 0, 0]", timeout=2).status_code == 400
    assert requests.post(omnidrive, json=[True, 0, 0], timeout=2).status_code == 400
    assert requests.post(omnidrive, data="[" + " " * 5000 + "0,0,0]",
                         timeout=2).status_code == 413
    assert requests.get(f"{url}/data/nothing", timeout=2).status_code == 404
    assert requests.get(f"{url}/", timeout=2).status_code == 404
    assert requests.get(omnidrive, timeout=2).status_code == 405
    assert requests.post(f"{url}/emulator/step", json={"steps": 0}, timeout=2).status_code == 400
    assert requests.post(f"{url}/emulator/faults", json={"drop": 2}, timeout=2).status_code \
        == 400
    assert requests.post(f"{url}/emulator/faults", json={"lag": 1}, timeout=2).status_code == 400
    # still serving
    assert len(odometry(url)) == 7


def test_hostile_bodies_and_methods_get_json_client_errors(emulator: EmulatorProcess) -> None:
    url = emulator.urls["robot_1"]
    huge = "9" * 400  # valid JSON, too large for a float
    for path, body in (("/data/omnidrive", f"[{huge}, 0, 0]"), ("/data/omnidrive", "[" * 4000),
                       ("/emulator/faults", f'{{"latency": {huge}}}'),
                       ("/emulator/odometry/reset", f'{{"x": {huge}}}')):
        reply = requests.post(url + path, data=body, timeout=2)
        assert reply.status_code == 400, (path, body[:20])
        assert "error" in reply.json()
    for method in ("DELETE", "PATCH", "OPTIONS", "TRACE"):
        reply = requests.request(method, f"{url}/data/omnidrive", timeout=2)
        assert reply.status_code == 405 and reply.headers["Allow"] == "POST, PUT"
        assert "takes POST, PUT" in reply.json()["error"]
    head = requests.head(f"{url}/data/odometry", timeout=2)
    assert head.status_code == 405 and head.content == b""
    other = requests.request("BREW", f"{url}/data/odometry", timeout=2)
    assert other.status_code == 501 and "BREW" in other.json()["error"]
    # one step request holds every robot's replies while it runs: it is bounded
    reply = requests.post(f"{url}/emulator/step", json={"steps": 101}, timeout=2)
    assert reply.status_code == 400 and "1..100" in reply.json()["error"]
    assert len(odometry(url)) == 7
    assert "Traceback" not in "\n".join(emulator.output)


def test_a_client_that_drips_its_request_is_cut_off(emulator: EmulatorProcess) -> None:
    url = emulator.urls["robot_3"]
    port = int(url.rsplit(":", 1)[1])
    request = b"GET /data/odometry HTTP/1.1\r\nHost: robot\r\n\r\n"
    # a request that arrives in pieces within the deadline is answered
    with socket.create_connection(("127.0.0.1", port), timeout=3) as sock:
        sock.sendall(request[:10])
        time.sleep(0.5)
        sock.sendall(request[10:])
        assert sock.recv(1000).startswith(b"HTTP/1.1 200")
    # one byte every 0.3 s: the connection is closed 2 s after the first byte
    with socket.create_connection(("127.0.0.1", port), timeout=3) as sock:
        start = time.monotonic()
        closed_after = None
        for byte in request:
            try:
                sock.sendall(bytes([byte]))
                sock.settimeout(0.3)
                if sock.recv(1000) == b"":
                    closed_after = time.monotonic() - start
                    break
            except TimeoutError:
                continue
            except OSError:  # reset by the server
                closed_after = time.monotonic() - start
                break
    assert closed_after is not None and 1.5 < closed_after < 3.5
    assert len(odometry(url)) == 7


def test_200_clients_connecting_at_once_get_no_syn_retry(emulator: EmulatorProcess) -> None:
    url = emulator.urls["robot_1"]
    port = int(url.rsplit(":", 1)[1])
    clients = 200
    barrier = threading.Barrier(clients)
    latencies: list[float] = []

    def client() -> None:
        barrier.wait()
        start = time.monotonic()
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=5) as sock:
                # the connect alone: the kernel completes it from the listen backlog, so a
                # busy machine's slow replies do not count, a SYN dropped and retried does
                connected = time.monotonic() - start
                sock.sendall(b"GET /data/bumper HTTP/1.1\r\nHost: robot\r\n"
                             b"Connection: close\r\n\r\n")
                if sock.recv(1000).startswith(b"HTTP/1.1 200"):
                    latencies.append(connected)
        except OSError:
            pass

    threads = [threading.Thread(target=client) for _ in range(clients)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert len(latencies) == clients
    # a SYN dropped by a full listen backlog is retried by the client after 1 s
    assert max(latencies) < 0.9


def test_malformed_fault_gives_malformed_reply(emulator: EmulatorProcess) -> None:
    url = emulator.urls["robot_3"]
    with RobotinoClient(url) as client:
        client.odometry()
        assert client.emulator_faults(malformed=1.0)["malformed"] == 1.0
        with pytest.raises(MalformedReply):
            client.odometry()
        with pytest.raises(MalformedReply):
            client.distances()
        client.emulator_faults(malformed=0.0)
        assert client.odometry().seq >= 0


def test_silent_fault_gives_unreachable_within_the_timeout(emulator: EmulatorProcess) -> None:
    url = emulator.urls["robot_3"]
    with RobotinoClient(url, timeout=0.25) as client:
        client.emulator_faults(silent=True)
        start = time.monotonic()
        with pytest.raises(RobotUnreachable) as info:
            client.odometry()
        assert info.value.timed_out
        assert time.monotonic() - start < 0.25 + 0.25
        client.emulator_faults(silent=False)
        assert client.odometry().seq >= 0  # reconnects transparently


def test_dropped_connections_give_unreachable_then_reconnect(emulator: EmulatorProcess) -> None:
    url = emulator.urls["robot_3"]
    with RobotinoClient(url) as client:
        client.bumper()
        client.emulator_faults(drop=1.0)
        with pytest.raises(RobotUnreachable) as info:
            client.bumper()
        assert not info.value.timed_out
        client.emulator_faults(drop=0.0)
        assert client.bumper() in (True, False)


def test_latency_fault_delays_replies(emulator: EmulatorProcess) -> None:
    url = emulator.urls["robot_3"]
    with RobotinoClient(url, timeout=1.0) as client:
        client.emulator_faults(latency=0.15)
        start = time.monotonic()
        client.odometry()
        assert time.monotonic() - start >= 0.15


def test_closed_port_is_unreachable() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(RobotUnreachable):
        RobotinoClient(f"http://127.0.0.1:{port}").odometry()


def test_distances_in_volts_are_converted_to_metres() -> None:
    quiet = EmulatorConfig(ir_noise_volts=0.0)
    volts = EmulatorConfig(ir_noise_volts=0.0, distance_units="volts")
    with Emulator("paper-interaction-4", ["robot_1"], config=quiet, lockstep=True) as a, \
            Emulator("paper-interaction-4", ["robot_1"], config=volts, lockstep=True) as b:
        metres = RobotinoClient(a.urls["robot_1"]).distances()
        raw = RobotinoClient(b.urls["robot_1"]).distances()
        converted = RobotinoClient(b.urls["robot_1"], distance_units="volts").distances()
    assert np.any(metres < 0.25)  # something in range, so the check means something
    assert not np.allclose(raw, metres)
    np.testing.assert_allclose(converted, metres, atol=1e-9)


def test_reset_puts_the_fleet_back_to_its_start_and_reseeds_the_noise() -> None:
    with Emulator("paper-interaction-4", ROBOTS, lockstep=True) as emu:
        url = emu.urls["robot_1"]
        start = requests.get(f"{url}/emulator/truth", timeout=2).json()

        def drive() -> tuple[list, list]:
            for _ in range(15):
                requests.post(f"{url}/data/omnidrive", json=[0.2, 0.1, 0.3], timeout=2)
                step(url)
            return odometry(url), requests.get(f"{url}/data/distancesensorarray",
                                               timeout=2).json()

        reply = requests.post(f"{url}/emulator/reset", json={"seed": 7}, timeout=2).json()
        assert reply == {"time": 0.0, "steps": 0, "robots": ROBOTS}
        first = drive()
        assert first[0][6] == 15 and first[0][0] > 0.1
        # through the other robot's port, twice: the whole fleet, the same as once
        for _ in range(2):
            requests.post(f"{emu.urls['robot_3']}/emulator/reset", json={"seed": 7}, timeout=2)
        truth = requests.get(f"{url}/emulator/truth", timeout=2).json()
        assert truth == {**start, "time": 0.0}
        assert odometry(url) == [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0]
        assert drive() == first  # same seed, same noise: bit for bit
        RobotinoClient(url).emulator_reset(8)
        assert drive()[0] != first[0]  # another seed, other odometry noise
        for bad in ({"seed": -1}, {"seed": 1.5}, {"seed": True}, {"steps": 1}, [1]):
            assert requests.post(f"{url}/emulator/reset", json=bad, timeout=2).status_code == 400


def test_reset_is_refused_in_real_time() -> None:
    with Emulator("paper-interaction-4", ["robot_1"]) as emu:
        reply = requests.post(f"{emu.urls['robot_1']}/emulator/reset", json={}, timeout=2)
        assert reply.status_code == 409 and "--lockstep" in reply.json()["error"]


def test_an_emulated_robot_takes_parameter_overrides() -> None:
    """An emulated robot can be given a drive other than the simulated default."""
    with Emulator("paper-interaction-4", ["robot_3", "robot_1"], lockstep=True,
                  params={"robot_3": {"drive_delay": 0.3, "mass": 15.0}}) as emu:
        assert emu.fleet.params[0].drive_delay == 0.3 and emu.fleet.params[0].mass == 15.0
        assert emu.fleet.params[1].drive_delay == 0.0  # the other robot keeps the scenario's
        late, on_time = (RobotinoClient(emu.urls[name]) for name in ("robot_3", "robot_1"))
        for _ in range(2):
            late.set_omnidrive(0.0, 0.0, 1.0)
            on_time.set_omnidrive(0.0, 0.0, 1.0)
            emu.step(1)
        assert abs(late.odometry().omega) < 1e-9  # 0.2 s in, the command has not arrived
        assert on_time.odometry().omega > 0.3
        emu.reset()  # a reset keeps the overrides
        assert emu.fleet.params[0].drive_delay == 0.3
    with pytest.raises(ValueError, match="robot_2.*not emulated"):
        Emulator("paper-interaction-4", ["robot_1"], lockstep=True,
                 params={"robot_2": {"mass": 12.0}})
    with pytest.raises(ValueError, match="masss.*did you mean 'mass'"):
        Emulator("paper-interaction-4", ["robot_1"], lockstep=True,
                 params={"robot_1": {"masss": 12.0}})


def test_emulate_params_files_are_checked_naming_file_and_field(tmp_path, capsys) -> None:
    from swarmsearch_env.backends.emulator import _params_overrides, main

    good = tmp_path / "drive.yaml"
    good.write_text("mass: 13.5\ndrive_delay: 0.15\n")
    assert _params_overrides([str(good)], "paper-interaction-4", ["robot_1", "robot_3"]) == {
        "robot_1": {"mass": 13.5, "drive_delay": 0.15},
        "robot_3": {"mass": 13.5, "drive_delay": 0.15}}
    assert _params_overrides([f"3={good}"], "paper-interaction-4", ["robot_1", "robot_3"]) == {
        "robot_3": {"mass": 13.5, "drive_delay": 0.15}}
    bad = tmp_path / "bad.yaml"
    for text, expected in (("mass: 12\nfriction: 0.1\n", "bad.yaml: friction: .*unknown robot"),
                           ("drive_delay: -1\n", "bad.yaml: drive_delay: -1.0: .*>= 0"),
                           ("- 1\n", "bad.yaml: .*expected a mapping")):
        bad.write_text(text)
        with pytest.raises(SystemExit):
            main(["--scenario", "paper-interaction-4", "--robots", "robot_1", "--params",
                  str(bad), "--base-port", "0"])
        assert re.search(expected, capsys.readouterr().err), text
    with pytest.raises(SystemExit):
        main(["--scenario", "paper-interaction-4", "--robots", "robot_1", "--params",
              f"robot_2={good}", "--base-port", "0"])
    assert "robot_2 is not emulated here" in capsys.readouterr().err
