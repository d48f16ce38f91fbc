"""Training learned swarm policies with stable-baselines3: ``swarmsearch train``.

    swarmsearch train --algo ppo --scenario random --timesteps 2000000 --out runs/ppo

One shared network for every robot (parameter sharing) is trained on a
:class:`~swarmsearch_env.vector.SwarmVecEnv` (``--arenas`` arenas stepped as
one batched env, every robot a slot) under ``VecMonitor`` and reward
normalisation (``VecNormalize``, rewards only: the saved model needs nothing
else to act). Time steps count robot steps
(agent-steps): one control step of an 8-robot arena is 8.

Writes to ``--out``: ``model.zip`` (final), ``best_model.zip`` (best periodic
evaluation), ``checkpoints/``, ``config.json``, ``eval.jsonl`` (one line per
evaluation), ``progress.csv`` (SB3's training log), ``summary.json``, and
TensorBoard event files with ``--tensorboard``.
The model loads as a policy with
:func:`~swarmsearch_env.policies.sb3.load_sb3_policy` (``--policy ppo:PATH``).

Scenario "random" trains on random layouts (obstacles, target, robots), drawn
from a :class:`~swarmsearch_env.vector.LayoutPool` that keeps renewing itself
(``--layout-pool``; building a layout costs more than an episode); periodic
evaluations run on held-out seeds, on the paper arena and on random layouts
that training never draws. ``--layout-field mixed`` draws each layout's fitness
field too (distance, noisy distance, occluded light or decoy lights; see
:func:`~swarmsearch_env.scenario.random_layout`), for training and for the
"random" evaluations; ``--eval-scenarios`` can name the hard suite's scenarios.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .extras import missing_extra

try:
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
except ImportError as exc:
    raise missing_extra("swarmsearch train (swarmsearch_env.training)", exc) from exc

from .config import LAYOUT_FAMILIES, EnvConfig, RewardWeights
from .core import GENERATED
from .env import SwarmSearchEnv
from .experiments import run_episode
from .scenario import LAYOUT_FIELDS
from .vector import make_vec_env

EVAL_SEED_BASE = 1_000_000  # evaluation seeds and layout seeds start here, away from training's


@dataclass
class TrainConfig:
    """Everything a training run depends on (saved as config.json)."""

    algo: str = "ppo"
    scenario: str = "random"  # a named scenario, or "random" for a new layout every reset
    # scenario "random": the field of the layouts (scenario.LAYOUT_FIELDS; "mixed": drawn per
    # layout among distance, noisy distance, occluded light and decoy lights)
    layout_field: str = "distance"
    n_robots: int = 8
    timesteps: int = 2_000_000  # agent-steps
    arenas: int = 8
    seed: int = 0
    out: str = "runs/ppo"
    max_time: float = 300.0  # s, episode length in training
    layout_pool: int = 64  # random layouts kept and renewed (see vector.LayoutPool); 0 = none
    # reward weights in training (evaluation reports physical figures, not rewards)
    reward_weights: RewardWeights = RewardWeights()
    max_minutes: float | None = None  # wall-clock cap on training (stops cleanly)
    eval_every: int = 250_000  # agent-steps between evaluations; 0 = none
    eval_episodes: int = 4  # per evaluation scenario
    eval_scenarios: tuple[str, ...] = ("paper-arena", "random")
    checkpoint_every: int = 500_000  # agent-steps; 0 = none
    tensorboard: bool = False  # TensorBoard event files in ``out`` (needs tensorboard)
    threads: int = 1  # torch threads
    progress: bool = True
    # PPO
    n_steps: int = 128  # per slot and rollout
    batch_size: int = 2048
    n_epochs: int = 5
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    net_arch: tuple[int, ...] = (128, 128)
    normalize_reward: bool = True
    # train under mechanical PSO's avoidance layer (policies.sb3.shielded_vec_env); the
    # model then acts as ShieldedPolicy (load_sb3_policy(..., shielded=True))
    shield: bool = False
    # scenario "random": the generator of the layouts (config.LAYOUT_FAMILIES; "traps" and
    # "traps-heldout" are also scenario names of their own)
    layout_family: str = "boxes"
    memory: bool = False  # the observation's memory fields (EnvConfig.memory)
    # a warm start by imitation of a hand-written policy before PPO (imitation.py): its
    # name (imitation.EXPERTS) or None, agent-steps of demonstrations per round, rounds
    imitate: str | None = None
    imitate_steps: int = 400_000
    imitate_rounds: int = 2
    # PPO rollouts (after the warm start) in which only the critic learns, so that a cloned
    # actor is not pushed around by a value function that knows nothing yet
    critic_warmup: int = 0

    def __post_init__(self) -> None:
        self.env_config()  # the env options are checked now, naming the field
        if self.imitate is not None:
            self.imitation()
        if isinstance(self.critic_warmup, bool) or not isinstance(self.critic_warmup, int) or (
                self.critic_warmup < 0):
            raise ValueError(f"critic_warmup must be an integer >= 0, got {self.critic_warmup}")

    def env_config(self) -> EnvConfig:
        """The training arenas' :class:`~swarmsearch_env.config.EnvConfig` (generated
        scenarios, "random", "traps" and "traps-heldout": a new layout every reset, of
        ``layout_field``; failed robots keep their slots)."""
        family = self.scenario if self.scenario in ("traps", "traps-heldout") else (
            self.layout_family)
        return EnvConfig(n_robots=self.n_robots, max_time=self.max_time,
                         randomize_layout=self.scenario in GENERATED,
                         layout_field=self.layout_field, layout_family=family,
                         reward_weights=self.reward_weights, dead_agents="keep",
                         memory=self.memory)

    def imitation(self) -> Any:
        """The :class:`~.imitation.ImitationConfig` of the warm start (``imitate`` set)."""
        from .imitation import ImitationConfig

        return ImitationConfig(expert=self.imitate, steps=self.imitate_steps,
                               rounds=self.imitate_rounds)


def make_training_env(config: TrainConfig, seed: int | None = None) -> Any:
    """The training VecEnv of ``config``, seeded with ``seed`` (default ``config.seed``);
    generated scenarios draw a layout every reset."""
    env_config = config.env_config()
    venv = make_vec_env(
        config.scenario, config.arenas, seed=config.seed if seed is None else seed,
        config=env_config,
        layout_pool=config.layout_pool if env_config.randomize_layout else 0)
    if not config.shield:
        return venv
    from .policies.sb3 import shielded_vec_env

    return shielded_vec_env(venv)


def make_eval_env(scenario: str, index: int, n_robots: int, max_time: float,
                  layout_field: str = "distance", memory: bool = False,
                  layout_family: str = "boxes") -> SwarmSearchEnv:
    """Evaluation arena number ``index`` of ``scenario`` (generated layouts, "random",
    "traps", "traps-heldout": held-out layout seeds, with the field ``layout_field``;
    "random" of ``layout_family``)."""
    if scenario in GENERATED:
        family = layout_family if scenario == "random" else "boxes"
        config = EnvConfig(n_robots=n_robots, max_time=max_time,
                           layout_seed=EVAL_SEED_BASE + index, layout_field=layout_field,
                           memory=memory, layout_family=family)
    else:
        config = EnvConfig(n_robots=n_robots, max_time=max_time, memory=memory)
    return SwarmSearchEnv(scenario, config=config)


def evaluate(policy: Any, scenario: str, episodes: int, n_robots: int = 8,
             max_time: float = 300.0, layout_field: str = "distance",
             on_episode: Callable[[dict[str, Any]], None] | None = None,
             memory: bool = False, layout_family: str = "boxes") -> list[dict[str, Any]]:
    """Per-episode metrics of ``policy`` on ``episodes`` held-out seeds (and layouts) of a scenario.

    Args:
        policy: a Policy, or a callable ``env -> Policy`` for policies built per env.
        scenario: the scenario ("random": held-out layout seeds).
        episodes: how many.
        n_robots, max_time, layout_field: the episodes' swarm, limit and random-layout field.
        on_episode: called with each episode's metrics (progress).
        memory: the observation's memory fields (as the policy was trained).
        layout_family: the generator of "random" layouts.

    Returns:
        One metrics dict per episode.
    """
    results = []
    for k in range(episodes):
        env = make_eval_env(scenario, k, n_robots, max_time, layout_field, memory,
                            layout_family)
        p = policy(env) if callable(policy) and not hasattr(policy, "act") else policy
        metrics = run_episode(env, p, seed=EVAL_SEED_BASE + k).metrics
        results.append({**metrics, "eval_scenario": scenario})
        env.close()
        if on_episode is not None:
            on_episode(results[-1])
    return results


def eval_layouts(scenario: str, episodes: int, config: TrainConfig) -> list[Any] | None:
    """The held-out layouts of a generated evaluation scenario (None for a named one)."""
    from .core import generate_layout

    if scenario not in GENERATED:
        return None
    family = config.layout_family if scenario == "random" else scenario
    return [generate_layout(EVAL_SEED_BASE + k, config.n_robots, config.layout_field, family)
            for k in range(episodes)]


def evaluate_model(model: Any, scenario: str, config: TrainConfig) -> list[dict[str, Any]]:
    """``config.eval_episodes`` held-out episodes of ``model`` on ``scenario``, side by side
    in one core (actions sampled, as the benchmarks act, with each episode's own noise; under
    the shield if it trains under it)."""
    from .experiments import run_batched_episodes
    from .policies.sb3 import LearnedArrayPolicy

    episodes = config.eval_episodes
    layouts = eval_layouts(scenario, episodes, config)
    seeds = [EVAL_SEED_BASE + k for k in range(episodes)]
    rows = run_batched_episodes(
        lambda core: LearnedArrayPolicy(model, core, shielded=config.shield,
                                        deterministic=False),
        seeds, layouts[0] if layouts else scenario, n_arenas=episodes, scenarios=layouts,
        max_time=config.max_time, memory=config.memory,
        n_robots=None if layouts else config.n_robots)
    return [{**r, "eval_scenario": scenario} for r in rows]


def summarise(results: Sequence[dict[str, Any]], max_time: float = 300.0) -> dict[str, Any]:
    """Success rate, median search time (failures count as max_time), energy, collisions."""
    if not results:
        return {"episodes": 0}
    times = [r["search_time"] if r["success"] else max_time for r in results]
    return {
        "episodes": len(results),
        "success_rate": float(np.mean([r["success"] for r in results])),
        "median_search_time": float(statistics.median(times)),
        "mean_energy": float(np.mean([r["energy_total"] for r in results])),
        "mean_collisions": float(np.mean([r["collisions_total"] for r in results])),
    }


# config fields that a resumed run may change (the rest must be the run's own)
RESUMABLE = ("timesteps", "max_minutes", "progress", "threads", "tensorboard", "eval_every",
             "checkpoint_every")


class Deadline:
    """The wall-clock end of a run (``--max-minutes``), evaluations included; none: never.

    Time spent in earlier sittings of a resumed run does not count: ``--max-minutes`` caps
    this sitting.
    """

    def __init__(self, minutes: float | None) -> None:
        self.at = None if minutes is None else time.monotonic() + 60.0 * minutes

    def left(self) -> float:
        """Seconds left (inf without a deadline)."""
        return math.inf if self.at is None else self.at - time.monotonic()


class ProgressCallback(BaseCallback):
    """A tqdm progress bar over agent-steps (SB3's own needs ``rich``): the rate is
    agent-steps/s and the bar's ETA that of the whole run, from where a resumed run goes on."""

    def __init__(self, total: int) -> None:
        super().__init__()
        self.total = total
        self.bar: Any = None

    def _on_training_start(self) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=self.total, initial=self.num_timesteps, desc="training",
                        unit="agent-step", unit_scale=True, smoothing=0.05, file=sys.stderr,
                        mininterval=0.1 if sys.stderr.isatty() else 30.0)

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)
        return True

    def _on_training_end(self) -> None:
        self.bar.close()


