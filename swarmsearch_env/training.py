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

from .config import EnvConfig, RewardWeights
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

    def __post_init__(self) -> None:
        self.env_config()  # the env options are checked now, naming the field

    def env_config(self) -> EnvConfig:
        """The training arenas' :class:`~swarmsearch_env.config.EnvConfig` ("random": a new
        layout every reset, of ``layout_field``; failed robots keep their slots)."""
        return EnvConfig(n_robots=self.n_robots, max_time=self.max_time,
                         randomize_layout=self.scenario == "random",
                         layout_field=self.layout_field, reward_weights=self.reward_weights,
                         dead_agents="keep")


def make_training_env(config: TrainConfig) -> Any:
    """The training VecEnv of ``config`` (seeded; "random" draws a layout every reset)."""
    env_config = config.env_config()
    venv = make_vec_env(
        config.scenario, config.arenas, seed=config.seed, config=env_config,
        layout_pool=config.layout_pool if env_config.randomize_layout else 0)
    if not config.shield:
        return venv
    from .policies.sb3 import shielded_vec_env

    return shielded_vec_env(venv)


def make_eval_env(scenario: str, index: int, n_robots: int, max_time: float,
                  layout_field: str = "distance") -> SwarmSearchEnv:
    """Evaluation arena number ``index`` of ``scenario`` ("random": held-out layout seeds,
    with the random-layout field ``layout_field``)."""
    if scenario == "random":
        config = EnvConfig(n_robots=n_robots, max_time=max_time,
                           layout_seed=EVAL_SEED_BASE + index, layout_field=layout_field)
    else:
        config = EnvConfig(n_robots=n_robots, max_time=max_time)
    return SwarmSearchEnv(scenario, config=config)


def evaluate(policy: Any, scenario: str, episodes: int, n_robots: int = 8,
             max_time: float = 300.0, layout_field: str = "distance",
             on_episode: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Per-episode metrics of ``policy`` on ``episodes`` held-out seeds (and layouts) of a scenario.

    Args:
        policy: a Policy, or a callable ``env -> Policy`` for policies built per env.
        scenario: the scenario ("random": held-out layout seeds).
        episodes: how many.
        n_robots, max_time, layout_field: the episodes' swarm, limit and random-layout field.
        on_episode: called with each episode's metrics (progress).

    Returns:
        One metrics dict per episode.
    """
    results = []
    for k in range(episodes):
        env = make_eval_env(scenario, k, n_robots, max_time, layout_field)
        p = policy(env) if callable(policy) and not hasattr(policy, "act") else policy
        metrics = run_episode(env, p, seed=EVAL_SEED_BASE + k).metrics
        results.append({**metrics, "eval_scenario": scenario})
        env.close()
        if on_episode is not None:
            on_episode(results[-1])
    return results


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


class ProgressCallback(BaseCallback):
    """A tqdm progress bar over agent-steps (SB3's own needs ``rich``)."""

    def __init__(self, total: int) -> None:
        super().__init__()
        self.total = total
        self.bar: Any = None

    def _on_training_start(self) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=self.total, desc="training", unit="step", unit_scale=True,
                        smoothing=0.05, file=sys.stderr)

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)
        return True

    def _on_training_end(self) -> None:
        self.bar.close()


class WallClockLimit(BaseCallback):
    """Stops training after ``minutes`` of wall time."""

    def __init__(self, minutes: float) -> None:
        super().__init__()
        self.deadline = time.monotonic() + 60.0 * minutes

    def _on_step(self) -> bool:
        return time.monotonic() < self.deadline


class SwarmEvalCallback(BaseCallback):
    """Every ``every`` agent-steps: evaluate the current model as a swarm policy, keep the best.

    Writes a line to ``eval.jsonl`` per evaluation and logs ``eval/<scenario>/...`` figures;
    the best (highest mean success rate, then shortest median search time) is
    ``best_model.zip``.
    """

    def __init__(self, config: TrainConfig, out: Path, start: float) -> None:
        super().__init__()
        self.config = config
        self.out = out
        self.start = start
        self.next_eval = config.eval_every
        self.best: tuple[float, float] | None = None

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next_eval:
            self.next_eval += self.config.eval_every
            self.run_evaluation()
        return True

    def run_evaluation(self, final: bool = False) -> dict[str, Any]:
        """Evaluate now (a progress bar over the episodes when the config shows progress)."""
        from tqdm import tqdm

        from .policies.sb3 import SB3Policy, ShieldedPolicy

        cfg = self.config
        record: dict[str, Any] = {"timesteps": self.num_timesteps,
                                  "wall_time": time.perf_counter() - self.start}
        rates, medians = [], []
        bar = tqdm(total=len(cfg.eval_scenarios) * cfg.eval_episodes, unit="episode",
                   desc="final evaluation" if final else "evaluation", leave=final,
                   disable=not cfg.progress, file=sys.stderr)
        for scenario in cfg.eval_scenarios:
            def policy(env: SwarmSearchEnv) -> Any:
                learned = SB3Policy(self.model, env)
                return ShieldedPolicy(learned, env) if cfg.shield else learned

            bar.set_postfix_str(scenario)
            results = evaluate(policy, scenario, cfg.eval_episodes, cfg.n_robots, cfg.max_time,
                               cfg.layout_field, on_episode=lambda _: bar.update(1))
            summary = summarise(results, cfg.max_time)
            record[scenario] = summary
            rates.append(summary["success_rate"])
            medians.append(summary["median_search_time"])
            for key, value in summary.items():
                self.logger.record(f"eval/{scenario}/{key}", value)
        bar.close()
        with open(self.out / "eval.jsonl", "a") as f:
            f.write(json.dumps(record) + "\n")
        score = (float(np.mean(rates)), -float(np.mean(medians)))
        if self.best is None or score > self.best:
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


