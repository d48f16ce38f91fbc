"""The warm start by imitation: labels in the body frame, a clone that asks what the expert asks."""

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

from swarmsearch_env.imitation import ImitationConfig, body_frame_labels, collect, fit, warm_start
from swarmsearch_env.vector import make_vec_env

torch.set_num_threads(1)


def test_labels_are_the_desired_velocity_in_the_body_frame_normalised() -> None:
    desired = np.array([[0.0, 0.5], [0.3, 0.0]])  # arena frame, m/s
    heading = np.array([[0.0, 1.0], [-1.0, 0.0]])  # facing +y; facing -x
    labels = body_frame_labels(desired, heading, np.array([1.0, 1.0, 3.0]))
    np.testing.assert_allclose(labels, [[0.5, 0.0, 0.0], [-0.3, 0.0, 0.0]], atol=1e-7)


def test_bad_imitation_options_name_the_field() -> None:
    with pytest.raises(ValueError, match="expert must be one of mechanical-pso, classic-pso"):
        ImitationConfig(expert="ppo")
    with pytest.raises(ValueError, match="rounds"):
        ImitationConfig(rounds=0)


def test_a_cloned_network_asks_for_what_the_expert_asks() -> None:
    venv = make_vec_env("paper-arena", 4, seed=0, n_robots=4, max_time=30.0,
                        dead_agents="keep", memory=True)
    config = ImitationConfig(steps=6000, rounds=2, epochs=30, batch_size=512)
    model = PPO("MlpPolicy", venv, n_steps=64, policy_kwargs={"net_arch": [64, 64]},
                seed=0, device="cpu")
    records = warm_start(model, venv, config, seed=0, log=lambda _: None)
    assert [r["round"] for r in records] == [0, 1]
    assert records[1]["data"] == records[0]["steps"] + records[1]["steps"]
    # fresh demonstrations, never fitted: the clone's mean against the expert's wish
    x, y = collect(venv, ImitationConfig(steps=2000), seed=99)
    with torch.no_grad():
        mean = model.policy.get_distribution(torch.as_tensor(x)).distribution.mean.numpy()
    moving = np.linalg.norm(y[:, :2], axis=1) > 0.05
    cosine = np.sum(mean[moving, :2] * y[moving, :2], axis=1) / (
        np.linalg.norm(mean[moving, :2], axis=1) * np.linalg.norm(y[moving, :2], axis=1))
    assert np.median(cosine) > 0.8
    assert model.policy.log_std.detach().mean().item() == pytest.approx(config.log_std)
    untrained = PPO("MlpPolicy", venv, policy_kwargs={"net_arch": [64, 64]}, seed=0,
                    device="cpu")
    with torch.no_grad():
        raw = untrained.policy.get_distribution(torch.as_tensor(x)).distribution.mean.numpy()
    assert np.mean((raw[:, :2] - y[:, :2]) ** 2) > 2 * np.mean((mean[:, :2] - y[:, :2]) ** 2)


def test_fit_lowers_the_loss_on_its_data() -> None:
    venv = make_vec_env("paper-arena", 2, seed=1, n_robots=4, max_time=20.0,
                        dead_agents="keep")
    model = PPO("MlpPolicy", venv, policy_kwargs={"net_arch": [32, 32]}, seed=1, device="cpu")
    x, y = collect(venv, ImitationConfig(steps=1500), seed=1)
    one = fit(model, x, y, ImitationConfig(epochs=1, batch_size=256), seed=0)
    more = fit(model, x, y, ImitationConfig(epochs=20, batch_size=256), seed=0)
    assert more < one
