"""Training with stable-baselines3: a short PPO run trains, saves, reloads and acts as a Policy."""

import dataclasses
import importlib.util
import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecMonitor

from swarmsearch_env import parallel_env
from swarmsearch_env.experiments import run_episode
from swarmsearch_env.policies.sb3 import SB3Policy, load_sb3_policy
from swarmsearch_env.scenario import FaultSpec, get_scenario
from swarmsearch_env.training import TrainConfig, main, summarise, train
from swarmsearch_env.vector import make_supersuit_vec_env, make_vec_env

torch.set_num_threads(1)


def tiny_config(out, **changes) -> TrainConfig:
    config = TrainConfig(scenario="open-arena", n_robots=3, arenas=2, timesteps=1536,
                         n_steps=64, batch_size=128, n_epochs=2, net_arch=(32, 32),
                         max_time=5.0, eval_every=768, eval_episodes=1,
                         eval_scenarios=("open-arena",), checkpoint_every=768,
                         progress=False, out=str(out))
    return dataclasses.replace(config, **changes)


def dropout_scenario():
    return dataclasses.replace(get_scenario("open-arena"),
                               faults=(FaultSpec(kind="dropout", robot="robot_2", time=0.5),))


def test_short_ppo_run_trains_saves_reloads_and_acts(tmp_path) -> None:
    summary = train(tiny_config(tmp_path))
    assert summary["timesteps"] >= 1536
    assert summary["cpu_count"] == os.cpu_count()  # the evaluation table's budget line says it
    for name in ("model.zip", "best_model.zip", "config.json", "summary.json", "progress.csv"):
        assert (tmp_path / name).exists(), name
    assert list((tmp_path / "checkpoints").glob("ppo_*_steps.zip"))
    evaluations = [json.loads(line) for line in (tmp_path / "eval.jsonl").read_text().splitlines()]
    assert len(evaluations) == 3  # two periodic, one final
    assert 0.0 <= evaluations[-1]["open-arena"]["success_rate"] <= 1.0

    env = parallel_env("open-arena", n_robots=3, max_time=3.0)
    policy = load_sb3_policy(tmp_path / "model.zip", env)
    metrics = run_episode(env, policy, seed=0).metrics
    assert metrics["policy"] == "ppo" and metrics["time"] > 0.0


def test_reloaded_policy_acts_for_the_robots_present(tmp_path) -> None:
    train(tiny_config(tmp_path, timesteps=128, eval_every=0, checkpoint_every=0))
    env = parallel_env(dropout_scenario(), n_robots=3, max_time=2.0)  # robot_2 is removed
    policy = load_sb3_policy(tmp_path / "model.zip", env, deterministic=False)
    obs, _ = env.reset(seed=1)
    policy.reset(1)
    first = policy.act(obs)
    policy.reset(1)
    again = policy.act(obs)
    assert all(np.array_equal(first[a], again[a]) for a in obs), "seeded sampling"
    while env.agents:
        actions = policy.act({a: obs[a] for a in env.agents})  # a removed robot has none
        assert set(actions) == set(env.agents)
        for agent, action in actions.items():
            assert env.action_space(agent).contains(action)
        obs, *_ = env.step(actions)
    assert env.episode_metrics()["failed"] == ["robot_2"]
    capped = SB3Policy(policy.model, env, max_speed=0.2).act(obs)
    assert all(np.linalg.norm(a[:2]) <= 0.2 + 1e-6 for a in capped.values())
    with pytest.raises(ValueError, match="observes"):
        SB3Policy(policy.model, parallel_env("open-arena", k_neighbours=2))
    with pytest.raises(FileNotFoundError):
        load_sb3_policy(tmp_path / "missing.zip", env)


def test_ppo_trains_through_an_early_dropout() -> None:
    venv = VecMonitor(make_vec_env(dropout_scenario(), 2, seed=0, n_robots=3, max_time=2.0))
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, device="cpu", seed=0)
    model.learn(384)
    assert model.num_timesteps >= 384
    assert len(model.ep_info_buffer) > 0 and "r" in model.ep_info_buffer[0]


def test_ppo_runs_on_the_supersuit_route() -> None:
    venv = make_supersuit_vec_env("open-arena", 2, n_robots=3, max_time=2.0)
    # no seed: SuperSuit's ConcatVecEnv has no seed() (see make_supersuit_vec_env)
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, device="cpu")
    model.learn(384)
    assert model.num_timesteps >= 384


def test_cli_trains(tmp_path, capsys) -> None:
    from swarmsearch_env.cli import main as cli_main

    code = cli_main(["train", "--scenario", "open-arena", "--n-robots", "2", "--arenas", "1",
                     "--timesteps", "128", "--n-steps", "64", "--batch-size", "64",
                     "--max-time", "3", "--eval-every", "0", "--checkpoint-every", "0",
                     "--no-progress", "--out", str(tmp_path)])
    assert code == 0 and (tmp_path / "model.zip").exists()
    assert "model at" in capsys.readouterr().out
    assert main(["--timesteps", "0", "--out", str(tmp_path)]) == 2


