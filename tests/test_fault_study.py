"""Fault sweeps that ask the paper's question: failures timed by the search, adversarial
kinds, presets as policies, the fault-free runs shared, and the shipped study."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from swarmsearch_env.cli import main as cli_main
from swarmsearch_env.study import STUDIES, study_specs
from swarmsearch_env.sweeps import (
    NO_FAULT,
    SweepSpecError,
    run_sweep,
    summarize,
    sweep_spec_from_dict,
)


def spec(**changes: Any) -> Any:
    d: dict[str, Any] = {
        "name": "t",
        "grid": {"scenario": "paper-arena", "n_robots": [4], "policy": ["mechanical-pso"],
                 "fault_kind": ["dropout", "dropout:swarm_best"],
                 "fault_fraction": [0.0, 0.5]},
        "seeds": 4, "max_time": 60.0, "fault_timing": "search", "fault_window": [0.2, 0.5],
    }
    d.update(changes)
    return sweep_spec_from_dict(d, "t.yaml")


def test_search_timed_failures_come_during_the_search(tmp_path: Path) -> None:
    """The faulted cells' windows are fractions of the fault-free median, so every scheduled
    failure happens before the target is found (with absolute windows past the search,
    none does)."""
    summary = run_sweep(spec(), tmp_path / "r.jsonl", workers=1, arenas=4, progress=False)
    rows = summary.rows
    free = [r for r in rows if r["fault_kind"] == NO_FAULT]
    assert len(free) == 4 and len(rows) == 4 + 2 * 4  # fault-free once, not once per kind
    median = sorted(r["time"] for r in free)
    reference = (median[1] + median[2]) / 2
    for row in rows:
        if row["fault_kind"] != NO_FAULT:
            assert row["reference_time"] == pytest.approx(reference)
            assert json.loads(row["fault_window"]) == pytest.approx([0.2 * reference,
                                                                    0.5 * reference])
    table = {(t["fault_kind"], t["fault_fraction"]): t for t in summarize(rows)}
    for kind in ("dropout", "dropout:swarm_best"):
        assert table[(kind, 0.0)]["episodes"] == 4  # the shared fault-free runs, per kind
        assert table[(kind, 0.5)]["scheduled_fraction"] == 0.5
        assert table[(kind, 0.5)]["realised_fraction"] == 0.5
        assert table[(kind, 0.5)]["pending"] == 0.0
    late = run_sweep(spec(fault_timing="seconds", fault_window=[50.0, 60.0]),
                     tmp_path / "late.jsonl", workers=1, arenas=4, progress=False)
    table = {(t["fault_kind"], t["fault_fraction"]): t for t in summarize(late.rows)}
    assert table[("dropout", 0.5)]["realised_fraction"] == 0.0
    assert table[("dropout", 0.5)]["pending"] == 2.0  # counted, not taken as failures


def test_a_search_timed_sweep_resumes_without_rerunning(tmp_path: Path) -> None:
    first = run_sweep(spec(), tmp_path / "r.jsonl", workers=1, arenas=4, progress=False)
    again = run_sweep(spec(), tmp_path / "r.jsonl", workers=1, arenas=4, progress=False)
    assert again.ran == 0 and again.done_before == first.total == 12
    assert {r["key"] for r in again.rows} == {r["key"] for r in first.rows}


def test_swarm_best_dropouts_take_the_holder_of_the_swarm_best(tmp_path: Path) -> None:
    rows = run_sweep(spec(seeds=2), tmp_path / "r.jsonl", workers=1, arenas=2,
                     progress=False).rows
    for row in rows:
        if row["fault_kind"] == "dropout:swarm_best":
            events = [e for e in json.loads(row["fault_events"]) if e["kind"] == "dropout"]
            assert events and all(e["select"] == "swarm_best" for e in events)


def test_a_preset_is_a_policy_of_the_grid(tmp_path: Path) -> None:
    s = spec(grid={"scenario": "paper-arena", "n_robots": [4],
                   "policy": ["mechanical-pso", "mechanical-pso@paper"],
                   "fault_fraction": [0.0]}, fault_timing="seconds", seeds=1, max_time=20.0)
    rows = {r["policy"]: r for r in run_sweep(s, tmp_path / "r.jsonl", workers=1, arenas=2,
                                              progress=False).rows}
    # the preset's 0.05 m/s cap holds its four robots' paths; the default's 0.5 m/s does not
    paths = {p: sum(v for k, v in r.items() if k.startswith("path_length.")) for p, r in
             rows.items()}
    preset, default = rows["mechanical-pso@paper"], rows["mechanical-pso"]
    assert paths["mechanical-pso@paper"] <= 4 * 0.05 * preset["time"] * 1.02
    assert paths["mechanical-pso"] > 4 * 0.05 * default["time"] * 2
    with pytest.raises(SweepSpecError, match="unknown preset"):
        spec(grid={"scenario": "paper-arena", "policy": ["mechanical-pso@fast"],
                   "fault_fraction": [0.0]}, fault_timing="seconds")


def test_bad_kinds_and_timings_name_the_choices() -> None:
    with pytest.raises(SweepSpecError, match=r"dropout:fastest.*swarm_best.*passage"):
        spec(grid={"scenario": "paper-arena", "fault_kind": ["dropout:fastest"],
                   "fault_fraction": [0.0, 0.5]})
    with pytest.raises(SweepSpecError, match="fault_timing.*seconds, search"):
        spec(fault_timing="later")
    with pytest.raises(SweepSpecError, match="fault_fraction 0"):
        spec(grid={"scenario": "paper-arena", "fault_fraction": [0.5]})
    with pytest.raises(SweepSpecError, match="fractions of the search time"):
        spec(fault_window=[0.0, 20.0])


def test_the_shipped_study_loads_and_runs_small(tmp_path: Path, capsys: Any) -> None:
    specs = study_specs("faults")
    assert [s.name for s in specs] == list(STUDIES["faults"])
    assert all(s.seeds == tuple(range(30)) for s in specs)
    code = cli_main(["study", "faults", "--parts", "faults-sec42", "--seeds", "2",
                     "--max-time", "15", "--workers", "1", "--out", str(tmp_path)])
    assert code == 0
    out = capsys.readouterr().out
    assert "| paper-interaction-4 | none | 4 | mechanical-pso@paper |" in out
    assert (tmp_path / "faults-sec42" / "success_vs_failures.png").stat().st_size > 10_000
    table = (tmp_path / "faults-sec42" / "by_policy.md").read_text()
    assert "| scenario | mechanical-pso | mechanical-pso@paper |" in table
    assert "| paper-interaction-4 | 100% (" in table  # the default finds it in 15 s
    with pytest.raises(ValueError, match="unknown study 'nope'; known: faults"):
        study_specs("nope")
    with pytest.raises(ValueError, match="unknown parts"):
        study_specs("faults", parts=["faults-x"])
