"""Imitation of a hand-written policy as the start of a learned one (behaviour cloning, DAgger).

PPO from a random network spends most of a short budget learning to move at all; a
network first taught what mechanical PSO asks for (its desired velocity, before the
avoidance layer) starts where the hand-written policy is, and reinforcement learning then
has to find only what is better. This is the usual warm start of learned controllers
(behaviour cloning, then DAgger: Ross et al., AISTATS 2011), here on the batched env.

The labels are the expert's *desired* velocities in each robot's body frame, normalised
as the learned policy's actions are (``[-1, 1]``; the turn rate 0), because the learned
policy is trained and acts under the same avoidance layer (:func:`.policies.sb3.
shielded_vec_env`): cloning the expert's safe commands instead would teach the network the
layer's work too. Round 0 lets the expert drive; in later rounds (DAgger) the network
drives under the shield and the expert, watching the same observations, labels what it
would have asked for.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .core import scale_actions
from .policies import make_array_policy
from .policies.base import MotionConfig
from .policies.sb3 import ShieldedPolicy

EXPERTS = ("mechanical-pso", "classic-pso")


@dataclass(frozen=True)
class ImitationConfig:
    """Demonstrations and fitting of a warm start (``swarmsearch train --imitate``)."""

    expert: str = "mechanical-pso"
    steps: int = 400_000  # agent-steps of demonstrations per round
    rounds: int = 2  # 1: behaviour cloning only; more: DAgger rounds (the network drives)
    epochs: int = 8  # passes over the aggregated data per round
    batch_size: int = 4096
    learning_rate: float = 1e-3
    log_std: float = -1.6  # the policy's action noise after the warm start (std ~0.2)

    def __post_init__(self) -> None:
        if self.expert not in EXPERTS:
            raise ValueError(f"imitation expert must be one of {', '.join(EXPERTS)}, "
                             f"got {self.expert!r}")
        for name in ("steps", "rounds", "epochs", "batch_size"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"imitation {name} must be an integer >= 1, got {value!r}")
        if not (self.learning_rate > 0 and math.isfinite(self.learning_rate)):
            raise ValueError(f"imitation learning_rate must be > 0, got {self.learning_rate}")


def body_frame_labels(desired: np.ndarray, heading: np.ndarray, limits: np.ndarray
                      ) -> np.ndarray:
    """(n, 3) normalised actions of arena-frame desired velocities ``desired`` (n, 2) of
    robots with ``heading`` (n, 2) = (cos, sin); the turn rate 0 (the shield steers)."""
    c, s = heading[:, 0], heading[:, 1]
    vx = c * desired[:, 0] + s * desired[:, 1]
    vy = -s * desired[:, 0] + c * desired[:, 1]
    labels = np.column_stack([vx / limits[0], vy / limits[1], np.zeros_like(vx)])
    return np.clip(labels, -1.0, 1.0).astype(np.float32)


def collect(venv: Any, config: ImitationConfig, seed: int,
            learner: Callable[[np.ndarray], np.ndarray] | None = None,
            motion: MotionConfig | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``config.steps`` agent-steps of (observation, label) pairs on ``venv`` (a
    :class:`~.vector.SwarmVecEnv` with normalised actions).

    Without ``learner`` the expert drives; with it (a function of (A N, obs) observations
    to (A N, 3) normalised actions) the learner drives under the avoidance layer and the
    expert only labels.

    Returns:
        ``(observations (n, obs) float32, labels (n, 3) float32)`` of the robots that acted.
    """
    core = venv.core
    A, N = core.n_arenas, core.n_robots
    expert = make_array_policy(config.expert, core)
    expert.reset(seed, bounds=[s.arena.bounds() for s in core.scenarios])
    shield = None
    if learner is not None:
        shield = ShieldedPolicy(None, core, motion)
        shield.reset(seed, bounds=[s.arena.bounds() for s in core.scenarios])
    limits = np.asarray(venv.limits, dtype=float)
    heading = core.layout["heading"]
    venv.seed(seed)
    obs = venv.reset()
    observations, labels, count = [], [], 0
    while count < config.steps:
        live = core.live.copy()
        grid = obs.reshape(A, N, -1)
        commands = expert.act_array(grid, live)
        rows = np.flatnonzero(live.reshape(-1))
        desired = expert.last_desired.reshape(A * N, 2)[rows]
        observations.append(obs[rows].copy())
        labels.append(body_frame_labels(desired, obs[rows][:, heading], limits))
        count += rows.size
        if shield is None:
            action = commands.reshape(-1, 3) / limits
        else:
            proposed = scale_actions(np.asarray(learner(obs), np.float64).reshape(-1, 3),
                                     limits)
            shield.propose(proposed.reshape(A, N, 3))
            action = shield.act_array(grid, live).reshape(-1, 3) / limits
        obs, _, dones, _ = venv.step(action.astype(np.float32))
        ended = np.flatnonzero(dones.reshape(A, N)[:, 0])
        if ended.size:
            bounds = [core.scenarios[a].arena.bounds() for a in ended]
            expert.reset(None, ended, bounds=bounds)
            if shield is not None:
                shield.reset(None, ended, bounds=bounds)
    return np.concatenate(observations), np.concatenate(labels)


