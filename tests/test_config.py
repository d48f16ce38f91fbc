"""EnvConfig: one validated set of env options, taken by every view, training and sweeps."""

import dataclasses
import math

import numpy as np
import pytest

import swarmsearch_env
from swarmsearch_env import EnvConfig, RewardWeights, parallel_env

BAD_VALUES = {
    "n_robots": [0, -1, 2.5, True, "8"],
    "layout_seed": [-1, 1.5, None, True],
    "randomize_layout": [1, "yes", None],
    "layout_field": ["light", None, 3],
    "action_type": ["torque", None],
    "k_neighbours": [-1, 1.5, True],
    "reward_weights": [3, "x", {"founnd": 1.0}],
    "max_time": [0, -1.0, math.nan, math.inf, "60", True],
    "ir_noise_volts": [-0.1, math.nan, math.inf, None],
    "localisation_noise": [-0.1, math.nan, math.inf, 10**400],
    "fitness_noise": [-0.1, math.nan, -math.inf],
    "full_electrical": [1, None],
    "dead_agents": ["drop", None],
    "laser": [1, "yes", None],
    "memory": [1, "yes", None],
    "layout_family": ["mazes", "", None],
}


def test_every_field_has_bad_values_listed() -> None:
    assert set(BAD_VALUES) == set(EnvConfig.field_names())


@pytest.mark.parametrize("name, value", [(n, v) for n, vs in BAD_VALUES.items() for v in vs])
def test_bad_values_raise_naming_the_field(name: str, value) -> None:
    with pytest.raises(ValueError, match=name):
        EnvConfig(**{name: value})
    with pytest.raises(ValueError, match=name):  # the keyword route too
        parallel_env("paper-arena", **{name: value})


@pytest.mark.parametrize("weight", ["improvement", "found", "time", "collision", "energy"])
def test_reward_weights_must_be_finite(weight: str) -> None:
    with pytest.raises(ValueError, match=f"reward_weights.{weight}"):
        RewardWeights(**{weight: math.nan})
    assert getattr(RewardWeights(**{weight: -2}), weight) == -2.0  # any sign


def test_values_are_normalised_and_a_mapping_of_weights_is_taken() -> None:
    cfg = EnvConfig(n_robots=np.int64(4), max_time=np.float32(60), k_neighbours=np.int32(2),
                    reward_weights={"found": 5})
    assert type(cfg.n_robots) is int and type(cfg.max_time) is float
    assert type(cfg.k_neighbours) is int
    assert cfg.reward_weights == RewardWeights(found=5.0)


def test_keywords_and_config_give_the_same_env() -> None:
    a = parallel_env("paper-arena", max_time=60, localisation_noise=0.01, dead_agents="keep")
    b = parallel_env("paper-arena", config=EnvConfig(max_time=60.0, localisation_noise=0.01,
                                                     dead_agents="keep"))
    assert a.config == b.config and a.max_steps == b.max_steps == 600
    oa, _ = a.reset(seed=3)
    ob, _ = b.reset(seed=3)
    np.testing.assert_array_equal(oa["robot_1"], ob["robot_1"])
    # keywords replace the config's fields
    c = parallel_env("paper-arena", config=b.config, max_time=30)
    assert c.max_time == 30.0 and c.localisation_noise == 0.01 and c.dead_agents == "keep"


def test_max_time_is_the_config_s_and_the_scenario_is_not_patched() -> None:
    env = parallel_env("paper-arena", max_time=12.0)
    assert env.max_time == 12.0 and env.max_steps == 120
    assert env.scenario.timing.max_time == 300.0  # the scenario's own default
    assert parallel_env("paper-arena").max_time == 300.0  # None: the scenario's


def test_unknown_options_are_a_type_error_naming_them() -> None:
    with pytest.raises(TypeError, match="max_tme"):
        parallel_env("paper-arena", max_tme=5)
    with pytest.raises(TypeError, match="max_tme"):
        EnvConfig.build(max_tme=5)


def test_scenario_dependent_checks_stay_with_the_env() -> None:
    EnvConfig(max_time=0.01)  # fine as a number
    with pytest.raises(ValueError, match="at least one control step"):
        parallel_env("paper-arena", max_time=0.01)
    with pytest.raises(ValueError, match="layout_field is the field of random layouts"):
        parallel_env("paper-arena", layout_field="mixed")


def test_the_batched_env_and_the_vec_envs_take_a_config() -> None:
    from swarmsearch_env.vector import SwarmVecEnv, make_vec_env

    cfg = EnvConfig(max_time=5.0, k_neighbours=2)
    batch = swarmsearch_env.batched_env("paper-arena", n_arenas=2, config=cfg)
    assert batch.config == dataclasses.replace(cfg, dead_agents="keep")
    assert batch.max_steps == 50 and batch.obs_size == 35
    with pytest.raises(ValueError, match="dead_agents='keep'"):
        swarmsearch_env.batched_env("paper-arena", n_arenas=2, dead_agents="remove")
    venv = make_vec_env("paper-arena", 2, config=cfg)
    assert isinstance(venv, SwarmVecEnv) and venv.core.config == cfg
    assert venv.core.max_steps == 50 and venv.observation_space.shape == (35,)
    assert make_vec_env("paper-arena", 2, max_time=5.0).core.config.max_time == 5.0
    with pytest.raises(TypeError, match="unknown option"):
        make_vec_env("paper-arena", 2, render_mod="rgb_array")


def test_the_training_config_builds_its_env_config() -> None:
    from swarmsearch_env.training import TrainConfig, make_eval_env

    cfg = TrainConfig(scenario="random", n_robots=3, max_time=20.0, layout_field="mixed")
    env_config = cfg.env_config()
    assert env_config.randomize_layout and env_config.dead_agents == "keep"
    assert env_config.n_robots == 3 and env_config.max_time == 20.0
    with pytest.raises(ValueError, match="max_time"):
        TrainConfig(max_time=0.0)
    env = make_eval_env("random", 2, 3, 20.0, "mixed")
    assert env.config.layout_seed == 1_000_002 and env.max_time == 20.0


def test_a_sweep_checks_its_env_options_as_a_config() -> None:
    from swarmsearch_env.sweeps import SweepSpecError, sweep_spec_from_dict

    spec = sweep_spec_from_dict({"grid": {"scenario": ["open-arena"]}, "max_time": 5.0,
                                 "env_options": {"k_neighbours": 2}})
    assert spec.env_config() == EnvConfig(max_time=5.0, k_neighbours=2)
    with pytest.raises(SweepSpecError, match="k_neighbours"):
        sweep_spec_from_dict({"grid": {"scenario": ["open-arena"]},
                              "env_options": {"k_neighbours": -1}})
