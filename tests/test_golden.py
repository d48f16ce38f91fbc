"""Golden trajectories: today's runs frozen as hashes, so that a refactor that changes one shows.

Each case runs a fixed, seeded episode (the PettingZoo env under mechanical PSO, the batched
env and the VecEnv under seeded random commands with auto resets) and records a SHA-256 of
its observations, rewards, terminations and truncations (bytes, step by step) and of its final
metrics (JSON), plus a few floats (final poses, returns) so that a mismatch says how far off it
is. ``tests/golden/trajectories.json`` holds them.

Regenerate with ``python tests/test_golden.py --regen`` (or ``SWARMSEARCH_REGEN_GOLDEN=1
pytest tests/test_golden.py``) only when a change of behaviour is intended, and say in the
commit message which behaviour changed and why; a refactor must pass this file unchanged.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import swarmsearch_env
from swarmsearch_env.policies import make_policy
from swarmsearch_env.scenario import FaultSpec, get_scenario

GOLDEN = Path(__file__).parent / "golden" / "trajectories.json"
REGEN = os.environ.get("SWARMSEARCH_REGEN_GOLDEN") == "1"


class Recorder:
    """Running SHA-256 per stream (obs, rewards, ...) and the floats kept for the report."""

    def __init__(self) -> None:
        self.hashes: dict[str, Any] = {}
        self.values: dict[str, Any] = {}

    def feed(self, stream: str, value: Any, dtype: Any) -> None:
        h = self.hashes.setdefault(stream, hashlib.sha256())
        h.update(np.ascontiguousarray(np.asarray(value, dtype=dtype)).tobytes())

    def text(self, stream: str, value: Any) -> None:
        h = self.hashes.setdefault(stream, hashlib.sha256())
        h.update(json.dumps(value, sort_keys=True, default=_plain).encode())

    def result(self) -> dict[str, Any]:
        return {"sha256": {k: h.hexdigest() for k, h in sorted(self.hashes.items())},
                "values": self.values}


def _plain(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value)}")


# ------------------------------------------------------------------ the PettingZoo env
def pettingzoo_case(scenario: Any, seed: int, policy_params: dict[str, Any] | None = None,
                    episodes: int = 1, **options: Any) -> dict[str, Any]:
    """Episodes of mechanical PSO on ``parallel_env(scenario, **options)`` (first seeded)."""
    env = swarmsearch_env.parallel_env(scenario, **options)
    policy = make_policy("mechanical-pso", env, **(policy_params or {}))
    rec = Recorder()
    returns = np.zeros(env.n_robots)
    metrics: list[dict[str, Any]] = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed if episode == 0 else None)
        policy.reset(seed=seed + episode)
        for a in env.possible_agents:
            rec.feed("observations", obs[a], np.float32)
        while env.agents:
            obs, rewards, terminations, truncations, infos = env.step(
                policy.act({a: obs[a] for a in env.agents}))
            for a in env.possible_agents:  # agents present this step, in a fixed order
                if a in obs:
                    rec.text("agents", a)
                    rec.feed("observations", obs[a], np.float32)
                    rec.feed("rewards", rewards[a], np.float64)
                    rec.feed("terminations", terminations[a], bool)
                    rec.feed("truncations", truncations[a], bool)
                    returns[env.agent_index[a]] += rewards[a]
                    if "episode" in infos[a]:
                        m = infos[a]["episode"]
        metrics.append(m)
        rec.text("metrics", m)
    rec.values = {"final_poses": env.world.poses.tolist(), "returns": returns.tolist(),
                  "time": env.time, "success": [m["success"] for m in metrics],
                  "failed": [m["failed"] for m in metrics]}
    env.close()
    return rec.result()


# ------------------------------------------------------------------ the batched env
def batched_case(scenario: Any, seed: int, steps: int, **options: Any) -> dict[str, Any]:
    """Seeded random commands on ``batched_env(scenario, n_arenas=4)``, ended arenas restarted."""
    batch = swarmsearch_env.batched_env(scenario, n_arenas=4, **options)
    rng = np.random.default_rng(seed + 1)
    rec = Recorder()
    obs = batch.reset(seed=seed)
    rec.feed("observations", obs, np.float32)
    returns = np.zeros((batch.n_arenas, batch.n_robots))
    ended = 0
    for _ in range(steps):
        commands = rng.uniform(-1.0, 1.0, (batch.n_arenas, batch.n_robots, 3)) * batch.high
        obs, rewards, done, time_limit = batch.step(commands)
        rec.feed("observations", obs, np.float32)
        rec.feed("rewards", rewards, np.float32)
        rec.feed("terminations", done, bool)
        rec.feed("truncations", time_limit, bool)
        returns += rewards
        if done.any():
            for a in np.flatnonzero(done).tolist():
                rec.text("metrics", batch.episode_metrics(a))
                ended += 1
            fresh = batch.reset_arenas(done)
            rec.feed("observations", fresh[done], np.float32)
    rec.values = {"final_poses": batch.world.poses.tolist(), "returns": returns.sum(1).tolist(),
                  "episodes_ended": ended}
    return rec.result()


# ------------------------------------------------------------------ the VecEnv
def vec_case(seed: int, steps: int, **options: Any) -> dict[str, Any]:
    """Seeded random actions on ``make_vec_env(...)`` (auto resets)."""
    from swarmsearch_env.vector import make_vec_env

    venv = make_vec_env("paper-interaction-4", 3, seed=seed, **options)
    rng = np.random.default_rng(seed + 1)
    rec = Recorder()
    rec.feed("observations", venv.reset(), np.float32)
    returns = np.zeros(venv.num_envs)
    for _ in range(steps):
        obs, rewards, dones, infos = venv.step(
            rng.uniform(-1, 1, (venv.num_envs, 3)).astype(np.float32))
        rec.feed("observations", obs, np.float32)
        rec.feed("rewards", rewards, np.float32)
        rec.feed("terminations", dones, bool)
        rec.feed("truncations", [i.get("TimeLimit.truncated", False) for i in infos], bool)
        rec.feed("active", [i["active"] for i in infos], bool)
        returns += rewards
        for slot, info in enumerate(infos):
            if "metrics" in info:
                rec.text("metrics", [slot, info["metrics"]])
                rec.feed("observations", info["terminal_observation"], np.float32)
    rec.values = {"returns": returns.tolist()}
    venv.close()
    return rec.result()


def _faulty_scenario() -> Any:
    """paper-interaction-4 with a dropout and a dead wheel early (the batched case's faults),
    its evaluation centre keeping a failed robot's bests (as the goldens were recorded; the
    scenario file now drops them, tests/test_failed_bests.py covers that)."""
    s = get_scenario("paper-interaction-4")
    return dataclasses.replace(s, comms=dataclasses.replace(s.comms, failed_bests="keep"),
                               faults=(
        FaultSpec(kind="dropout", robot="robot_2", time=3.0),
        FaultSpec(kind="actuator", robot="robot_1", time=1.0, params={"wheel": 2, "factor": 0.0}),
    ))


CASES: dict[str, Callable[[], dict[str, Any]]] = {
    "pz-paper-arena": lambda: pettingzoo_case("paper-arena", 3, max_time=30.0),
    # robot 4 drops out at 100 s; slow enough to be still searching then, slots kept
    "pz-paper-interaction-4-keep": lambda: pettingzoo_case(
        "paper-interaction-4", 3, {"max_speed": 0.02}, max_time=120.0, dead_agents="keep"),
    "pz-hard-corners-noise": lambda: pettingzoo_case(
        "hard-corners", 5, max_time=20.0, localisation_noise=0.01, ir_noise_volts=0.05,
        fitness_noise=0.02),
    # robot 2 drops out at 3 s and is removed (the PettingZoo rule), robot 1 loses a wheel
    "pz-faults-remove": lambda: pettingzoo_case(_faulty_scenario(), 4, max_time=8.0),
    "pz-random-layouts-mixed": lambda: pettingzoo_case(
        "random", 2, episodes=2, n_robots=4, randomize_layout=True, layout_field="mixed",
        max_time=3.0),
    "batched-paper-arena-noise": lambda: batched_case(
        "paper-arena", 7, 120, max_time=4.0, localisation_noise=0.01, ir_noise_volts=0.05,
        fitness_noise=0.02),
    "batched-faults": lambda: batched_case(_faulty_scenario(), 8, 70, max_time=6.0),
    "batched-random-layouts": lambda: batched_case(
        "random", 9, 40, n_robots=4, randomize_layout=True, max_time=2.0),
    "vec": lambda: vec_case(11, 45, max_time=2.0, localisation_noise=0.01),
}


def _load() -> dict[str, Any]:
    return json.loads(GOLDEN.read_text()) if GOLDEN.is_file() else {}


def regenerate(names: list[str] | None = None) -> None:
    """Run the cases and write their records (see the module docstring for when)."""
    golden = _load()
    for name in names or list(CASES):
        golden[name] = CASES[name]()
        print(f"{name}: {golden[name]['values'].get('success', '')}")
    GOLDEN.parent.mkdir(exist_ok=True)
    GOLDEN.write_text(json.dumps(golden, indent=1, sort_keys=True) + "\n")


def _max_difference(a: Any, b: Any) -> float:
    try:
        x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    except (TypeError, ValueError):
        return 0.0 if a == b else np.inf
    if x.shape != y.shape:
        return np.inf
    return float(np.max(np.abs(x - y), initial=0.0))


@pytest.mark.parametrize("name", list(CASES))
def test_golden_trajectory(name: str) -> None:
    if REGEN:
        regenerate([name])
    golden = _load()
    assert name in golden, f"no golden record of {name}: run python tests/test_golden.py --regen"
    expected, got = golden[name], CASES[name]()
    off = {k: _max_difference(v, got["values"].get(k)) for k, v in expected["values"].items()}
    differing = [k for k, h in expected["sha256"].items() if got["sha256"].get(k) != h]
    assert not differing and not any(off.values()), (
        f"{name}: the trajectory changed: streams {differing} differ; largest differences of "
        f"the recorded values {off} (expected {expected['values']}, got {got['values']})")


def test_the_interaction_case_shows_the_dropout() -> None:
    """The golden interaction run lasts past robot 4's dropout at 100 s, still searching."""
    values = _load()["pz-paper-interaction-4-keep"]["values"]
    assert values["failed"] == [["robot_4"]] and values["success"] == [False]
    assert values["time"] == pytest.approx(120.0)


if __name__ == "__main__":
    if sys.argv[1:] != ["--regen"]:
        sys.exit("usage: python tests/test_golden.py --regen  (see the module docstring)")
    regenerate()