class WallClockLimit(BaseCallback):
    """Stops training when the deadline, less ``reserve()`` seconds (the final
    evaluation's expected length), has come."""

    def __init__(self, deadline: Deadline, reserve: Callable[[], float] = lambda: 0.0) -> None:
        super().__init__()
        self.deadline = deadline
        self.reserve = reserve

    def _on_step(self) -> bool:
        return self.deadline.left() > self.reserve()


class CriticWarmup(BaseCallback):
    """Freezes the actor (its network, output layer and action noise) for the first
    ``rollouts`` PPO updates, so that the critic learns the warm-started actor's values
    before the actor follows its advantages."""

    def __init__(self, rollouts: int) -> None:
        super().__init__()
        self.rollouts = rollouts
        self.seen = 0

    def _actor(self) -> list[Any]:
        policy = self.model.policy
        return (list(policy.mlp_extractor.policy_net.parameters())
                + list(policy.action_net.parameters()) + [policy.log_std])

    def _on_training_start(self) -> None:
        if self.rollouts > 0:
            for p in self._actor():
                p.requires_grad_(False)

    def _on_rollout_end(self) -> None:
        self.seen += 1
        if self.seen == self.rollouts + 1:  # the update after this rollout moves the actor
            for p in self._actor():
                p.requires_grad_(True)

    def _on_step(self) -> bool:
        return True


