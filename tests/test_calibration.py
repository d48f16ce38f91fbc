"""``swarmsearch calibrate``: identify a robot's drive through its REST interface.

Against a lockstep emulator whose robot has a hidden drive (mass, friction and controller
perturbed by up to 30 %, a 0.15 s command delay), the calibration must recover what the
response identifies, say what it cannot, write params a scenario takes, and never leave a
robot moving.
"""

from __future__ import annotations

import json
import socket
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from swarmsearch_env.backends.emulator import Emulator, EmulatorConfig, Faults, OdometryNoise
from swarmsearch_env.backends.rest import RobotinoClient
from swarmsearch_env.calibration import Excitation, Recording, command_grid, fit, read_recording
from swarmsearch_env.cli import main
from swarmsearch_env.robotino import make_params
from swarmsearch_env.scenario import Arena, Box, RobotSpec, Scenario, load_robot_params
from swarmsearch_env.world import World

# the hidden drive: each perturbed figure moved by 25-30 % from the default, and the delay
HIDDEN = {"mass": 11.0 * 1.3, "viscous_friction": 2.3e-5 * 0.75, "coulomb_friction": 7.5e-3 * 1.25,
          "speed_kp": 0.6 * 0.75, "speed_ki": 6.0 * 1.25, "drive_delay": 0.15}
TRUTH = make_params("robotino2", HIDDEN)
LAB = Scenario(name="lab", arena=Arena(4.0, 4.0), robots=(RobotSpec("robot_1", (0.0, 0.0, 0.0)),))
ARGS = ["--free-area", "1.7x1.4", "--lockstep"]


def true_value(name: str) -> float:
    return TRUTH.yaw_inertia_value if name == "yaw_inertia" else getattr(TRUTH, name)


def calibrate(tmp: Path, url: str, *extra: str) -> tuple[int, dict]:
    out = tmp / "robot.yaml"
    code = main(["calibrate", "--real", url, "--out", str(out), *ARGS, *extra])
    report = tmp / "robot.report.json"
    return code, json.loads(report.read_text()) if report.exists() else {}


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict]:
    """The CLI against a noise-free and a noisy (1 %) emulator of the hidden drive."""
    results = {}
    for name, noise in (("clean", 0.0), ("noisy", 0.01)):
        tmp = tmp_path_factory.mktemp(name)
        config = EmulatorConfig(odometry=OdometryNoise(relative_noise=noise))
        with Emulator(LAB, ["robot_1"], lockstep=True, config=config, seed=3,
                      params={"robot_1": HIDDEN}) as emu:
            code, report = calibrate(tmp, emu.urls["robot_1"])
        results[name] = {"code": code, "report": report, "dir": tmp}
    yield results


def test_calibration_recovers_each_identifiable_parameter_within_10_percent(calibrated) -> None:
    clean = calibrated["clean"]
    assert clean["code"] == 0
    fitted = clean["report"]["fitted"]
    assert set(fitted) == {"drive_delay", "mass", "yaw_inertia", "speed_kp", "speed_ki",
                           "coulomb_friction"}
    for name, entry in fitted.items():
        assert entry["value"] == pytest.approx(true_value(name), rel=0.10), name
    # viscous friction only adds to the back-EMF, the one known force scale: not identified,
    # said why, and its default kept
    why = clean["report"]["not_identified"]["viscous_friction"]
    assert why["default"] == 2.3e-5 and "uncertainty" in why["why"]
    params = load_robot_params(clean["dir"] / "robot.yaml")  # what a scenario takes
    assert "viscous_friction" not in params
    assert params == pytest.approx({n: e["value"] for n, e in fitted.items()}, rel=1e-9)
    assert clean["report"]["duration_s"] < 60.0  # under a minute of robot time
    for suffix in (".heldout.png", ".record.json"):
        assert (clean["dir"] / f"robot{suffix}").stat().st_size > 1000


def test_a_robot_with_the_fitted_drive_follows_a_new_sequence_within_3_cm(calibrated) -> None:
    params = load_robot_params(calibrated["clean"]["dir"] / "robot.yaml")
    # a held-out sequence the calibration never drove (another seed), 10 s
    commands, heldout, _ = Excitation(seed=99).commands()
    commands = commands[heldout][:100]
    with Emulator(LAB, ["robot_1"], lockstep=True, params={"robot_1": HIDDEN}) as emu:
        client = RobotinoClient(emu.urls["robot_1"])
        truth = []
        for command in commands:
            client.set_omnidrive(*command)
            emu.step(1)
            t = client.emulator_truth()
            truth.append((t["x"], t["y"]))
    tracks = {}
    for name, overrides in (("fitted", params), ("default", {})):
        world = World(LAB, params=[make_params("robotino2", overrides)])
        track = []
        for command in commands:
            world.step(np.array([command]))
            track.append(world.poses[0, :2].copy())
        tracks[name] = np.max(np.hypot(*(np.array(track) - np.array(truth)).T))
    print(f"track error over 10 s: fitted {tracks['fitted']:.4f} m, "
          f"default {tracks['default']:.4f} m")
    assert tracks["fitted"] < 0.03
    assert tracks["fitted"] < tracks["default"] / 3
    # the report gives both, measured against the odometry of its own held-out part
    error = calibrated["clean"]["report"]["heldout_track_error_m"]
    assert error["fitted"] < 0.03 and error["fitted"] < error["default"]


