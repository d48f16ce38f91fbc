"""The learning views of the env: the SB3 VecEnvs, the SuperSuit route, the Gymnasium env.

There is one SB3 VecEnv, SwarmVecEnv, the view of the simulation core (make_vec_env).
"""

import dataclasses

import gymnasium
import numpy as np
import pytest
from stable_baselines3.common.vec_env import VecMonitor

from swarmsearch_env.scenario import FaultSpec, ScenarioError, get_scenario
from swarmsearch_env.vector import (
    LayoutPool,
    SingleRobotEnv,
    SwarmVecEnv,
    make_supersuit_vec_env,
    make_vec_env,
    register_gymnasium,
)


def dropout_scenario(time: float = 0.5):
    return dataclasses.replace(get_scenario("open-arena"),
                               faults=(FaultSpec(kind="dropout", robot="robot_2", time=time),))


def zero_actions(venv) -> np.ndarray:
    return np.zeros((venv.num_envs, 3), dtype=np.float32)


def test_step_and_reset_shapes_and_dtypes() -> None:
    venv = make_vec_env("paper-arena", 2, seed=0, max_time=5.0)
    assert isinstance(venv, SwarmVecEnv)
    assert venv.num_envs == 16 and venv.n_robots == 8
    assert venv.observation_space.shape == (45,)
    assert venv.action_space == gymnasium.spaces.Box(-1.0, 1.0, (3,), np.float32)
    obs = venv.reset()
    assert obs.shape == (16, 45) and obs.dtype == np.float32
    assert len(venv.reset_infos) == 16
    rng = np.random.default_rng(0)
    obs, rewards, dones, infos = venv.step(rng.uniform(-1, 1, (16, 3)).astype(np.float32))
    assert obs.shape == (16, 45) and obs.dtype == np.float32
    assert rewards.shape == (16,) and rewards.dtype == np.float32
    assert dones.shape == (16,) and dones.dtype == bool and not dones.any()
    assert len(infos) == 16 and all(info["active"] for info in infos)
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rewards))


def test_truncation_carries_terminal_observation_and_monitor_stats() -> None:
    venv = VecMonitor(make_vec_env("open-arena", 2, seed=0, n_robots=3, max_time=2.0))
    venv.reset()
    for step in range(1, 21):
        obs, rewards, dones, infos = venv.step(zero_actions(venv))
        assert dones.all() == (step == 20)
    for slot, info in enumerate(infos):
        assert info["TimeLimit.truncated"] is True
        assert info["is_success"] is False
        terminal = info["terminal_observation"]
        assert terminal.shape == (45,) and terminal.dtype == np.float32
        assert terminal[-1] == pytest.approx(0.0)  # no time left at the end
        assert obs[slot][-1] == pytest.approx(1.0)  # auto-reset: a fresh episode
        assert set(info["episode"]) >= {"r", "l", "t"} and info["episode"]["l"] == 20
        assert info["metrics"]["success"] is False


def test_target_found_is_a_termination_not_a_truncation() -> None:
    from swarmsearch_env.scenario import RobotSpec

    # both robots start within target_radius of the target (-0.5, 0.45): found at once
    robots = (RobotSpec("robot_1", (-0.5, 0.25, 0.0)), RobotSpec("robot_2", (-0.5, 0.65, 0.0)))
    scenario = dataclasses.replace(get_scenario("open-arena"), target_radius=0.5, robots=robots)
    venv = make_vec_env(scenario, 1, seed=0, max_time=5.0)
    venv.reset()
    _, rewards, dones, infos = venv.step(zero_actions(venv))
    assert dones.all()
    assert all(info["TimeLimit.truncated"] is False and info["is_success"] for info in infos)
    assert np.all(rewards > 5.0)  # the found bonus


def test_dropped_out_robot_is_masked_not_a_crash() -> None:
    venv = VecMonitor(make_vec_env(dropout_scenario(), 2, n_robots=3, max_time=2.0))
    venv.seed(3)
    venv.reset()
    rng = np.random.default_rng(0)
    masked_steps = 0
    for _ in range(20):
        obs, rewards, dones, infos = venv.step(
            rng.uniform(-1, 1, (venv.num_envs, 3)).astype(np.float32))
        if dones.all():
            break
        if not infos[1]["active"]:  # from the step it fails: zero observation
            assert np.all(obs[1] == 0.0) and not dones[1]
            assert infos[0]["active"] and infos[4]["active"] is False
            assert rewards[1] == 0.0 or masked_steps == 0  # its last reward is its own
            masked_steps += 1
    assert masked_steps >= 10
    assert dones.all(), "the arenas should truncate at max_time"
    assert infos[1]["metrics"]["failed"] == ["robot_2"]
    assert venv.unwrapped.active.all(), "reset arenas bring every robot back"