def train(config: TrainConfig) -> dict[str, Any]:
    """Train, evaluate periodically, checkpoint and save; returns the run summary.

    Trains ``timesteps`` rounded up to whole rollouts (see :func:`rollout_timesteps`;
    said on stderr when that changes the figure).
    """
    import torch
    from stable_baselines3.common.logger import configure as configure_logger
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    torch.set_num_threads(max(1, config.threads))
    if config.tensorboard:
        try:
            import tensorboard  # noqa: F401
        except ImportError as exc:
            raise ValueError("--tensorboard needs the tensorboard package "
                             "(pip install tensorboard)") from exc
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(dataclasses.asdict(config), indent=2) + "\n")
    (out / "eval.jsonl").write_text("")
    venv: Any = VecMonitor(make_training_env(config))
    if config.normalize_reward:
        venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=config.gamma)
    model = make_model(config, venv)
    formats = ["csv", "tensorboard"] if config.tensorboard else ["csv"]
    model.set_logger(configure_logger(str(out), formats))
    start = time.perf_counter()
    slots = venv.num_envs
    timesteps, rollout = rollout_timesteps(config, slots)
    if timesteps != config.timesteps:
        print(f"swarmsearch train: training {timesteps} agent-steps: --timesteps "
              f"{config.timesteps} rounded up to whole rollouts of {rollout} (--n-steps "
              f"{config.n_steps} x {slots} slots: {config.arenas} arenas x "
              f"{slots // config.arenas} robots)", file=sys.stderr)
    callbacks: list[BaseCallback] = []
    evaluator = None
    if config.eval_every > 0:
        evaluator = SwarmEvalCallback(config, out, start)
        callbacks.append(evaluator)
    if config.checkpoint_every > 0:
        callbacks.append(CheckpointCallback(max(config.checkpoint_every // slots, 1),
                                            str(out / "checkpoints"), name_prefix=config.algo))
    if config.max_minutes is not None:
        callbacks.append(WallClockLimit(config.max_minutes))
    if config.progress:
        callbacks.append(ProgressCallback(timesteps))
    model.learn(timesteps, callback=CallbackList(callbacks))
    train_wall = time.perf_counter() - start
    model.save(out / "model.zip")
    summary: dict[str, Any] = {"timesteps": int(model.num_timesteps),
                               "train_wall_time": train_wall,
                               "agent_steps_per_second": model.num_timesteps / train_wall,
                               "threads": config.threads, "cpu_count": os.cpu_count(),
                               "model": str(out / "model.zip")}
    if evaluator is not None:
        final = evaluator.run_evaluation(final=True)
        summary["final_eval"] = {k: v for k, v in final.items() if isinstance(v, dict)}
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
                   help="named scenario, or 'random' for a new random layout every episode")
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
        shield=args.shield,
        reward_weights=RewardWeights(
            improvement=args.reward_improvement, found=args.reward_found,
            time=args.reward_time, collision=args.reward_collision, energy=args.reward_energy))


def main(argv: Sequence[str] | None = None) -> int:
    """``swarmsearch train ...``: parse, train, print where the model is."""
    import sys

    args = build_parser().parse_args(argv)
    try:
        config = config_from_args(args)
        summary = train(config)
    except (ValueError, FileNotFoundError) as exc:
        print(f"swarmsearch train: error: {exc}", file=sys.stderr)
        return 2
    print(f"trained {summary['timesteps']} agent-steps in {summary['train_wall_time']:.0f} s "
          f"({summary['agent_steps_per_second']:.0f}/s); model at {summary['model']}")
    for scenario, figures in summary.get("final_eval", {}).items():
        print(f"  {scenario}: success {figures['success_rate']:.0%}, median search time "
              f"{figures['median_search_time']:.1f} s")
    return 0
