"""The benchmark scripts as a newcomer runs them: the anchor runs, or the script says why."""

import importlib.util
import os
import pkgutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"


def load(name: str):
    spec = importlib.util.spec_from_file_location(name, BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_throughput_anchor_is_the_installed_simple_spread() -> None:
    import mpe2  # the bench extra, which the README's test command installs: no silent skip

    throughput = load("throughput")
    module = throughput.simple_spread()
    versions = [int(m.name.rpartition("_v")[2]) for m in pkgutil.iter_modules(mpe2.__path__)
                if m.name.startswith("simple_spread_v")]
    assert module.__name__ == f"mpe2.simple_spread_v{max(versions)}"
    env = module.parallel_env(N=4, continuous_actions=True, max_cycles=10**9)
    assert throughput.measure(env, 10) > 0


@pytest.mark.parametrize("script, module", [("throughput", "mpe2"), ("vec_throughput", "vmas")])
def test_a_missing_anchor_is_a_loud_failure(script: str, module: str) -> None:
    code = (f"import sys, runpy; sys.modules[{module!r}] = None; sys.argv = [{script!r}]; "
            f"sys.exit(runpy.run_path({str(BENCHMARKS / f'{script}.py')!r}, "
            "run_name='__main__'))")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=120, env=env)
    assert result.returncode == 2
    assert "cannot run the anchor" in result.stderr and 'pip install -e ".[bench]"' in result.stderr


def test_the_sweep_baseline_runs_the_code_it_is_given(tmp_path: Path) -> None:
    sweep = load("sweep_throughput")
    assert sweep.run_baseline(BENCHMARKS.parent, seeds=2, max_time=2.0, workers=1) > 0
    with pytest.raises(RuntimeError, match="failed"):
        sweep.run_baseline(tmp_path, seeds=2, max_time=2.0, workers=1)  # no package there
    result = subprocess.run([sys.executable, str(BENCHMARKS / "sweep_throughput.py"),
                             "--baseline", str(tmp_path)], capture_output=True, text=True,
                            check=False)
    assert result.returncode == 2 and "no swarmsearch_env package" in result.stderr


def test_the_arena_equivalence_check_compares_every_metric() -> None:
    check = load("arena_equivalence")
    assert check.differences({"a": 1.0, "b": [1, "x"]}, {"a": 1.5, "b": [1, "x"]}) == [0.5]
    assert check.differences({"a": True}, {"a": False}) == [float("inf")]
    assert check.differences({"a": 1.0}, {"b": 1.0}) == [float("inf")]
    result = check.compare("paper-arena", "mechanical-pso", [0, 1, 2], 2, 3.0)
    assert result["episodes"] == 3
    assert result["episodes_differing"] <= 3 and result["largest_difference"] < 1e-6


def test_the_learned_report_pools_seeds_and_bootstraps_the_iqm(tmp_path: Path) -> None:
    import json

    rng = np.random.default_rng(0)
    rows = []
    for layout in ("hard-a", "hard-b", "hard-c"):
        for policy, rate in (("mechanical-pso", 0.9), ("ppo-shielded:m/s0/model.zip", 0.5),
                             ("ppo-shielded:m/s1/model.zip", 1.0)):
            for seed in range(20):
                ok = bool(rng.random() < rate)
                rows.append({"layout": layout, "policy": policy, "seed": seed, "success": ok,
                             "search_time": 30.0 if ok else 120.0, "max_time": 120.0,
                             "collisions": 1.0, "frozen": 0})
    episodes = tmp_path / "episodes.jsonl"
    episodes.write_text("".join(json.dumps(r) + "\n" for r in rows))
    script = Path(__file__).resolve().parent.parent / "benchmarks" / "learned_report.py"
    out = subprocess.run([sys.executable, str(script), "--episodes", str(episodes),
                          "--group", "learned=m/*/model.zip", "--reps", "200",
                          "--out", str(tmp_path / "report")],
                         capture_output=True, text=True, check=True).stdout
    assert "| hard-a | learned | 2 | 40 |" in out  # two seeds pooled
    iqm = json.loads((tmp_path / "report" / "iqm.json").read_text())
    assert set(iqm) == {"mechanical-pso", "learned"}
    for v in iqm.values():
        assert 0.0 <= v["low"] <= v["iqm"] <= v["high"] <= 1.0
        assert v["tasks"] == 3
    assert iqm["learned"]["runs"] == 40
