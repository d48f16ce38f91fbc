"""Benchmark: PPO against mechanical PSO, classic PSO and the random walk, on held-out seeds.

    PYTHONPATH=. python baselines/evaluate.py --model runs/ppo/model.zip --episodes 20

For every policy, ``--episodes`` searches on the paper arena (8 robots; seeds
from :data:`~swarmsearch_env.training.EVAL_SEED_BASE`) and as many on random
layouts that training never draws (layout seeds from the same base): success
rate, median search time (a failed search counts as the 300 s time limit), mean
energy drawn (J, all robots) and mean collisions. PPO acts deterministically
(the mean action); ``--sampled`` adds a row for PPO sampling its actions, and
``--capped 0.5`` one for PPO with its speed capped as the hand-written
policies' (which drive at most 0.5 m/s; PPO may use the robot's 1 m/s), and
``--shielded`` one for PPO under mechanical PSO's avoidance layer (0.5 m/s).

Writes ``--out``/episodes.jsonl (one line per episode), summary.json and
table.md (the README table, with the training budget from the model's
summary.json when there is one).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from swarmsearch_env.policies import make_policy
from swarmsearch_env.policies.sb3 import load_sb3_policy
from swarmsearch_env.training import evaluate, summarise

HAND_WRITTEN = ("mechanical-pso", "classic-pso", "random-walk")
SCENARIOS = ("paper-arena", "random")


def _plain(value: Any) -> Any:
    """JSON for numpy scalars and arrays."""
    return value.tolist() if hasattr(value, "tolist") else str(value)


def policy_factory(name: str, model: Path, max_speed: float) -> Any:
    """A callable ``env -> Policy`` for a policy row of the table."""
    if name == "ppo":
        return lambda env: load_sb3_policy(model, env)
    if name == "ppo-sampled":
        return lambda env: load_sb3_policy(model, env, deterministic=False)
    if name == "ppo-shielded":
        return lambda env: load_sb3_policy(model, env, shielded=True)
    if name == "ppo-capped":
        return lambda env: load_sb3_policy(model, env, max_speed=max_speed)
    return lambda env: make_policy(name, env)


def budget_line(model: Path) -> str:
    """The training budget of the model, from its run's summary.json and config.json.

    The wall time includes the run's periodic evaluations; the core count is the training
    machine's (recorded by ``swarmsearch train``), or, for a run that did not record it,
    said to be unknown, with this machine's beside it.
    """
    summary_path, config_path = model.parent / "summary.json", model.parent / "config.json"
    if not summary_path.exists():
        return f"PPO model {model} (no summary.json beside it: training budget unknown)"
    summary = json.loads(summary_path.read_text())
    config = json.loads(config_path.read_text()) if config_path.exists() else {}
    cores = summary.get("cpu_count")
    machine = (f"{cores}-core machine" if cores else
               f"core count of the training machine not recorded; this one has "
               f"{os.cpu_count() or '?'}")
    fields = config.get("layout_field")
    return (f"PPO training budget: {summary['timesteps']:,} agent-steps in "
            f"{summary['train_wall_time'] / 60:.1f} min wall time, periodic evaluations "
            f"included ({summary['agent_steps_per_second']:.0f} agent-steps/s, "
            f"{summary.get('threads', 1)} torch thread(s), {machine}); scenario "
            f"{config.get('scenario', '?')!r}"
            + (f" with {fields} fields" if fields and fields != "distance" else "")
            + f", {config.get('arenas', '?')} arenas x {config.get('n_robots', '?')} robots.")


def table(rows: list[dict[str, Any]]) -> str:
    lines = ["| policy | scenario | episodes | success | median search time (s) "
             "| energy (J) | collisions |",
             "|---|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['policy']} | {r['scenario']} | {r['episodes']} "
                     f"| {r['success_rate']:.0%} | {r['median_search_time']:.1f} "
                     f"| {r['mean_energy']:.0f} | {r['mean_collisions']:.1f} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="runs/ppo/model.zip", help="SB3 model file")
    parser.add_argument("--episodes", type=int, default=20, help="per policy and scenario")
    parser.add_argument("--policies", nargs="+", default=["ppo", *HAND_WRITTEN])
    parser.add_argument("--sampled", action="store_true", help="also PPO sampling its actions")
    parser.add_argument("--shielded", action="store_true",
                        help="also PPO under mechanical PSO's avoidance layer (0.5 m/s)")
    parser.add_argument("--capped", type=float, default=None, metavar="M_S",
                        help="also PPO with its linear speed capped at M_S (e.g. 0.5, the "
                        "hand-written policies' cap)")
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    parser.add_argument("--max-time", type=float, default=300.0)
    parser.add_argument("--out", default="runs/eval")
    args = parser.parse_args(argv)

    model = Path(args.model)
    policies = list(args.policies) + (["ppo-sampled"] if args.sampled else []) + (
        ["ppo-capped"] if args.capped is not None else []) + (
        ["ppo-shielded"] if args.shielded else [])
    if any(p.startswith("ppo") for p in policies) and not model.exists():
        print(f"evaluate: no model at {model}; train one with baselines/train_ppo.py",
              file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows, episodes = [], []
    for name in policies:
        for scenario in args.scenarios:
            start = time.perf_counter()
            results = evaluate(policy_factory(name, model, args.capped), scenario, args.episodes,
                               max_time=args.max_time)
            for r in results:
                r["policy"] = name
            episodes.extend(results)
            row = {"policy": name, "scenario": scenario,
                   **summarise(results, args.max_time),
                   "eval_wall_time": time.perf_counter() - start}
            rows.append(row)
            print(f"{name:16s} {scenario:12s} success {row['success_rate']:.0%}  median "
                  f"{row['median_search_time']:6.1f} s  energy {row['mean_energy']:7.0f} J  "
                  f"collisions {row['mean_collisions']:5.1f}", flush=True)
    with open(out / "episodes.jsonl", "w") as f:
        for r in episodes:
            f.write(json.dumps(r, default=_plain) + "\n")
    (out / "summary.json").write_text(json.dumps(rows, indent=2) + "\n")
    text = table(rows)
    notes = [f"Each row: {args.episodes} held-out episode(s) of 8 robots; a failed search "
             f"counts as the {args.max_time:g} s limit in the median; energy (all robots) and "
             "collisions are means over the episodes."]
    if any(p.startswith("ppo") for p in policies):
        notes.append(budget_line(model))
    for scenario in args.scenarios:
        by = {r["policy"]: r for r in rows if r["scenario"] == scenario}
        if "ppo" in by and "mechanical-pso" in by and by["mechanical-pso"]["success_rate"] > 0:
            ratio = by["ppo"]["success_rate"] / by["mechanical-pso"]["success_rate"]
            notes.append(f"{scenario}: PPO reaches {ratio:.0%} of mechanical PSO's success "
                         "rate (goal: at least 80 %).")
    report = text + "\n\n" + "\n".join(f"- {n}" for n in notes) + "\n"
    (out / "table.md").write_text(report)
    print("\n" + report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
