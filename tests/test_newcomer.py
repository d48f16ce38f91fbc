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