def test_seeding_reproduces_and_differs() -> None:
    def rollout(seed: int) -> np.ndarray:
        venv = make_vec_env("open-arena", 2, seed=seed, n_robots=2, max_time=1.0,
                            randomize_layout=True)
        frames = [venv.reset()]
        for _ in range(12):  # past one auto-reset
            frames.append(venv.step(np.full((4, 3), 0.5, np.float32))[0])
        return np.stack(frames)

    a, b, c = rollout(7), rollout(7), rollout(8)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert not np.array_equal(a[0, :2], a[0, 2:]), "arenas get different seeds"


def test_layout_pool_serves_and_renews_random_layouts() -> None:
    venv = make_vec_env("random", 2, seed=0, n_robots=2, max_time=0.3, randomize_layout=True,
                        layout_pool=3)
    pool = venv.layout_pool
    assert isinstance(pool, LayoutPool) and not venv.core.config.randomize_layout
    pool.refresh = 1.0  # every draw builds a new layout
    venv.reset()
    names = {s.name for s in venv.core.scenarios}
    for _ in range(3):
        venv.step(zero_actions(venv))  # auto-reset on new layouts
    assert {s.name for s in venv.core.scenarios}.isdisjoint(names)
    assert venv.core.max_time == 0.3 and venv.core.max_steps == 3  # the config's limit
    same = LayoutPool(3, 2, 0.3, seed=0)
    assert [s.name for s in same.layouts] == [s.name for s in LayoutPool(3, 2, 0.3, seed=0).layouts]


def test_a_random_layout_that_cannot_be_built_is_skipped(monkeypatch) -> None:
    import swarmsearch_env.core as core

    original, calls = core.random_layout, []

    def flaky(seed, **kwargs):
        calls.append(seed)
        if len(calls) == 1:
            raise ScenarioError("could not fit the boxes")
        return original(seed, **kwargs)

    venv = make_vec_env("random", 1, seed=5, n_robots=2, max_time=0.5, randomize_layout=True)
    monkeypatch.setattr(core, "random_layout", flaky)
    assert venv.reset().shape == (2, 45)
    assert len(calls) == 2 and calls[0] != calls[1]  # the next draw of the arena's stream


def test_attribute_and_method_access() -> None:
    venv = make_vec_env("open-arena", 2, n_robots=2, max_time=1.0)
    venv.reset()
    assert venv.get_attr("n_robots") == [2, 2, 2, 2]
    assert venv.get_attr("render_mode", indices=[3]) == [None]
    assert venv.get_attr("fitness_noise") == [0.0] * 4  # the config's fields too
    assert venv.env_method("episode_metrics", 1, indices=[0, 1])[0]["n_robots"] == 2
    assert venv.env_is_wrapped(gymnasium.Wrapper) == [False] * 4
    assert venv.seed(10) == [10, 10, 10, 10]


def test_rgb_frames_of_every_arena() -> None:
    venv = make_vec_env("paper-arena", 2, seed=0, max_time=1.0, render_mode="rgb_array",
                        render_size=160)
    venv.reset()
    for _ in range(3):
        venv.step(np.full((venv.num_envs, 3), 0.5, np.float32))
    frames = venv.get_images()
    assert len(frames) == 2 and frames[0].shape[2] == 3 and frames[0].dtype == np.uint8
    assert frames[0].shape == frames[1].shape
    assert venv.render(mode="rgb_array").ndim == 3  # SB3's tiling of the arenas' frames
    assert make_vec_env("paper-arena", 2).get_images() == [None, None]
    with pytest.raises(ValueError, match="render_mode"):
        make_vec_env("paper-arena", 2, render_mode="human")


@pytest.mark.parametrize("dead_agents", ["keep", "remove"])
def test_supersuit_route_runs(dead_agents: str) -> None:
    venv = make_supersuit_vec_env(dropout_scenario(0.3), 2, dead_agents=dead_agents,
                                  n_robots=3, max_time=1.0)
    assert venv.num_envs == 6
    obs = venv.reset()
    assert obs.shape == (6, 45)
    high = venv.action_space.high
    for _ in range(15):  # through a dropout and a truncation
        obs, rewards, dones, infos = venv.step(np.tile(0.3 * high, (6, 1)))
        assert obs.shape == (6, 45) and rewards.shape == (6,)