def fit(model: Any, observations: np.ndarray, labels: np.ndarray, config: ImitationConfig,
        seed: int) -> float:
    """Fit the mean of ``model``'s policy (an SB3 PPO) to ``labels`` (mean squared error over
    the linear velocities), ``config.epochs`` passes; returns the last epoch's mean loss."""
    import torch

    policy = model.policy
    params = list(policy.mlp_extractor.policy_net.parameters()) + list(
        policy.action_net.parameters()) + list(policy.features_extractor.parameters())
    optimiser = torch.optim.Adam(params, lr=config.learning_rate)
    generator = torch.Generator().manual_seed(seed)
    x = torch.as_tensor(observations, dtype=torch.float32)
    y = torch.as_tensor(labels, dtype=torch.float32)
    n = x.shape[0]
    loss_sum = 0.0
    for _ in range(config.epochs):
        order = torch.randperm(n, generator=generator)
        loss_sum, batches = 0.0, 0
        for start in range(0, n, config.batch_size):
            take = order[start:start + config.batch_size]
            features = policy.extract_features(x[take], policy.pi_features_extractor)
            mean = policy.action_net(policy.mlp_extractor.forward_actor(features))
            loss = torch.mean((mean[:, :2] - y[take, :2]) ** 2)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            loss_sum, batches = loss_sum + loss.item(), batches + 1
        loss_sum /= max(batches, 1)
    with torch.no_grad():
        policy.log_std.fill_(config.log_std)
    return loss_sum


def warm_start(model: Any, venv: Any, config: ImitationConfig, seed: int,
               log: Callable[[str], None] = print) -> list[dict[str, float]]:
    """Behaviour cloning (round 0) and DAgger rounds on ``venv``; returns one record per
    round (agent-steps gathered, data size, loss)."""
    import torch

    def learner(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            actions, _ = model.predict(obs, deterministic=True)
        return np.asarray(actions)

    xs: list[np.ndarray] = []
    ys: list[np.ndarray] = []
    records = []
    for k in range(config.rounds):
        x, y = collect(venv, config, seed + 7919 * k, learner if k else None)
        xs.append(x)
        ys.append(y)
        loss = fit(model, np.concatenate(xs), np.concatenate(ys), config, seed + k)
        records.append({"round": k, "steps": int(x.shape[0]),
                        "data": int(sum(a.shape[0] for a in xs)), "loss": loss})
        log(f"imitation round {k}: {x.shape[0]} agent-steps ({'expert' if k == 0 else 'learner'}"
            f" drives), {records[-1]['data']} in all, loss {loss:.4f}")
    return records