class StateCallback(BaseCallback):
    """Writes ``state.json`` (agent-steps, wall time of all sittings) at every checkpoint, so
    that a run killed between checkpoints resumes with its wall time counted."""

    def __init__(self, out: Path, state: dict[str, Any], every: int, start: float) -> None:
        super().__init__()
        self.out, self.state, self.every, self.start = out, state, every, start
        self.before = float(state["wall_time"])
        self.next = 0

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next:
            self.next = (self.num_timesteps // self.every + 1) * self.every
            state = {**self.state, "timesteps": int(self.num_timesteps),
                     "wall_time": self.before + time.perf_counter() - self.start}
            (self.out / "state.json").write_text(json.dumps(state, indent=2) + "\n")
        return True


class SwarmEvalCallback(BaseCallback):
    """Every ``every`` agent-steps: evaluate the current model as a swarm policy, keep the best.

    Writes a line to ``eval.jsonl`` per evaluation and logs ``eval/<scenario>/...`` figures;
    the best (highest mean success rate, then shortest median search time) is
    ``best_model.zip``. An evaluation that could not end before the deadline is not
    started; one that the deadline cuts short is recorded with ``"cut_short": true``.
    """

    def __init__(self, config: TrainConfig, out: Path, start: float,
                 deadline: Deadline | None = None, wall_before: float = 0.0) -> None:
        super().__init__()
        self.config = config
        self.out = out
        self.start = start
        self.deadline = deadline or Deadline(None)
        self.wall_before = wall_before  # s of wall time in earlier sittings
        self.next_eval = config.eval_every
        self.best: tuple[float, float] | None = None
        self.last_duration = 0.0  # s, the last evaluation's wall time

    def restore(self, timesteps: int) -> None:
        """Carry on after ``timesteps`` (a resumed run): the best so far from eval.jsonl."""
        every = self.config.eval_every
        self.next_eval = (timesteps // every + 1) * every if every > 0 else 0
        path = self.out / "eval.jsonl"
        for line in path.read_text().splitlines() if path.exists() else []:
            record = json.loads(line)
            self.last_duration = float(record.get("duration", self.last_duration))
            score = self.score(record)
            if score is not None and (self.best is None or score > self.best):
                self.best = score

    def score(self, record: dict[str, Any]) -> tuple[float, float] | None:
        """(mean success rate, minus the mean median time) of an evaluation record."""
        figures = [record[s] for s in self.config.eval_scenarios
                   if isinstance(record.get(s), dict) and record[s].get("episodes")]
        if not figures:
            return None
        return (float(np.mean([f["success_rate"] for f in figures])),
                -float(np.mean([f["median_search_time"] for f in figures])))

    def _on_step(self) -> bool:
        if self.config.eval_every > 0 and self.num_timesteps >= self.next_eval:
            self.next_eval += self.config.eval_every
            # one that cannot end in time is skipped (the final evaluation needs its time too)
            if self.deadline.left() > 2.0 * self.last_duration:
                self.run_evaluation()
        return True

    def run_evaluation(self, final: bool = False) -> dict[str, Any]:
        """Evaluate now (a progress bar over the episodes when the config shows progress)."""
        from tqdm import tqdm

        cfg = self.config
        began = time.perf_counter()
        record: dict[str, Any] = {
            "timesteps": self.num_timesteps,
            "wall_time": self.wall_before + time.perf_counter() - self.start}
        bar = tqdm(total=len(cfg.eval_scenarios) * cfg.eval_episodes, unit="episode",
                   desc="final evaluation" if final else "evaluation", leave=final,
                   disable=not cfg.progress, file=sys.stderr)
        cut = False
        for scenario in cfg.eval_scenarios:
            if self.deadline.left() <= 0:
                cut = True
                break
            bar.set_postfix_str(scenario)
            results = evaluate_model(self.model, scenario, cfg)
            bar.update(len(results))
            summary = summarise(results, cfg.max_time)
            record[scenario] = summary
            for key, value in summary.items():
                self.logger.record(f"eval/{scenario}/{key}", value)
        bar.close()
        self.last_duration = time.perf_counter() - began
        record["duration"] = self.last_duration
        if cut:
            record["cut_short"] = True
        with open(self.out / "eval.jsonl", "a") as f:
            f.write(json.dumps(record) + "\n")
        score = self.score(record)
        if not cut and score is not None and (self.best is None or score > self.best):
            self.best = score
            self.model.save(self.out / "best_model.zip")
        return record


def make_model(config: TrainConfig, venv: Any) -> Any:
    """The SB3 algorithm of ``config`` on ``venv``."""
    if config.algo != "ppo":
        raise ValueError(f"unknown algorithm {config.algo!r}; only 'ppo' is supported")
    from stable_baselines3 import PPO

    return PPO(
        "MlpPolicy", venv, n_steps=config.n_steps, batch_size=config.batch_size,
        n_epochs=config.n_epochs, learning_rate=config.learning_rate, gamma=config.gamma,
        gae_lambda=config.gae_lambda, clip_range=config.clip_range, ent_coef=config.ent_coef,
        policy_kwargs={"net_arch": list(config.net_arch)}, seed=config.seed, device="cpu",
        verbose=0)


def rollout_timesteps(config: TrainConfig, slots: int) -> tuple[int, int]:
    """(agent-steps to train, agent-steps per rollout): ``timesteps`` rounded up to whole
    rollouts of ``n_steps`` x ``slots`` (PPO collects whole rollouts before it stops)."""
    rollout = config.n_steps * slots
    return math.ceil(config.timesteps / rollout) * rollout, rollout


def _config_record(config: TrainConfig) -> dict[str, Any]:
    """config.json's content: the config, and the observation the model is trained on."""
    record = json.loads(json.dumps(dataclasses.asdict(config)))
    env = config.env_config()
    record["observation"] = observation_signature(env, config.n_robots)
    return record


def observation_signature(env_config: EnvConfig, n_robots: int | None) -> dict[str, Any]:
    """What a model's observation depends on: k neighbours, laser, memory, swarm size."""
    return {"k_neighbours": env_config.k_neighbours, "laser": env_config.laser,
            "memory": env_config.memory, "n_robots": n_robots}


def check_resumable(saved: dict[str, Any], config: TrainConfig) -> None:
    """ValueError naming the first field in which ``config`` differs from the ``saved``
    config.json of the run (the fields of :data:`RESUMABLE` may differ)."""
    now = _config_record(config)
    for name in sorted(set(saved) | set(now)):
        if name in RESUMABLE or name == "observation":
            continue
        if saved.get(name) != now.get(name):
            raise ValueError(f"--resume: the run in {config.out} was trained with {name} = "
                             f"{saved.get(name)!r}, this command gives {now.get(name)!r}; "
                             "resume with the run's own options, or train into a new --out")


def latest_checkpoint(out: Path, algo: str = "ppo") -> tuple[Path, Path | None, int] | None:
    """(model, normaliser or None, agent-steps) of the newest checkpoint in ``out``."""
    found = []
    for path in (out / "checkpoints").glob(f"{algo}_*_steps.zip"):
        try:
            found.append((int(path.stem.split("_")[-2]), path))
        except ValueError:
            continue
    if not found:
        return None
    steps, path = max(found)
    norm = out / "checkpoints" / f"{algo}_vecnormalize_{steps}_steps.pkl"
    return path, norm if norm.exists() else None, steps


def _save_checkpoint(model: Any, venv: Any, out: Path, algo: str) -> None:
    """A checkpoint now (model, normaliser): where a resumed run goes on."""
    from stable_baselines3.common.vec_env import VecNormalize

    folder = out / "checkpoints"
    folder.mkdir(parents=True, exist_ok=True)
    steps = int(model.num_timesteps)
    model.save(folder / f"{algo}_{steps}_steps.zip")
    if isinstance(venv, VecNormalize):
        venv.save(str(folder / f"{algo}_vecnormalize_{steps}_steps.pkl"))


def train(config: TrainConfig, resume: bool = False) -> dict[str, Any]:
    """Train, evaluate periodically, checkpoint and save; returns the run summary.

    Trains ``timesteps`` rounded up to whole rollouts (see :func:`rollout_timesteps`;
    said on stderr when that changes the figure). ``resume``: go on from the newest
    checkpoint in ``config.out`` (the model, its optimiser and reward normaliser, the
    agent-steps done, the best evaluation), refused if the run's config.json differs from
    ``config`` in a field outside :data:`RESUMABLE`. A resumed run draws its layouts and
    noise afresh (seeded from the seed and the agent-steps done), so it is not bit for bit
    the run that was never stopped.
    """
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import configure as configure_logger
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    deadline = Deadline(config.max_minutes)
    torch.set_num_threads(max(1, config.threads))
    if config.tensorboard:
        try:
            import tensorboard  # noqa: F401
        except ImportError as exc:
            raise ValueError("--tensorboard needs the tensorboard package "
                             "(pip install tensorboard)") from exc
    out = Path(config.out)
    checkpoint = None
    state: dict[str, Any] = {"wall_time": 0.0, "imitation": None}
    if resume:
        saved_path = out / "config.json"
        if not saved_path.exists():
            raise FileNotFoundError(f"--resume: no run in {out} (no config.json)")
        check_resumable(json.loads(saved_path.read_text()), config)
        checkpoint = latest_checkpoint(out, config.algo)
        if checkpoint is None:
            raise FileNotFoundError(f"--resume: no checkpoint in {out / 'checkpoints'}")
        if (out / "state.json").exists():
            state = json.loads((out / "state.json").read_text())
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(_config_record(config), indent=2) + "\n")
    if not resume:
        (out / "eval.jsonl").write_text("")
    train_env = make_training_env(config, seed=config.seed + (checkpoint[2] if checkpoint
                                                               else 0))
    venv: Any = VecMonitor(train_env)
    if checkpoint is not None and checkpoint[1] is not None:
        venv = VecNormalize.load(str(checkpoint[1]), venv)
    elif config.normalize_reward:
        venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=config.gamma)
    if checkpoint is not None:
        model = PPO.load(str(checkpoint[0]), env=venv, device="cpu")
    else:
        model = make_model(config, venv)
    formats = ["csv", "tensorboard"] if config.tensorboard else ["csv"]
    model.set_logger(configure_logger(str(out), formats))
    start = time.perf_counter()
    if checkpoint is None and config.imitate is not None:
        from .imitation import warm_start

        raw = train_env.venv if config.shield else train_env
        state["imitation"] = warm_start(model, raw, config.imitation(), config.seed,
                                        log=lambda m: print(m, file=sys.stderr))
        state["imitation_wall_time"] = time.perf_counter() - start
        # a run stopped from here on resumes without imitating again
        _save_checkpoint(model, venv, out, config.algo)
        (out / "state.json").write_text(json.dumps(
            {**state, "wall_time": state["imitation_wall_time"]}, indent=2) + "\n")
    learn_start = time.perf_counter()
    slots = venv.num_envs
    timesteps, rollout = rollout_timesteps(config, slots)
    if timesteps != config.timesteps:
        print(f"swarmsearch train: training {timesteps} agent-steps: --timesteps "
              f"{config.timesteps} rounded up to whole rollouts of {rollout} (--n-steps "
              f"{config.n_steps} x {slots} slots: {config.arenas} arenas x "
              f"{slots // config.arenas} robots)", file=sys.stderr)
    done_before = int(model.num_timesteps) if checkpoint is not None else 0
    callbacks: list[BaseCallback] = []
    evaluator = None
    if config.eval_every > 0:
        evaluator = SwarmEvalCallback(config, out, start, deadline, state["wall_time"])
        if checkpoint is not None:
            evaluator.restore(done_before)
        callbacks.append(evaluator)
    if config.checkpoint_every > 0:
        callbacks.append(CheckpointCallback(max(config.checkpoint_every // slots, 1),
                                            str(out / "checkpoints"), name_prefix=config.algo,
                                            save_vecnormalize=True))
    if config.checkpoint_every > 0:
        callbacks.append(StateCallback(out, state, config.checkpoint_every, start))
    if config.critic_warmup and checkpoint is None:
        callbacks.append(CriticWarmup(config.critic_warmup))
    if config.max_minutes is not None:
        callbacks.append(WallClockLimit(
            deadline, lambda: 1.2 * evaluator.last_duration if evaluator else 0.0))
    if config.progress:
        callbacks.append(ProgressCallback(timesteps))
    if timesteps > done_before and deadline.left() > 0:
        model.learn(timesteps - done_before, callback=CallbackList(callbacks),
                    reset_num_timesteps=checkpoint is None)
    sitting = time.perf_counter() - start
    state["wall_time"] = float(state["wall_time"]) + sitting
    state["timesteps"] = int(model.num_timesteps)
    model.save(out / "model.zip")
    _save_checkpoint(model, venv, out, config.algo)
    (out / "state.json").write_text(json.dumps(state, indent=2) + "\n")
    steps_now = int(model.num_timesteps) - done_before
    summary: dict[str, Any] = {"timesteps": int(model.num_timesteps),
                               "train_wall_time": state["wall_time"],
                               "sitting_wall_time": sitting,
                               "agent_steps_per_second":
                                   steps_now / max(time.perf_counter() - learn_start, 1e-9),
                               "finished": int(model.num_timesteps) >= timesteps,
                               "threads": config.threads, "cpu_count": os.cpu_count(),
                               "model": str(out / "model.zip")}
    if evaluator is not None:
        if deadline.left() > 0:
            final = evaluator.run_evaluation(final=True)
            summary["final_eval"] = {k: v for k, v in final.items() if isinstance(v, dict)}
        else:
            summary["final_eval_skipped"] = "the --max-minutes deadline had come"
        if not (out / "best_model.zip").exists():
            model.save(out / "best_model.zip")
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    venv.close()
    return summary


def build_parser() -> argparse.ArgumentParser:
    d = TrainConfig()
    p = argparse.ArgumentParser(prog="swarmsearch train",
                                description="Train a shared swarm policy with stable-baselines3.")
    p.add_argument("--algo", default=d.algo, choices=["ppo"])
    p.add_argument("--scenario", default=d.scenario,
                   help="named scenario, or 'random', 'traps', 'traps-heldout' for a new "
                        "generated layout every episode")
    p.add_argument("--layout-field", default=d.layout_field, choices=list(LAYOUT_FIELDS),
                   help="scenario 'random': the fitness field of the layouts ('mixed': drawn "
                        "per layout)")
    p.add_argument("--n-robots", type=int, default=d.n_robots)
    p.add_argument("--timesteps", type=int, default=d.timesteps,
                   help="agent-steps, rounded up to whole rollouts (--n-steps x slots)")
    p.add_argument("--arenas", type=int, default=d.arenas, help="arenas in the VecEnv")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--out", default=d.out)
    p.add_argument("--max-time", type=float, default=d.max_time, help="episode length, s")
    p.add_argument("--layout-pool", type=int, default=d.layout_pool,
                   help="scenario 'random': layouts kept and renewed; 0 = build every reset")
    p.add_argument("--max-minutes", type=float, default=None, help="wall-clock cap")
    p.add_argument("--eval-every", type=int, default=d.eval_every, help="agent-steps; 0 = off")
    p.add_argument("--eval-episodes", type=int, default=d.eval_episodes)
    p.add_argument("--eval-scenarios", nargs="+", default=list(d.eval_scenarios))
    p.add_argument("--checkpoint-every", type=int, default=d.checkpoint_every,
                   help="agent-steps; 0 = off")
    p.add_argument("--tensorboard", action="store_true", help="TensorBoard logs in --out")
    p.add_argument("--threads", type=int, default=d.threads, help="torch threads")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--n-steps", type=int, default=d.n_steps)
    p.add_argument("--batch-size", type=int, default=d.batch_size)
    p.add_argument("--n-epochs", type=int, default=d.n_epochs)
    p.add_argument("--learning-rate", type=float, default=d.learning_rate)
    p.add_argument("--gamma", type=float, default=d.gamma)
    p.add_argument("--ent-coef", type=float, default=d.ent_coef)
    p.add_argument("--net-arch", type=int, nargs="+", default=list(d.net_arch))
    p.add_argument("--shield", action="store_true",
                   help="train under mechanical PSO's avoidance layer (act with --shielded)")
    p.add_argument("--layout-family", default=d.layout_family, choices=list(LAYOUT_FAMILIES),
                   help="scenario 'random': the generator of the layouts")
    p.add_argument("--memory", action="store_true",
                   help="observe the memory fields (time since the bests improved, fitness "
                        "history, displacement, visit map)")
    p.add_argument("--imitate", default=None, choices=["mechanical-pso", "classic-pso"],
                   help="warm start: clone this policy's desired velocities (DAgger) first")
    p.add_argument("--imitate-steps", type=int, default=d.imitate_steps,
                   help="agent-steps of demonstrations per imitation round")
    p.add_argument("--imitate-rounds", type=int, default=d.imitate_rounds,
                   help="1: behaviour cloning; more: DAgger rounds")
    p.add_argument("--critic-warmup", type=int, default=d.critic_warmup,
                   help="first PPO updates in which only the critic learns")
    p.add_argument("--resume", action="store_true",
                   help="go on from the newest checkpoint in --out (same options)")
    w = d.reward_weights
    for name in ("improvement", "found", "time", "collision", "energy"):
        p.add_argument(f"--reward-{name}", type=float, default=getattr(w, name),
                       help=f"reward weight (RewardWeights.{name})")
    return p


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """The :class:`TrainConfig` of parsed command-line arguments."""
    if args.timesteps < 1 or args.arenas < 1 or args.n_robots < 1:
        raise ValueError("--timesteps, --arenas and --n-robots must be positive")
    if args.max_minutes is not None and not (args.max_minutes > 0 and math.isfinite(
            args.max_minutes)):
        raise ValueError("--max-minutes must be a positive number")
    return TrainConfig(
        algo=args.algo, scenario=args.scenario, layout_field=args.layout_field,
        n_robots=args.n_robots,
        timesteps=args.timesteps, arenas=args.arenas, seed=args.seed, out=args.out,
        max_time=args.max_time, layout_pool=args.layout_pool, max_minutes=args.max_minutes,
        eval_every=args.eval_every,
        eval_episodes=args.eval_episodes, eval_scenarios=tuple(args.eval_scenarios),
        checkpoint_every=args.checkpoint_every, tensorboard=args.tensorboard,
        threads=args.threads, progress=not args.no_progress, n_steps=args.n_steps,
        batch_size=args.batch_size, n_epochs=args.n_epochs, learning_rate=args.learning_rate,
        gamma=args.gamma, ent_coef=args.ent_coef, net_arch=tuple(args.net_arch),
        shield=args.shield, layout_family=args.layout_family, memory=args.memory,
        imitate=args.imitate, imitate_steps=args.imitate_steps,
        imitate_rounds=args.imitate_rounds, critic_warmup=args.critic_warmup,
        reward_weights=RewardWeights(
            improvement=args.reward_improvement, found=args.reward_found,
            time=args.reward_time, collision=args.reward_collision, energy=args.reward_energy))


def main(argv: Sequence[str] | None = None) -> int:
    """``swarmsearch train ...``: parse, train, print where the model is."""
    import sys

    args = build_parser().parse_args(argv)
    try:
        config = config_from_args(args)
        summary = train(config, resume=args.resume)
    except (ValueError, FileNotFoundError) as exc:
        print(f"swarmsearch train: error: {exc}", file=sys.stderr)
        return 2
    state = "" if summary["finished"] else " (stopped early: go on with --resume)"
    print(f"trained {summary['timesteps']} agent-steps in {summary['train_wall_time']:.0f} s "
          f"({summary['agent_steps_per_second']:.0f}/s this sitting){state}; model at "
          f"{summary['model']}")
    for scenario, figures in summary.get("final_eval", {}).items():
        print(f"  {scenario}: success {figures['success_rate']:.0%}, median search time "
              f"{figures['median_search_time']:.1f} s")
    return 0