def test_single_robot_env_passes_gymnasium_and_sb3_checks() -> None:
    from gymnasium.utils.env_checker import check_env as gym_check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    gym_check_env(SingleRobotEnv(max_time=2.0), skip_render_check=True)
    sb3_check_env(SingleRobotEnv(max_time=2.0), warn=True)


def test_single_robot_env_with_partners_and_registration() -> None:
    register_gymnasium()
    env = gymnasium.make("swarmsearch/SingleRobotSearch-v0", scenario="open-arena",
                         n_robots=3, others="random-walk", max_time=1.0)
    obs, info = env.reset(seed=0)
    assert obs.shape == (45,) and "metrics" not in info
    for _ in range(10):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert truncated and not terminated and info["is_success"] is False
    assert "metrics" in info and "episode" not in info
    env.close()


def test_sb3_vec_wrappers_accept_the_vec_env() -> None:
    """SB3's own checks on a VecEnv: NaN/inf watch, normalisation, monitoring, space checks."""
    from stable_baselines3.common.utils import check_for_correct_spaces
    from stable_baselines3.common.vec_env import VecCheckNan, VecNormalize

    inner = make_vec_env("paper-interaction-4", 2, seed=0, max_time=1.0)
    check_for_correct_spaces(inner, inner.observation_space, inner.action_space)
    venv = VecNormalize(VecCheckNan(VecMonitor(inner), raise_exception=True), gamma=0.99)
    obs = venv.reset()
    rng = np.random.default_rng(0)
    episodes = 0
    for _ in range(25):  # past the time limit: auto-reset inside the wrappers
        obs, rewards, dones, infos = venv.step(
            rng.uniform(-1, 1, (venv.num_envs, 3)).astype(np.float32))
        episodes += sum("episode" in info for info in infos)
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rewards))
    assert episodes == venv.num_envs * 2
    assert venv.get_attr("n_robots") == [4] * venv.num_envs
    assert venv.env_is_wrapped(gymnasium.Wrapper) == [False] * venv.num_envs


def test_non_finite_actions_raise_naming_the_slot_unless_it_is_inactive() -> None:
    venv = make_vec_env(dropout_scenario(0.1), 2, seed=0)
    venv.reset()
    venv.step(zero_actions(venv))
    assert venv.active.tolist() == [True, False] + [True] * 6 + [True, False] + [True] * 6
    actions = zero_actions(venv)
    actions[[1, 9]] = np.nan  # the dropped robots' slots: ignored
    venv.step(actions)
    actions[11, 2] = np.inf  # clipping to [-1, 1] would have hidden it
    with pytest.raises(ValueError, match=r"slot\(s\) \[11\]"):
        venv.step(actions)
    with pytest.raises(ValueError, match="real numbers"):
        venv.step(np.full((venv.num_envs, 3), "0.5"))


def test_single_robot_env_refuses_non_finite_actions() -> None:
    env = SingleRobotEnv("open-arena")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="robot_1"):
        env.step(np.array([np.inf, 0.0, 0.0]))


def test_the_vec_env_is_a_view_of_its_core_bit_for_bit() -> None:
    """The slots are the core's arrays: the same seed and commands give the same numbers,
    auto-resets included (a restarted arena continues its own stream)."""
    from swarmsearch_env.config import EnvConfig
    from swarmsearch_env.core import SwarmCore

    options = dict(max_time=1.0, localisation_noise=0.01, ir_noise_volts=0.02)
    venv = make_vec_env("paper-interaction-4", 3, seed=4, normalize_actions=False, **options)
    core = SwarmCore("paper-interaction-4", EnvConfig(**options), 3)
    np.testing.assert_array_equal(venv.reset(), core.reset(seed=4).reshape(12, -1))
    rng = np.random.default_rng(0)
    for _ in range(25):  # past two auto-resets
        commands = rng.uniform(-0.3, 0.3, (3, 4, 3))
        obs, rewards, dones, _ = venv.step(commands.reshape(12, 3).astype(np.float32))
        want, reward, done, _ = core.step(commands.astype(np.float32))
        if done.any():
            want[done] = core.reset_arenas(done)[done]
        np.testing.assert_array_equal(obs, want.reshape(12, -1))
        np.testing.assert_array_equal(rewards, reward.reshape(-1).astype(np.float32))
        np.testing.assert_array_equal(dones, np.repeat(done, 4))
