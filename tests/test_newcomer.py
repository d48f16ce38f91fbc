"""What a newcomer trips on first: a missing or unreadable file, a folder for a file."""

from __future__ import annotations

from pathlib import Path

import pytest

from swarmsearch_env.cli import main
from swarmsearch_env.scenario import ScenarioError, get_scenario

QUICK = Path(__file__).parent.parent / "examples" / "sweeps" / "quick.yaml"


def test_a_missing_scenario_file_is_named(tmp_path: Path, capsys) -> None:
    missing = tmp_path / "myscen.yaml"
    assert main(["run", "--scenario", str(missing), "--out", str(tmp_path / "out")]) == 2
    assert f"scenario file '{missing}': no such file" in capsys.readouterr().err


def test_a_scenario_file_that_is_not_utf8_is_named(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_bytes(b"name: caf\xe9\n")
    with pytest.raises(ScenarioError, match=r"bad\.yaml.*not UTF-8 text \(byte 9"):
        get_scenario(str(bad))


def test_a_sweep_out_that_is_a_folder_is_refused(tmp_path: Path, capsys) -> None:
    assert main(["sweep", str(QUICK), "--out", str(tmp_path)]) == 2
    assert "a folder; give the results file" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_a_first_run_says_it_is_compiling(tmp_path: Path) -> None:
    from swarmsearch_env.cli import compile_notice

    assert "compiling the simulation's kernels" in compile_notice(tmp_path)
    for folder, name in (("__pycache__", "drive_kernel._substep-36.py311.nbi"),
                         ("policies/__pycache__", "avoidance_velocity._argmin-36.py311.nbi")):
        (tmp_path / folder).mkdir(parents=True)
        (tmp_path / folder / name).write_bytes(b"")
    assert compile_notice(tmp_path) is None


def test_run_takes_a_policy_of_ones_own(tmp_path: Path, monkeypatch, capsys) -> None:
    """``run --policy import:module:factory``, as sweeps take it."""
    import json

    (tmp_path / "my_policies.py").write_text(
        "from swarmsearch_env.policies import make_policy\n\n"
        "def careful(env, speed=0.2):\n"
        "    return make_policy('mechanical-pso', env, max_speed=speed)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "run"
    assert main(["run", "--scenario", "paper-arena", "--policy", "import:my_policies:careful",
                 "--max-time", "5", "--no-video", "--no-progress", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["policy"] == "mechanical-pso"  # what the factory built
    assert "import:my_policies:careful" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exit_:  # argparse: a usage error
        main(["run", "--policy", "import:my_policies", "--out", str(out)])
    assert exit_.value.code == 2
    assert "expected import:module:factory" in capsys.readouterr().err


def test_a_runs_plots_name_its_preset_and_seed(tmp_path: Path) -> None:
    import json

    from swarmsearch_env.plots import run_label

    out = tmp_path / "run"
    assert main(["run", "--scenario", "paper-arena", "--preset", "paper", "--seed", "3",
                 "--max-time", "3", "--no-video", "--no-progress", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["preset"] == "paper" and metrics["seed"] == 3
    assert run_label(metrics) == "mechanical-pso (preset paper), seed 3"


def test_metrics_json_has_units_and_no_float_noise(tmp_path: Path) -> None:
    import json

    out = tmp_path / "run"
    assert main(["run", "--scenario", "paper-arena", "--max-time", "3", "--no-video",
                 "--no-progress", "--out", str(out)]) == 0
    text = (out / "metrics.json").read_text()
    metrics = json.loads(text)
    assert metrics["units"]["search_time"] == "s" and metrics["units"]["energy_total"] == "J"
    assert "00000000" not in text and "99999999" not in text