def test_summarise_counts_failures_at_the_time_limit() -> None:
    results = [{"success": True, "search_time": 10.0, "energy_total": 1.0, "collisions_total": 0},
               {"success": False, "search_time": None, "energy_total": 3.0,
                "collisions_total": 2}]
    s = summarise(results, max_time=300.0)
    assert s["success_rate"] == 0.5 and s["median_search_time"] == 155.0
    assert s["mean_energy"] == 2.0 and s["mean_collisions"] == 1.0


class FullSpeedAhead:
    """A stand-in SB3 model that always asks for full speed along the body's +x axis."""

    def __init__(self, obs_size: int) -> None:
        import gymnasium

        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (obs_size,), np.float32)
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, (3,), np.float32)

    def predict(self, obs, deterministic=True):
        actions = np.zeros((len(obs), 3), np.float32)
        actions[:, 0] = 1.0
        return actions, None


def test_the_shield_keeps_a_learned_policy_off_the_walls() -> None:
    from swarmsearch_env import SwarmSearchEnv
    from swarmsearch_env.experiments import run_episode
    from swarmsearch_env.policies.sb3 import SB3Policy, ShieldedPolicy
    from swarmsearch_env.scenario import RobotSpec, Scenario

    scenario = Scenario(name="wall-ahead", robots=(RobotSpec("robot_1", (0.5, 0.0, 0.0)),))
    results = {}
    for shielded in (False, True):
        env = SwarmSearchEnv(scenario, max_time=6.0)
        learned = SB3Policy(FullSpeedAhead(env.obs_size), env)
        policy = ShieldedPolicy(learned, env) if shielded else learned
        results[shielded] = run_episode(env, policy, seed=0).metrics
    assert results[False]["collisions_total"] >= 1  # straight into the +x wall
    assert results[True]["collisions_total"] == 0
    assert results[True]["path_length"]["robot_1"] > 0.5  # it did drive, then stopped short


def test_training_under_the_shield_keeps_full_speed_off_the_walls() -> None:
    """The shield wrapper of the training VecEnv: a learner's full speed ahead never hits."""
    from stable_baselines3.common.vec_env import VecMonitor

    from swarmsearch_env.policies.sb3 import shielded_vec_env
    from swarmsearch_env.scenario import FieldSpec, RobotSpec, Scenario

    scenario = Scenario(name="walls-ahead", field=FieldSpec(target=(-1.2, -1.2)),
                        robots=(RobotSpec("robot_1", (0.5, 0.0, 0.0)),
                                RobotSpec("robot_2", (-0.5, 0.5, 3.1416))))
    inner = make_vec_env(scenario, 2, seed=0, max_time=3.0)
    venv = VecMonitor(shielded_vec_env(inner))
    venv.reset()
    ahead = np.tile(np.float32([1.0, 0.0, 0.0]), (venv.num_envs, 1))
    ended = []
    for _ in range(45):  # past the 3 s limit: auto-reset, and the shield's state restarts
        _, _, dones, infos = venv.step(ahead)
        ended += [info["metrics"] for info in infos if "metrics" in info]
    assert len(ended) == 4
    assert all(m["collisions_total"] == 0 for m in ended)
    assert all(m["path_length"]["robot_1"] > 0.5 for m in ended)
    raw = make_vec_env(scenario, 2, seed=0, max_time=3.0)
    raw.reset()
    for _ in range(30):
        _, _, _, infos = raw.step(ahead)
    assert all(info["metrics"]["collisions_total"] >= 2 for info in infos)


def test_avoidance_restarts_only_the_robots_it_is_told() -> None:
    from swarmsearch_env.policies import AvoidanceConfig, ObstacleAvoidance

    avoidance = ObstacleAvoidance(AvoidanceConfig(), 3, np.full(3, 0.185))
    avoidance.follow_until[:] = 5.0
    avoidance.seen[:] = True
    avoidance.reset(np.array([1]))
    assert avoidance.follow_until.tolist() == [5.0, -np.inf, 5.0]
    assert avoidance.seen[0].all() and not avoidance.seen[1].any() and avoidance.seen[2].all()


def test_a_shield_trained_model_warns_when_loaded_without_the_shield(tmp_path) -> None:
    import json

    import pytest

    from swarmsearch_env import SwarmSearchEnv
    from swarmsearch_env.policies.sb3 import ShieldedPolicy, load_sb3_policy

    train(tiny_config(tmp_path, timesteps=128, eval_every=0, checkpoint_every=0))
    config = json.loads((tmp_path / "config.json").read_text())
    (tmp_path / "config.json").write_text(json.dumps({**config, "shield": True}))
    env = SwarmSearchEnv("open-arena", n_robots=2)
    with pytest.warns(UserWarning, match="--shielded"):
        load_sb3_policy(tmp_path / "model.zip", env)
    assert isinstance(load_sb3_policy(tmp_path / "model.zip", env, shielded=True),
                      ShieldedPolicy)


