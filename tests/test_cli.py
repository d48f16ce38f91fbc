"""The ``swarmsearch`` command as a user meets it: the main job writes what it promises."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from PIL import Image

from swarmsearch_env.cli import main


def test_scenarios_lists_the_named_scenarios(capsys) -> None:
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    for name in ("paper-arena", "paper-interaction-4", "paper-mixed-8", "open-arena", "random"):
        assert name in out


def test_run_writes_metrics_plots_and_video(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    code = main(["run", "--scenario", "paper-mixed-8", "--policy", "mechanical-pso", "--seed",
                 "0", "--out", str(out), "--max-time", "30", "--frame-every", "10"])
    assert code == 0
    metrics = json.loads((out / "metrics.json").read_text())
    for key in ("success", "search_time", "energy", "collisions_total", "path_length"):
        assert key in metrics
    assert metrics["n_robots"] == 8 and metrics["policy"] == "mechanical-pso"
    assert all(v >= 0 for v in metrics["path_length"].values())
    for name in ("trajectories.png", "velocities.png"):
        image = np.asarray(Image.open(out / name))
        assert image.shape[0] > 300 and image.std() > 10  # a real picture, not blank
    gif = Image.open(out / "search.gif")
    assert gif.n_frames >= 3


def test_run_reports_a_bad_scenario_file_naming_the_field(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\nobstacels: []\nrobots:\n  - {name: robot_1, pose: [0, 0, 0]}\n")
    result = subprocess.run(
        [sys.executable, "-m", "swarmsearch_env.cli", "run", "--scenario", str(bad),
         "--out", str(tmp_path / "o"), "--no-video"],
        capture_output=True, text=True, timeout=120,
    )
    assert result.returncode == 2
    assert "obstacels" in result.stderr and "bad.yaml" in result.stderr


def test_shielded_needs_a_learned_policy(tmp_path) -> None:
    import pytest

    from swarmsearch_env.cli import main

    with pytest.raises(SystemExit, match="learned policy"):
        main(["run", "--policy", "mechanical-pso", "--shielded", "--out", str(tmp_path)])


def test_robot_lists_take_numbers_names_and_ranges() -> None:
    import pytest

    from swarmsearch_env.cli import robot_names

    assert robot_names("1,3") == ["robot_1", "robot_3"]
    assert robot_names("robot_1, robot_3") == ["robot_1", "robot_3"]
    assert robot_names("1-4") == ["robot_1", "robot_2", "robot_3", "robot_4"]
    assert robot_names("robot_2-robot_3,5,2") == ["robot_2", "robot_3", "robot_5"]
    assert robot_names("scout") == ["scout"]
    with pytest.raises(ValueError, match="backwards"):
        robot_names("4-1")
    with pytest.raises(ValueError, match="no robots"):
        robot_names(",")


def test_preset_goes_to_make_policy_only_when_given(tmp_path, monkeypatch) -> None:
    import pytest

    import swarmsearch_env.policies as policies

    seen = []

    class Stop(Exception):
        pass

    def fake_make_policy(name, env, **params):
        seen.append(params)
        raise Stop

    monkeypatch.setattr(policies, "make_policy", fake_make_policy)
    for extra in ([], ["--preset", "paper"]):
        with pytest.raises(Stop):
            main(["run", "--scenario", "paper-arena", "--no-video", "--out", str(tmp_path),
                  *extra])
    assert seen == [{}, {"preset": "paper"}]


def run_cli(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "swarmsearch_env.cli", *args],
                          capture_output=True, text=True, timeout=300, env=env)


def test_unknown_or_incomplete_policies_are_clean_errors_listing_the_policies(
        tmp_path: Path) -> None:
    for policy in ("nosuch", "ppo", "ppo:"):
        result = run_cli("run", "--policy", policy, "--out", str(tmp_path / "o"))
        assert result.returncode == 2, policy
        assert "Traceback" not in result.stderr
        assert "levy-walk" in result.stderr and "mechanical-pso" in result.stderr
    assert not (tmp_path / "o").exists()


def test_max_time_must_be_positive(capsys) -> None:
    import pytest

    for value in ("0", "-1", "nan"):
        with pytest.raises(SystemExit) as info:
            main(["run", "--max-time", value])
        assert info.value.code == 2
        assert "--max-time" in capsys.readouterr().err


def test_a_refused_run_leaves_no_out_folder_and_a_full_one_is_not_overwritten(
        tmp_path: Path, capsys) -> None:
    out = tmp_path / "new"
    assert main(["run", "--scenario", "nosuch", "--out", str(out), "--no-video"]) == 2
    assert not out.exists()
    assert main(["run", "--scenario", "paper-arena", "--max-time", "0.05", "--out",
                 str(out)]) == 2  # refused by the env: shorter than one control step
    assert not out.exists()
    full = tmp_path / "full"
    full.mkdir()
    (full / "notes.txt").write_text("mine")
    assert main(["run", "--out", str(full), "--max-time", "1", "--no-video"]) == 2
    assert "--force" in capsys.readouterr().err
    assert sorted(p.name for p in full.iterdir()) == ["notes.txt"]
    assert main(["run", "--out", str(full), "--max-time", "1", "--no-video", "--force",
                 "--no-progress"]) == 0
    assert (full / "metrics.json").exists() and (full / "notes.txt").read_text() == "mine"


def test_version_and_help_texts(capsys) -> None:
    import argparse

    import pytest

    import swarmsearch_env
    from swarmsearch_env.cli import build_parser

    with pytest.raises(SystemExit):
        main(["--version"])
    assert capsys.readouterr().out.strip() == f"swarmsearch {swarmsearch_env.__version__}"
    parser = build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name in ("run", "sweep"):
        for action in commands.choices[name]._actions:
            if action.dest == "help":
                continue
            assert action.help, f"{name} {action.dest} has no help"
            if action.option_strings:
                assert "default" in action.help, f"{name} {action.dest}: no default in help"
    policy = next(a for a in commands.choices["run"]._actions if a.dest == "policy")
    assert "levy-walk" in policy.help
    result = run_cli("emulate", "--help")
    assert result.returncode == 0 and result.stdout.startswith("usage: swarmsearch emulate")


def test_run_shows_progress_for_the_episode_and_the_gif(tmp_path: Path) -> None:
    result = run_cli("run", "--scenario", "paper-arena", "--max-time", "2", "--frame-every",
                     "2", "--out", str(tmp_path / "o"))
    assert result.returncode == 0, result.stderr
    assert "simulating" in result.stderr and "20/20" in result.stderr
    assert "writing search.gif" in result.stderr and "11/11" in result.stderr


MISSING_RL = ("import sys; sys.modules['stable_baselines3'] = None; "
              "sys.argv[0] = 'swarmsearch'; ")


def test_without_the_rl_extra_the_errors_say_what_to_install() -> None:
    import os

    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
    cases = {
        "train-help": MISSING_RL + "from swarmsearch_env.cli import main; "
                                   "sys.exit(main(['train', '--help']))",
        "gymnasium": MISSING_RL + "import gymnasium, swarmsearch_env; "
                                  "gymnasium.make('swarmsearch/SingleRobotSearch-v0')",
        "vector": MISSING_RL + "import swarmsearch_env.vector",
    }
    for name, code in cases.items():
        result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                timeout=120, env=env)
        assert result.returncode != 0, name
        assert 'pip install -e ".[rl]"' in result.stderr, (name, result.stderr[-500:])
        assert "download.pytorch.org/whl/cpu" in result.stderr, name  # the CPU torch first
    train = subprocess.run([sys.executable, "-c", cases["train-help"]], capture_output=True,
                           text=True, timeout=120, env=env)
    assert train.returncode == 2 and "Traceback" not in train.stderr


def test_run_takes_the_shipped_learned_model_in_its_own_observation(tmp_path) -> None:
    import json

    out = tmp_path / "run"
    assert main(["run", "--scenario", "paper-arena", "--policy", "ppo-shielded:traps-memory",
                 "--seed", "0", "--max-time", "3", "--no-video", "--no-progress", "--out",
                 str(out)]) == 0  # the env is made with memory=True, as the model was trained
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["policy"] == "ppo-shielded" and metrics["time"] > 0.0
