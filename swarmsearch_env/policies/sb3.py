"""A stable-baselines3 model as a swarm :class:`~swarmsearch_env.policies.base.Policy`.

One shared network drives every robot (parameter sharing, as trained on
:class:`~swarmsearch_env.vector.SwarmVecEnv`): the observations of the robots
present are stacked, the model predicts one action each, and a model trained
on normalised actions (``[-1, 1]^3``) has them scaled to the robot's limits by
:func:`~swarmsearch_env.core.scale_actions`.

    >>> policy = load_sb3_policy("runs/ppo/model.zip", env)
    >>> policy.reset(0); actions = policy.act(obs)
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from ..core import action_limits, scale_actions
from .base import MotionConfig, ObservationBatch, Policy, SwarmPolicy

ALGORITHMS = ("ppo", "a2c", "sac", "td3")


def check_model(model: Any, env: Any) -> bool:
    """ValueError unless ``model`` observes ``env``'s observation size; returns whether it acts
    in normalised actions (``[-1, 1]^3``)."""
    obs_shape = tuple(model.observation_space.shape)
    if obs_shape != (env.obs_size,):
        raise ValueError(f"the model observes {obs_shape}, the env gives ({env.obs_size},): "
                         "make the env with the options the model was trained with "
                         "(k_neighbours, laser, memory; see trained_observation)")
    space = model.action_space
    return bool(np.allclose(space.low, -1.0) and np.allclose(space.high, 1.0))


class SB3Policy(Policy):
    """Acts with an SB3 model; deterministic (the distribution's mode) unless told otherwise.

    ``max_speed`` (m/s) optionally caps the commanded linear speed ``|(vx, vy)|``, as the
    hand-written policies cap theirs; the model was not trained under the cap.
    """

    name: ClassVar[str] = "ppo"

    def __init__(self, model: Any, env: Any, *, deterministic: bool = True,
                 max_speed: float | None = None) -> None:
        self.normalized = check_model(model, env)
        if max_speed is not None and not max_speed > 0:
            raise ValueError(f"max_speed must be positive, got {max_speed}")
        self.model = model
        self.deterministic = deterministic
        self.max_speed = max_speed
        self.limits = action_limits(env)

    def reset(self, seed: int | None = None) -> None:
        """Seed the model's sampling (torch's global generator) when not deterministic."""
        if seed is not None and not self.deterministic:
            import torch

            torch.manual_seed(seed)

    def act(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        agents = list(observations)
        if not agents:
            return {}
        obs = np.stack([np.asarray(observations[a], dtype=np.float32) for a in agents])
        actions, _ = self.model.predict(obs, deterministic=self.deterministic)
        actions = np.asarray(actions, dtype=np.float32).reshape(len(agents), -1)
        if self.normalized:
            actions = scale_actions(actions, self.limits)
        if self.max_speed is not None:
            speed = np.linalg.norm(actions[:, :2], axis=1, keepdims=True)
            actions[:, :2] *= np.minimum(1.0, self.max_speed / np.maximum(speed, 1e-12))
        return {a: actions[k].astype(np.float32) for k, a in enumerate(agents)}


class ShieldedPolicy(SwarmPolicy):
    """A learned policy under the hand-written policies' avoidance layer (a safety shield).

    The model proposes each robot's velocity; as for mechanical PSO, it is then
    capped (``motion.max_speed``, ``max_accel``), made safe by the avoidance
    layer (:mod:`.avoidance`, which has priority) and sent with the heading
    control of :class:`~.base.SwarmPolicy`; the model's own turn rate is not used.

    ``act`` (one arena's dict) asks ``learned`` for the proposals; on arrays the
    proposals are given: :meth:`propose` (A, N, 3) body-frame commands, then ``act_array``
    (what :func:`shielded_vec_env` does while training, ``learned`` None).
    """

    name: ClassVar[str] = "ppo-shielded"

    def __init__(self, learned: Policy | None, env: Any,
                 motion: MotionConfig | None = None) -> None:
        super().__init__(env, MotionConfig() if motion is None else motion)
        self.learned = learned
        self.proposed = np.zeros((self.n, 3))  # body-frame commands proposed, a row per robot

    def reset(self, seed: Any = None, arenas: Any = None, *,
              bounds: np.ndarray | None = None) -> None:
        super().reset(seed, arenas, bounds=bounds)
        if self.learned is not None:
            self.learned.reset(seed)

    def propose(self, commands: np.ndarray) -> None:
        """The learner's (A, N, 3) body-frame commands for the next ``act_array``."""
        self.proposed = np.asarray(commands, dtype=float).reshape(self.n, 3)

    def act(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        if self.learned is None:
            raise ValueError("a shield without a learned policy acts on arrays: propose(), "
                             "then act_array()")
        proposed = self.learned.act(observations)
        for agent, command in proposed.items():
            self.proposed[self.agent_index[agent]] = command
        return super().act(observations)

    def desired_velocity(self, batch: ObservationBatch) -> np.ndarray:
        """The proposed body-frame (vx, vy), turned into the arena frame."""
        body = self.proposed[batch.index, :2]
        c, s = np.cos(batch.heading), np.sin(batch.heading)
        return np.column_stack([c * body[:, 0] - s * body[:, 1], s * body[:, 0] + c * body[:, 1]])


class LearnedArrayPolicy(ShieldedPolicy):
    """A model driving A arenas x N robots at once (``act_array``), under the avoidance layer
    (``shielded``) or not: one network call a step for every robot of every arena.

    Sampled actions (``deterministic=False``) take their noise from each arena's own
    generator (seeded by :meth:`reset`, as the hand-written policies' numbers are), so an
    episode does not depend on the arenas beside it, up to the network's float rounding in
    batches of another size.
    """

    name: ClassVar[str] = "ppo"

    def __init__(self, model: Any, env: Any, *, shielded: bool = True,
                 deterministic: bool = False, motion: MotionConfig | None = None,
                 max_speed: float | None = None) -> None:
        super().__init__(None, env, motion)
        self.normalized = check_model(model, env)
        self.model = model
        self.shielded = shielded
        self.deterministic = deterministic
        self.max_speed = max_speed
        self.limits = action_limits(env)
        space = model.action_space
        self.space_low = np.asarray(space.low, dtype=np.float64)
        self.space_high = np.asarray(space.high, dtype=np.float64)

    def actions(self, flat: np.ndarray) -> np.ndarray:
        """(n, 3) commands (m/s, rad/s) of (n, obs) observations: the distribution's mode,
        or a sample with this arena's noise."""
        import torch

        with torch.no_grad():
            dist = self.model.policy.get_distribution(torch.as_tensor(flat, dtype=torch.float32))
            mean = dist.distribution.mean.numpy().astype(np.float64)
            std = dist.distribution.stddev.numpy().astype(np.float64)
        if not self.deterministic:
            noise = self.draw(np.arange(self.n), lambda g, n: g.standard_normal((n, 3)))
            mean = mean + std * noise
        action = np.clip(mean, self.space_low, self.space_high)
        return scale_actions(action, self.limits) if self.normalized else action

    def act_array(self, observations: np.ndarray, active: np.ndarray | None = None
                  ) -> np.ndarray:
        A, N = self.n_arenas, self.robots_per_arena
        obs = np.asarray(observations, dtype=np.float32)
        if not self._was_reset:
            self.reset(None)
        commands = self.actions(obs.reshape(A * N, -1)).reshape(A, N, 3)
        if self.shielded:
            self.propose(commands)
            return super().act_array(obs, active)
        if self.max_speed is not None:
            speed = np.linalg.norm(commands[..., :2], axis=-1, keepdims=True)
            commands[..., :2] *= np.minimum(1.0, self.max_speed / np.maximum(speed, 1e-12))
        mask = np.any(obs != 0, axis=-1) if active is None else np.asarray(active, bool)
        self._tick()
        return np.where(mask[..., None], commands, 0.0).astype(np.float32)


def learned_array_policy(spec: str, env: Any, *, deterministic: bool = False,
                         max_speed: float | None = None) -> LearnedArrayPolicy:
    """The :class:`LearnedArrayPolicy` of ``"ppo:PATH"`` or ``"ppo-shielded:PATH"`` (a file
    or a shipped model's name) for the arenas of ``env`` (a core), checked against the
    observation the model was trained on."""
    import stable_baselines3 as sb3

    kind, _, where = spec.partition(":")
    shielded = kind.endswith("-shielded")
    algo = kind.removesuffix("-shielded")
    if algo not in ALGORITHMS or not where:
        raise ValueError(f"a learned policy is ALGO:PATH or ALGO-shielded:PATH with ALGO one "
                         f"of {list(ALGORITHMS)}, got {spec!r}")
    path = Path(where)
    if not path.exists():
        shipped = shipped_models()
        if where not in shipped:
            raise FileNotFoundError(f"no model file at {path}, and no model of that name ships "
                                    f"with the package (shipped: {sorted(shipped)})")
        path = shipped[where]
    check_observation(trained_observation(path), env, path)
    model = getattr(sb3, algo.upper()).load(str(path), device="cpu")
    motion = MotionConfig() if max_speed is None else MotionConfig(max_speed=max_speed)
    policy = LearnedArrayPolicy(model, env, shielded=shielded, deterministic=deterministic,
                                motion=motion, max_speed=max_speed)
    policy.name = kind  # type: ignore[misc]  # "ppo" or "ppo-shielded", as in the tables
    return policy


def shielded_vec_env(venv: Any, motion: MotionConfig | None = None) -> Any:
    """``venv`` (a :class:`~swarmsearch_env.vector.SwarmVecEnv`, normalised actions) with every
    slot's action passed through the shield, on the core's arrays.

    Training a policy this way makes the avoidance layer part of the world it
    learns in, as :class:`ShieldedPolicy` is where it acts; the learner's turn
    rate is ignored (the shield steers the heading). An arena that ends restarts its
    shield (clocks, motion and avoidance state, the new layout's walls).
    """
    from stable_baselines3.common.vec_env import VecEnvWrapper

    core = venv.core

    class ShieldedVecEnv(VecEnvWrapper):
        def __init__(self) -> None:
            super().__init__(venv)
            self.shield = ShieldedPolicy(None, core, motion)
            self.limits = venv.limits
            self.shape = (core.n_arenas, core.n_robots)
            self.obs = np.zeros(self.shape + (core.obs_size,), np.float32)

        def reset(self) -> np.ndarray:
            obs = self.venv.reset()
            self.obs = obs.reshape(self.obs.shape)
            self.shield.reset(None, bounds=[s.arena.bounds() for s in core.scenarios])
            return obs

        def step_async(self, actions: np.ndarray) -> None:
            proposed = scale_actions(np.asarray(actions, np.float64).reshape(-1, 3),
                                     self.limits)
            live = core.live
            self.shield.propose(proposed.reshape(self.shape + (3,)))
            safe = self.shield.act_array(self.obs, live)  # failed robots' slots: zero
            self.venv.step_async((safe.reshape(-1, 3) / self.limits).astype(np.float32))

        def step_wait(self) -> Any:
            obs, rewards, dones, infos = self.venv.step_wait()
            ended = np.flatnonzero(dones.reshape(self.shape)[:, 0])
            if ended.size:
                self.shield.reset(None, ended,
                                  bounds=[core.scenarios[a].arena.bounds() for a in ended])
            self.obs = obs.reshape(self.obs.shape)
            return obs, rewards, dones, infos

    return ShieldedVecEnv()


def shipped_models() -> dict[str, Path]:
    """The trained models that ship with the package (``swarmsearch_env/models/NAME/``), by
    name: ``make_policy("ppo:NAME", env)`` loads one. Each folder holds ``model.zip``, the
    ``config.json`` it was trained with and ``TRAINED.md``, the command and seed."""
    root = Path(__file__).resolve().parent.parent / "models"
    if not root.is_dir():
        return {}
    return {d.name: d / "model.zip" for d in sorted(root.iterdir())
            if (d / "model.zip").exists()}


OBSERVATION_OPTIONS = ("k_neighbours", "laser", "memory")  # EnvConfig fields of the layout


def trained_observation(path: str | Path) -> dict[str, Any]:
    """The observation options a model file was trained with (from the ``config.json``
    beside it, or in the run folder above a checkpoint; a model without one, or from before
    the record, gets the defaults):
    ``k_neighbours``, ``laser``, ``memory`` and the swarm size ``n_robots`` (None: unknown).
    Build the env of a model with these (``parallel_env(..., memory=...)``)."""
    path = Path(path)
    if not path.exists() and str(path) in shipped_models():
        path = shipped_models()[str(path)]
    record = {}
    for folder in (path.parent, path.parent.parent):  # beside it, or a run's checkpoints/
        if (folder / "config.json").exists():
            record = json.loads((folder / "config.json").read_text())
            break
    seen = dict(record.get("observation") or {})
    defaults = {"k_neighbours": 4, "laser": False, "memory": False,
                "n_robots": record.get("n_robots")}
    return {name: seen.get(name, value) for name, value in defaults.items()}


def is_learned(spec: str) -> bool:
    """Whether a policy name is a learned model's (``ALGO:PATH``, ``ALGO-shielded:PATH``)."""
    algo, sep, _ = spec.partition(":")
    return bool(sep) and algo.removesuffix("-shielded") in ALGORITHMS


def learned_env_options(spec: str) -> dict[str, Any]:
    """The env options a policy name needs: a learned model's observation options
    (:data:`OBSERVATION_OPTIONS`, as it was trained), none for a hand-written policy."""
    if not is_learned(spec):
        return {}
    trained = trained_observation(spec.partition(":")[2])
    return {name: trained[name] for name in OBSERVATION_OPTIONS}


def check_observation(trained: dict[str, Any], env: Any, path: Any) -> None:
    """ValueError naming each observation option in which ``env`` differs from what the
    model at ``path`` was trained on; a warning for another swarm size (the layout is the
    same, but the model has not seen it)."""
    config = getattr(env, "config", None)
    if config is None:
        return
    wrong = [f"{name}={trained[name]!r} (this env: {getattr(config, name)!r})"
             for name in OBSERVATION_OPTIONS if getattr(config, name) != trained[name]]
    if wrong:
        fix = ", ".join(f"{name}={trained[name]!r}" for name in OBSERVATION_OPTIONS
                        if getattr(config, name) != trained[name])
        raise ValueError(f"the model {path} was trained on another observation: "
                         f"{'; '.join(wrong)}; make the env with {fix}")
    robots = len(getattr(env, "possible_agents", ()) or ()) or getattr(env, "n_robots", None)
    if trained.get("n_robots") and robots and robots != trained["n_robots"]:
        warnings.warn(f"the model {path} was trained with {trained['n_robots']} robots, this "
                      f"env has {robots}: the observation is the same, the swarm is not",
                      stacklevel=3)


def load_sb3_policy(path: str | Path, env: Any, *, algo: str = "ppo",
                    deterministic: bool = True, max_speed: float | None = None,
                    shielded: bool = False) -> SB3Policy | ShieldedPolicy:
    """Load an SB3 model file (``model.zip``) as a :class:`SB3Policy` for ``env`` (on CPU).

    ``path`` is a file, or the name of a model shipped with the package
    (:func:`shipped_models`).

    ``shielded=True`` puts it under the avoidance layer (:class:`ShieldedPolicy`,
    capped at ``max_speed`` or the hand-written policies' 0.5 m/s).

    Args:
        path: the model file, or a shipped model's name.
        env: the env it acts in (its observation size must be the model's).
        algo: "ppo", "a2c", "sac" or "td3".
        deterministic: act on the distribution's mode (else sample, seeded by ``reset``).
        max_speed: a cap on the commanded linear speed, m/s.
        shielded: under the avoidance layer.

    Returns:
        The policy (``reset(seed)``, ``act(observations)``).
    """
    import stable_baselines3 as sb3

    path = Path(path)
    if not path.exists():
        shipped = shipped_models()
        if str(path) not in shipped:
            raise FileNotFoundError(f"no model file at {path}, and no model of that name ships "
                                    f"with the package (shipped: {sorted(shipped)})")
        path = shipped[str(path)]
    if algo not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algo!r}; known: {list(ALGORITHMS)}")
    check_observation(trained_observation(path), env, path)
    model = getattr(sb3, algo.upper()).load(str(path), device="cpu")
    config = path.parent / "config.json"
    if not shielded and config.exists() and json.loads(config.read_text()).get("shield"):
        warnings.warn(f"{path} was trained under the avoidance layer (--shield): without "
                      "shielded=True (--shielded) it acts without it", stacklevel=2)
    if shielded:
        learned = SB3Policy(model, env, deterministic=deterministic)
        motion = MotionConfig() if max_speed is None else MotionConfig(max_speed=max_speed)
        shield = ShieldedPolicy(learned, env, motion)
        shield.name = f"{algo}-shielded"  # type: ignore[misc]
        return shield
    policy = SB3Policy(model, env, deterministic=deterministic, max_speed=max_speed)
    policy.name = algo  # type: ignore[misc]  # "ppo", as in the results tables
    return policy
