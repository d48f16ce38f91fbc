"""Episodes per second of a hand-written policy: the single env against the batched env.

    PYTHONPATH=. python benchmarks/policy_throughput.py [--episodes 64] [--max-time 60]
        [--arenas 8 16 32] [--policy mechanical-pso] [--scenario paper-arena] [--json]

The same seeded episodes (seeds 0 .. episodes - 1) in one process: one after the other
on a SwarmSearchEnv with ``make_policy`` (``run_episode``, the way sweeps run them), then
``--arenas`` at a time on the batched env with the policy acting on arrays
(``run_batched_episodes``: an arena that ends restarts with the next seed). Besides
episodes per second it prints each run's success rate and median search time (a failed
search counts as ``max_time``) and how many episodes match the single env's exactly
(success and search time): an episode depends on its seed alone, in whichever arena it
runs (the world's arenas lie in one binade of the shared Space).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Sequence
from typing import Any


def summary(rows: Sequence[dict[str, Any]], max_time: float, wall: float) -> dict[str, Any]:
    """Episodes per second, success rate and median search time (failures at max_time)."""
    times = [r["search_time"] if r["success"] else max_time for r in rows]
    return {"episodes": len(rows), "wall_time": wall, "episodes_per_s": len(rows) / wall,
            "success_rate": sum(bool(r["success"]) for r in rows) / len(rows),
            "median_search_time": statistics.median(times)}


def run_single(policy: str, scenario: str, seeds: Sequence[int],
               max_time: float) -> tuple[list[dict[str, Any]], float]:
    """The episodes one after the other on one SwarmSearchEnv; (rows, wall time)."""
    from swarmsearch_env import SwarmSearchEnv
    from swarmsearch_env.experiments import run_episode
    from swarmsearch_env.policies import make_policy

    start = time.perf_counter()
    env = SwarmSearchEnv(scenario, max_time=max_time)
    driver = make_policy(policy, env)
    rows = [run_episode(env, driver, seed).metrics for seed in seeds]
    return rows, time.perf_counter() - start


def run_batched(policy: str, scenario: str, seeds: Sequence[int], max_time: float,
                arenas: int) -> tuple[list[dict[str, Any]], float]:
    """The episodes ``arenas`` at a time on the batched env; (rows, wall time)."""
    from swarmsearch_env.experiments import run_batched_episodes

    start = time.perf_counter()
    rows = run_batched_episodes(policy, seeds, scenario, n_arenas=arenas, max_time=max_time)
    return rows, time.perf_counter() - start


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=64)
    parser.add_argument("--max-time", type=float, default=60.0)
    parser.add_argument("--arenas", type=int, nargs="+", default=[8, 16, 32])
    parser.add_argument("--policy", default="mechanical-pso")
    parser.add_argument("--scenario", default="paper-arena")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON too")
    args = parser.parse_args(argv)
    seeds = list(range(args.episodes))
    run_batched(args.policy, args.scenario, seeds[:2], 2.0, 2)  # warm-up: compiled kernels

    single, wall = run_single(args.policy, args.scenario, seeds, args.max_time)
    results = {"single env": summary(single, args.max_time, wall)}
    reference = {r["seed"]: (r["success"], r["search_time"]) for r in single}
    for arenas in args.arenas:
        rows, wall = run_batched(args.policy, args.scenario, seeds, args.max_time, arenas)
        figures = summary(rows, args.max_time, wall)
        figures["same_as_single"] = sum(reference[r["seed"]] == (r["success"], r["search_time"])
                                        for r in rows)
        results[f"batched A={arenas}"] = figures

    base = results["single env"]["episodes_per_s"]
    print(f"{args.policy} on {args.scenario}: {args.episodes} episodes of at most "
          f"{args.max_time:g} s, one process")
    print(f"{'run':<16} {'episodes/s':>10} {'speed-up':>8} {'success':>8} {'median s':>9} "
          f"{'same as single':>15}")
    for name, f in results.items():
        same = "" if "same_as_single" not in f else f"{f['same_as_single']}/{f['episodes']}"
        print(f"{name:<16} {f['episodes_per_s']:>10.2f} {f['episodes_per_s'] / base:>7.1f}x "
              f"{f['success_rate']:>8.2f} {f['median_search_time']:>9.1f} {same:>15}")
    if args.json:
        print(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
