"""How far each robot travels: the shortest, median and longest path of every robot.

A swarm that succeeds can hide a robot that never moved; this prints, per robot
of a scenario, its path length over ``--seeds`` episodes of a policy (and how
many times it stayed under 0.1 m), with the episode's search time beside it.

    python benchmarks/robot_travel.py --scenarios paper-arena paper-mixed-8 --seeds 30

``--layouts 8 16`` measures instead how soon robots leave random start poses (the sweeps'
``layout: per_seed``: ``Scenario.with_robots(n, seed)``, each disc clear of the obstacles,
possibly by a centimetre) with the target made unreachable, so that every search runs for
``--max-time``: per robot, the time until it is first 0.1 m from its start, and how many
robots took over 10 s or never left.
"""

from __future__ import annotations

import argparse
import os
from concurrent.futures import ProcessPoolExecutor

import numpy as np

FROZEN = 0.1  # m


def run_one(task: dict) -> dict:
    """One episode: each robot's path length (top level, for worker processes)."""
    from swarmsearch_env import parallel_env
    from swarmsearch_env.experiments import run_episode
    from swarmsearch_env.policies import make_policy

    env = parallel_env(task["scenario"], max_time=task["max_time"])
    name, _, preset = task["policy"].partition("@")
    policy = make_policy(name, env, preset=preset or None)
    m = run_episode(env, policy, task["seed"]).metrics
    return {**task, "path": m["path_length"], "search_time": m["search_time"],
            "collisions": m["collisions_total"]}


def leave_time(task: dict) -> list[float]:
    """Seconds until each robot is first FROZEN m from its start (inf: never), in one
    episode of random start poses with an unreachable target (top level, for workers)."""
    import dataclasses

    from swarmsearch_env import parallel_env
    from swarmsearch_env.policies import make_policy
    from swarmsearch_env.scenario import get_scenario

    scenario = get_scenario(task["scenario"]).with_robots(task["n_robots"], task["seed"])
    scenario = dataclasses.replace(scenario, target_radius=1e-6)  # never found
    env = parallel_env(scenario, max_time=task["max_time"])
    name, _, preset = task["policy"].partition("@")
    policy = make_policy(name, env, preset=preset or None)
    obs, _ = env.reset(seed=task["seed"])
    policy.reset(seed=task["seed"])
    start = env.core.world.poses[:, :2].copy()
    left = np.full(len(start), np.inf)
    while env.agents:
        obs, *_ = env.step(policy.act(obs))
        away = np.linalg.norm(env.core.world.poses[:, :2] - start, axis=1) >= FROZEN
        left = np.where(away & np.isinf(left), env.core.steps[0] * env.core.control_dt, left)
    return left.tolist()


def layouts(args: argparse.Namespace) -> None:
    """The ``--layouts`` measurement (module docstring)."""
    for scenario in args.scenarios:
        for n in args.layouts:
            tasks = [{"scenario": scenario, "policy": args.policy, "seed": seed, "n_robots": n,
                      "max_time": args.max_time} for seed in range(args.seeds)]
            with ProcessPoolExecutor(args.workers) as pool:
                t = np.concatenate([np.array(x) for x in pool.map(leave_time, tasks)])
            print(f"{scenario}, {n} robots at random starts, {args.policy}, {args.seeds} "
                  f"episodes of {args.max_time:g} s: {t.size} robots; time to get "
                  f"{FROZEN} m from the start: median {np.median(t):.1f} s, over 10 s "
                  f"{int((t > 10).sum())}, never {int(np.isinf(t).sum())}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="+", default=["paper-arena", "paper-mixed-8"])
    parser.add_argument("--policy", default="mechanical-pso")
    parser.add_argument("--seeds", type=int, default=30)
    parser.add_argument("--max-time", type=float, default=300.0)
    parser.add_argument("--workers", type=int, default=os.cpu_count())
    parser.add_argument("--layouts", type=int, nargs="+", default=None, metavar="N",
                        help="random start poses of N robots, target unreachable (docstring)")
    args = parser.parse_args()
    if args.layouts is not None:
        layouts(args)
        return
    tasks = [{"scenario": s, "policy": args.policy, "seed": seed, "max_time": args.max_time}
             for s in args.scenarios for seed in range(args.seeds)]
    with ProcessPoolExecutor(args.workers) as pool:
        rows = list(pool.map(run_one, tasks, chunksize=2))
    for scenario in args.scenarios:
        rs = [r for r in rows if r["scenario"] == scenario]
        times = [r["search_time"] for r in rs if r["search_time"] is not None]
        print(f"\n{scenario}, {args.policy}, {len(rs)} episodes: median search time "
              f"{np.median(times):.1f} s, {np.mean([r['collisions'] for r in rs]):.2f} "
              "contacts per episode")
        print("| robot | shortest path (m) | median (m) | longest (m) | episodes under 0.1 m |")
        print("|---|---|---|---|---|")
        for robot in rs[0]["path"]:
            p = np.array([r["path"][robot] for r in rs])
            print(f"| {robot} | {p.min():.2f} | {np.median(p):.2f} | {p.max():.2f} | "
                  f"{int((p < FROZEN).sum())} |")


if __name__ == "__main__":
    main()
