"""Episodes side by side in one core against one env each: which metrics differ, and by how much.

    PYTHONPATH=. python benchmarks/arena_equivalence.py [--seeds 12] [--arenas 5]
        [--max-time 40] [--policy mechanical-pso] [SCENARIO ...]

For each scenario (default: the hard suite and the two paper scenarios) the seeds run
``--arenas`` at a time on one core (``run_batched_episodes``, an arena that ends taking the
next seed) and one by one on the PettingZoo env (``run_episode``); every metric of every
episode is compared. The arenas lie in one binade of the shared Space (``world.py``), so
poses and outcomes are bit for bit the same; where a robot has several contacts, pymunk may
solve them in another order and velocities and energy differ in the last bits. Prints the
episodes and fields that differ and the largest difference.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import swarmsearch_env
from swarmsearch_env.experiments import run_batched_episodes, run_episode
from swarmsearch_env.policies import make_policy
from swarmsearch_env.scenario import get_suite


def differences(a: Any, b: Any) -> list[float]:
    """The absolute differences of the numbers of two metric values (nested dicts, lists);
    inf for values that differ otherwise (types, keys, strings, booleans)."""
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            return [float("inf")]
        return [d for k in a for d in differences(a[k], b[k])]
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        if len(a) != len(b):
            return [float("inf")]
        return [d for x, y in zip(a, b, strict=True) for d in differences(x, y)]
    if isinstance(a, float) and isinstance(b, float):
        return [] if a == b or (a != a and b != b) else [abs(a - b)]
    return [] if json.dumps(a, default=str) == json.dumps(b, default=str) else [float("inf")]


def compare(scenario: str, policy: str, seeds: list[int], arenas: int,
            max_time: float) -> dict[str, Any]:
    """Episodes and fields that differ between the two ways of running ``seeds``."""
    rows = run_batched_episodes(policy, seeds, scenario, n_arenas=arenas, max_time=max_time)
    env = swarmsearch_env.parallel_env(scenario, max_time=max_time)
    driver = make_policy(policy, env)
    episodes, fields, largest = 0, {}, 0.0
    for seed, row in zip(seeds, rows, strict=True):
        single = run_episode(env, driver, seed).metrics
        differing = {}
        for key, value in single.items():
            if key == "wall_time":
                continue
            found = differences(value, row[key])
            if found:
                differing[key] = max(found)
        episodes += bool(differing)
        for key, size in differing.items():
            fields[key] = fields.get(key, 0) + 1
            largest = max(largest, size)
    return {"scenario": scenario, "episodes": len(seeds), "episodes_differing": episodes,
            "fields_differing": fields, "largest_difference": largest}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenarios", nargs="*",
                        default=[*get_suite("hard"), "paper-arena", "paper-mixed-8"])
    parser.add_argument("--seeds", type=int, default=12)
    parser.add_argument("--arenas", type=int, default=5)
    parser.add_argument("--max-time", type=float, default=40.0)
    parser.add_argument("--policy", default="mechanical-pso")
    args = parser.parse_args()
    if args.seeds < 1 or args.arenas < 1:
        parser.error("--seeds and --arenas must be at least 1")
    results = []
    for scenario in args.scenarios:
        result = compare(scenario, args.policy, list(range(args.seeds)), args.arenas,
                         args.max_time)
        results.append(result)
        print(f"{scenario}: {result['episodes_differing']} of {result['episodes']} episodes "
              f"differ, fields {result['fields_differing'] or '-'}, largest difference "
              f"{result['largest_difference']:.1e}")
    total = sum(r["episodes"] for r in results)
    differing = sum(r["episodes_differing"] for r in results)
    print(f"all: {differing} of {total} episodes differ")
    print(json.dumps(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