def test_with_odometry_noise_the_fit_converges_and_reports_wider_uncertainty(calibrated) -> None:
    clean, noisy = calibrated["clean"]["report"], calibrated["noisy"]["report"]
    assert calibrated["noisy"]["code"] == 0
    assert set(noisy["fitted"]) == set(clean["fitted"])
    for name, entry in noisy["fitted"].items():
        assert entry["value"] == pytest.approx(true_value(name), rel=0.15), name
        assert entry["std"] > 10 * clean["fitted"][name]["std"], name
        # the truth within 3 sigma (+ the 1.5 % the viscous friction's default costs)
        assert abs(entry["value"] - true_value(name)) < 3 * entry["std"] + 0.015 * abs(
            true_value(name)) + 1e-3, name
    assert noisy["residual_spread_over_nominal_noise"] > 0.1


def test_fitting_a_recording_again_gives_the_same_values(calibrated, tmp_path) -> None:
    record = calibrated["clean"]["dir"] / "robot.record.json"
    assert isinstance(read_recording(record), Recording)
    out = tmp_path / "again.yaml"
    assert main(["calibrate", "--from-record", str(record), "--out", str(out)]) == 0
    again = json.loads((tmp_path / "again.report.json").read_text())["fitted"]
    for name, entry in calibrated["clean"]["report"]["fitted"].items():
        assert again[name]["value"] == pytest.approx(entry["value"], rel=1e-6)


def test_an_obstacle_in_the_way_stops_the_robot_and_nothing_is_written(tmp_path, capsys) -> None:
    # a box 0.45 m ahead: out of IR range at the start, in the way of the 0.3 m/s x steps
    boxed = Scenario(name="boxed", arena=Arena(4.0, 4.0), robots=LAB.robots,
                     obstacles=(Box(center=(0.75, 0.0), size=(0.2, 1.0)),))
    with Emulator(boxed, ["robot_1"], lockstep=True) as emu:
        code, _ = calibrate(tmp_path, emu.urls["robot_1"])
        assert code == 1
        assert "IR distance" in capsys.readouterr().err
        np.testing.assert_array_equal(emu.fleet.commands[0], 0.0)  # commanded to stop
        assert np.abs(emu.fleet.world.velocities[0]).max() < 0.01  # and at rest
    assert list(tmp_path.iterdir()) == []


def test_a_robot_that_stops_answering_ends_the_calibration_cleanly(tmp_path, capsys) -> None:
    with Emulator(LAB, ["robot_1"], lockstep=True) as emu:
        server = emu._servers[0]
        done = threading.Event()

        def go_silent() -> None:  # mid-way through the x steps
            while not done.wait(0.001):
                if emu.fleet.steps >= 40:
                    server.faults = Faults(silent=True)
                    return

        watcher = threading.Thread(target=go_silent, daemon=True)
        watcher.start()
        try:
            code, _ = calibrate(tmp_path, emu.urls["robot_1"], "--timeout", "0.1")
        finally:
            done.set()
            watcher.join()
        err = capsys.readouterr().err
        assert code == 1 and "stopped answering" in err and "nothing was written" in err
        assert emu.fleet.world.velocities[0].any()  # it was moving when it went silent
        server.faults = Faults()
        emu.step(10)  # no command came through: the watchdog has stopped the drive
        assert np.abs(emu.fleet.world.velocities[0]).max() < 0.005
    assert list(tmp_path.iterdir()) == []


def test_bad_input_is_a_clear_error_naming_it(tmp_path, capsys) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        closed = f"http://127.0.0.1:{s.getsockname()[1]}"
    out = str(tmp_path / "robot.yaml")
    assert main(["calibrate", "--real", closed, "--out", out, "--free-area", "2",
                 "--wait", "0.5"]) == 1
    assert f"{closed} does not answer" in capsys.readouterr().err
    # refused before it connects: the area the excitation needs is said
    assert main(["calibrate", "--real", closed, "--out", out, "--free-area", "1.2x1"]) == 2
    assert "too small for the excitation: it needs 1.58 x 1.33 m" in capsys.readouterr().err
    assert main(["calibrate", "--real", closed, "--out", out, "--free-area", "1.2x1",
                 "--max-speed", "0.1", "--max-turn-rate", "1.0",
                 "--wait", "0"]) == 1  # a gentler one fits
    capsys.readouterr()
    bad = tmp_path / "bad.yaml"
    bad.write_text("mass: 12\nfrition: 0.1\n")
    assert main(["calibrate", "--real", closed, "--out", out, "--free-area", "2",
                 "--params", str(bad)]) == 2
    assert "bad.yaml: frition: 0.1: unknown robot parameter" in capsys.readouterr().err
    assert main(["calibrate", "--out", out]) == 2
    assert "--real URL" in capsys.readouterr().err
    assert main(["calibrate", "--real", closed, "--out", out]) == 2  # no --free-area
    assert "--free-area is required with --real" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == [bad]


