"""Sec. 4.2 with the paper preset: where robot 4 stopped, and whether it shut the channel.

    python benchmarks/sec42_channel.py --reading drop --seeds 30

For each seed: success, search time, robot 4's final position, and the widest gap it leaves
beside it in the 0.6 m channel between the boxes O1 (x <= -0.8 m) and O2 (x >= -0.2 m);
a robot needs 0.37 m. Prints one JSON row per seed, then a summary line.
"""

from __future__ import annotations

import argparse
import dataclasses
import json

from swarmsearch_env.env import parallel_env
from swarmsearch_env.experiments import run_episode
from swarmsearch_env.policies import make_policy
from swarmsearch_env.scenario import FAILED_BESTS, get_scenario

RADIUS = 0.185  # m, the robots' radius in the scenario
CHANNEL = (-0.8, -0.2)  # m, x of O1's east face and O2's west face
MOUTH_Y = (-0.9, 0.4)  # m, the channel (y -0.5 to 0) and a robot's reach beyond its ends


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reading", choices=FAILED_BESTS, default="drop")
    parser.add_argument("--seeds", type=int, default=30)
    parser.add_argument("--max-time", type=float, default=600.0)
    args = parser.parse_args()
    base = get_scenario("paper-interaction-4")
    scenario = dataclasses.replace(base, comms=dataclasses.replace(
        base.comms, failed_bests=args.reading))
    shut = failed_after = 0
    for seed in range(args.seeds):
        env = parallel_env(scenario, max_time=args.max_time)
        m = run_episode(env, make_policy("mechanical-pso", env, preset="paper"), seed).metrics
        x4, y4 = (float(v) for v in env.unwrapped.core.world.poses[3, :2])
        in_channel = (CHANNEL[0] - RADIUS < x4 < CHANNEL[1] + RADIUS
                      and MOUTH_Y[0] < y4 < MOUTH_Y[1])
        gap = max(x4 - RADIUS - CHANNEL[0], CHANNEL[1] - (x4 + RADIUS))
        during = not m["success"] or m["search_time"] > 100.0
        shut += during and in_channel and gap < 2 * RADIUS
        failed_after += during and not m["success"]
        print(json.dumps({"seed": seed, "success": m["success"],
                          "search_time": m["search_time"], "robot_4": [round(x4, 3),
                                                                       round(y4, 3)],
                          "in_channel": in_channel, "gap": round(gap, 3),
                          "failed_during_search": during}), flush=True)
    print(f"{args.reading}: robot 4 shut the channel in {shut} of the runs where it failed "
          f"during the search; {failed_after} of those did not find the target")


if __name__ == "__main__":
    main()