def test_timesteps_are_rounded_up_to_whole_rollouts_and_the_bar_agrees(tmp_path, capsys) -> None:
    config = tiny_config(tmp_path, n_robots=2, arenas=1, timesteps=100, n_steps=16,
                         batch_size=32, eval_every=64, eval_episodes=1, max_time=2.0,
                         checkpoint_every=0, progress=True)
    summary = train(config)
    assert summary["timesteps"] == 128  # 100 rounded up to rollouts of 16 steps x 2 slots
    err = capsys.readouterr().err
    assert "training 128 agent-steps: --timesteps 100 rounded up to whole rollouts of 32" in err
    assert "128/128" in err and "/100" not in err  # the bar's total is what is trained
    assert "final evaluation" in err and "1/1" in err


def test_the_evaluation_table_says_the_training_machine_as_it_was(tmp_path) -> None:
    path = Path(__file__).resolve().parent.parent / "baselines" / "evaluate.py"
    spec = importlib.util.spec_from_file_location("evaluate", path)
    evaluate = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(evaluate)
    summary = {"timesteps": 3_000_000, "train_wall_time": 600.0, "agent_steps_per_second": 5000,
               "threads": 1, "cpu_count": 6}
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    (tmp_path / "config.json").write_text(json.dumps(
        {"scenario": "random", "layout_field": "mixed", "arenas": 32, "n_robots": 8}))
    line = evaluate.budget_line(tmp_path / "model.zip")
    assert "3,000,000 agent-steps in 10.0 min wall time, periodic evaluations included" in line
    assert "6-core machine" in line and "'random' with mixed fields, 32 arenas x 8" in line
    del summary["cpu_count"]  # a run from before the count was recorded
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    line = evaluate.budget_line(tmp_path / "model.zip")
    assert "-core machine" not in line
    assert f"not recorded; this one has {os.cpu_count()}" in line


def test_a_stopped_run_resumes_where_it_stopped(tmp_path) -> None:
    first = train(tiny_config(tmp_path, timesteps=768, eval_every=384, checkpoint_every=384))
    assert first["timesteps"] == 768 and first["finished"]
    evaluations = (tmp_path / "eval.jsonl").read_text().splitlines()
    again = train(tiny_config(tmp_path, timesteps=1536, eval_every=384, checkpoint_every=384),
                  resume=True)
    assert again["timesteps"] == 1536  # on from 768, not from 0
    assert again["train_wall_time"] >= first["train_wall_time"]
    later = (tmp_path / "eval.jsonl").read_text().splitlines()
    assert later[:len(evaluations)] == evaluations  # kept, and appended to
    assert [json.loads(x)["timesteps"] for x in later[len(evaluations):]][0] > 768
    assert (tmp_path / "checkpoints" / "ppo_1536_steps.zip").exists()
    model = PPO.load(tmp_path / "model.zip")
    assert model.num_timesteps == 1536


def test_resume_refuses_another_configuration_naming_the_field(tmp_path) -> None:
    train(tiny_config(tmp_path, timesteps=384, eval_every=0, checkpoint_every=0))
    with pytest.raises(ValueError, match="learning_rate = 0.0003.*0.001"):
        train(tiny_config(tmp_path, timesteps=768, learning_rate=1e-3), resume=True)
    with pytest.raises(ValueError, match="memory"):
        train(tiny_config(tmp_path, timesteps=768, memory=True), resume=True)
    with pytest.raises(FileNotFoundError, match="no run"):
        train(tiny_config(tmp_path / "elsewhere", timesteps=768), resume=True)


def test_max_minutes_caps_the_whole_run_evaluation_included(tmp_path) -> None:
    import time

    began = time.monotonic()
    summary = train(tiny_config(tmp_path, timesteps=10_000_000, max_minutes=0.05,
                                eval_every=384))
    elapsed = time.monotonic() - began
    assert not summary["finished"]
    assert elapsed < 0.05 * 60 + 8.0  # the cap, plus setup and the last rollout and save
    assert PPO.load(tmp_path / "model.zip").num_timesteps < 10_000_000


def test_a_model_for_another_observation_is_refused_naming_the_option(tmp_path) -> None:
    train(tiny_config(tmp_path, timesteps=128, eval_every=0, checkpoint_every=0, memory=True))
    with pytest.raises(ValueError, match=r"memory=True \(this env: False\).*memory=True"):
        load_sb3_policy(tmp_path / "model.zip", parallel_env("open-arena", n_robots=3))
    with pytest.raises(ValueError, match="k_neighbours=4 .this env: 2"):
        load_sb3_policy(tmp_path / "model.zip",
                        parallel_env("open-arena", n_robots=3, memory=True, k_neighbours=2))
    policy = load_sb3_policy(tmp_path / "model.zip",
                             parallel_env("open-arena", n_robots=3, memory=True))
    assert policy.name == "ppo"


def test_an_unknown_layout_family_lists_the_valid_ones() -> None:
    with pytest.raises(ValueError, match="boxes, traps, traps-heldout"):
        TrainConfig(scenario="random", layout_family="mazes")