def test_the_excitation_is_short_bounded_and_returns_to_the_start() -> None:
    ex = Excitation()
    assert ex.duration < 40.0
    track = ex.nominal_track()
    np.testing.assert_allclose(track[-1], 0.0, atol=1e-9)
    assert np.abs(track[:, :2]).max() < 0.5
    commands, heldout, _ = ex.commands()
    assert heldout.sum() * ex.period >= 10.0 and not heldout[: len(heldout) // 2].any()
    assert np.abs(commands[:, :2]).max() <= 0.3 + 1e-12 and np.abs(commands[:, 2]).max() <= 1.8


def test_the_replayed_commands_stop_with_the_watchdog() -> None:
    recording = Recording(
        url="x", lockstep=False, period=0.1, command_times=np.array([0.0, 0.1, 0.45]),
        commands=np.array([[0.1, 0, 0], [0.2, 0, 0], [0.3, 0, 0]]),
        command_heldout=np.zeros(3, bool), sample_times=np.array([0.7]),
        odometry=np.zeros((1, 7)), heldout=np.zeros(1, bool), bumper=np.zeros(3, bool),
        ir_min=np.ones(3), current=np.zeros(3))
    starts, grid = command_grid(recording, 0.05)
    held = {round(t, 2): v for t, v in zip(starts, grid[:, 0], strict=True)}
    assert held[0.0] == 0.1 and held[0.1] == 0.2 and held[0.25] == 0.2
    assert held[0.3] == 0.0 and held[0.4] == 0.0  # 0.2 s after the last command: stopped
    assert held[0.45] == 0.3 and held[0.65] == 0.0


def test_fit_refuses_a_robot_that_did_not_move() -> None:
    commands, heldout, _ = Excitation().commands()
    k = len(commands)
    still = Recording(
        url="x", lockstep=True, period=0.1, command_times=np.arange(k) * 0.1, commands=commands,
        command_heldout=heldout, sample_times=np.arange(1, k + 1) * 0.1,
        odometry=np.zeros((k, 7)), heldout=heldout, bumper=np.zeros(k, bool),
        ir_min=np.ones(k), current=np.zeros(k))
    with pytest.raises(RuntimeError, match="did not move"):
        fit(still)


def test_a_drive_without_delay_fits_within_the_parameter_bounds(tmp_path) -> None:
    """Only the mass hidden (14 kg), no delay: the delay's fit meets its bound at 0 and the
    fit ends with params a scenario takes (it ended in "drive_delay must be ... >= 0")."""
    with Emulator(LAB, ["robot_1"], lockstep=True, seed=0,
                  params={"robot_1": {"mass": 14.0}}) as emu:
        code, report = calibrate(tmp_path, emu.urls["robot_1"])
    assert code == 0, report
    fitted = load_robot_params(tmp_path / "robot.yaml")
    assert fitted.get("drive_delay", 0.0) >= 0.0
    assert abs(fitted["mass"] / 14.0 - 1.0) < 0.10


def test_a_bad_recording_or_out_names_the_file(tmp_path, capsys) -> None:
    out = str(tmp_path / "robot.yaml")
    keys = tmp_path / "keys.json"
    keys.write_text('{"url": "http://robot"}')
    for record, said in ((tmp_path / "none.json", "no such file"),
                         (keys, "not a recording of swarmsearch calibrate (no"),
                         ("/etc/passwd", "not a recording of swarmsearch calibrate (not JSON")):
        assert main(["calibrate", "--from-record", str(record), "--out", out]) == 2
        err = capsys.readouterr().err
        assert f"--from-record {record}: {said}" in err, err
    assert main(["calibrate", "--from-record", str(keys), "--out", ""]) == 2
    assert "--out is empty" in capsys.readouterr().err


def test_a_robot_that_answers_late_is_waited_for() -> None:
    """The README's recipe starts the emulator in the background and calibrates at once: the
    first requests are refused while it starts, and the calibration waits for it (here up to
    its first check, a bumper this stand-in reports pressed, so that the test stops there)."""
    from swarmsearch_env.backends.rest import RobotUnreachable
    from swarmsearch_env.calibration import CalibrationError, record

    class Late:
        """A robot whose first two odometry requests find nobody listening."""

        def __init__(self) -> None:
            self.refused = 0
            self.base_url = "http://late"

        def odometry(self):
            if self.refused < 2:
                self.refused += 1
                raise RobotUnreachable("connection refused")
            return None

        def bumper(self) -> bool:
            return True

        def distances(self):
            return np.full(9, 0.3)

    late = Late()
    with pytest.raises(CalibrationError, match="bumper is pressed"):
        record(late, Excitation.scaled(0.2, 1.0), lockstep=True, wait=5.0)
    assert late.refused == 2
    with pytest.raises(CalibrationError, match="does not answer"):
        record(Late(), Excitation.scaled(0.2, 1.0), lockstep=True, wait=0.0)
