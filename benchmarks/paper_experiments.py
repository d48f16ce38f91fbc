"""The paper's two experiments in simulation, over many seeds, next to the paper's figures.

Section 4.2 (``paper-interaction-4``: 4 robots, robot 4 loses its link at 100 s;
the paper: 189 s of pure search) and Section 4.3 (``paper-mixed-8``: 8 robots;
the paper: 165 s), all robots simulated, with mechanical PSO as the ``paper``
preset has it (exactly what the paper states; its speed cap calibrated, see
below) and with the package's default mechanical PSO at its 0.5 m/s cap. The
seed varies the policy's random force factors. Prints, per row: success with
its 95 % interval, the median search time of all runs (one that does not find
the target counting as the longest), the median and 90th-percentile search time
of the runs that found it, in how many runs
robot 4 failed while the search was still on, the shortest path any robot
travelled, contacts per run.

    python benchmarks/paper_experiments.py --seeds 30
    python benchmarks/paper_experiments.py --calibrate --seeds 20   # the preset's cap
    python benchmarks/paper_experiments.py --readings --seeds 30    # a failed robot's bests

The paper does not give its robots' speed. ``--calibrate`` runs Section 4.2 with
the preset at several speed caps and prints each median next to the paper's
189 s; the preset's ``max_speed`` was the cap whose median of all runs came
nearest (the README says why it is kept since the search became bimodal). Section
4.3 at that cap is then a prediction, to be read against the paper's 165 s.

``--readings`` runs Section 4.2 under each reading of what the evaluation centre does with
the failed robot 4's bests (``comms.failed_bests``: keep, forget after 10 s, drop at once),
with the preset and with the package's mechanical PSO at the preset's speed cap, and
prints in how many runs the target was found before and after robot 4 failed.
"""

from __future__ import annotations

import argparse
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from search_quality import run_one, wilson  # noqa: E402

PAPER = {"paper-interaction-4": 189.0, "paper-mixed-8": 165.0}
ROWS = (("mechanical-pso@paper", None), ("mechanical-pso", None))
CALIBRATION_CAPS = (0.03, 0.04, 0.045, 0.05, 0.055, 0.06)


def run(tasks: list[dict], workers: int) -> list[dict]:
    with ProcessPoolExecutor(workers) as pool:
        return list(pool.map(run_one, tasks, chunksize=1))


def line(name: str, policy: str, cap: float | None, rs: list[dict]) -> str:
    t = np.array([r["search_time"] for r in rs if r["success"]])
    wins = sum(bool(r["success"]) for r in rs)
    low, high = wilson(wins, len(rs))
    med = f"{np.median(t):.0f}" if t.size else "-"
    p90 = f"{np.percentile(t, 90):.0f}" if t.size else "-"
    # the median of all runs, one that did not find the target counting as the longest
    every = np.sort([r["search_time"] if r["success"] else np.inf for r in rs])
    middle = every[(len(every) - 1) // 2]
    med_all = f"{middle:.0f}" if np.isfinite(middle) else f"> {rs[0]['max_time']:.0f}"
    # robot 4 failed while the search was on: found after 100 s, or not found in time
    during = sum(1 for r in rs if "robot_4" in r["failed"]
                 and (not r["success"] or r["search_time"] > 100.0))
    fail = f"{during}/{len(rs)}" if name == "paper-interaction-4" else "n/a"
    if cap is not None:
        cap_text = f"{cap} m/s"
    else:
        from swarmsearch_env.policies import make_config

        name_, _, preset = policy.partition("@")
        config = make_config(name_, preset or None)
        cap_text = f"{config.max_speed} m/s ({'preset' if preset else 'default'})"
    return (f"| {name} | {PAPER[name]:.0f} s | {policy} | {cap_text} | {len(rs)} | "
            f"{100 * wins / len(rs):.0f}% ({100 * low:.0f}-{100 * high:.0f}) | {med_all} | "
            f"{med} | {p90} | "
            f"{fail} | {min(r['min_path'] for r in rs):.2f} | "
            f"{np.mean([r['collisions'] for r in rs]):.1f} |")


def readings(seeds: int, max_time: float) -> None:
    """Sec. 4.2 under each ``failed_bests`` reading, batched on one core per policy."""
    import dataclasses

    from swarmsearch_env.experiments import run_batched_episodes
    from swarmsearch_env.policies import make_config
    from swarmsearch_env.scenario import FAILED_BESTS, get_scenario

    cap = make_config("mechanical-pso", "paper").max_speed
    print("| policy | failed robot's bests | runs | success (95% CI) | found before robot 4 "
          "fails | found after | robot 4 failed during the search | median found (s) | "
          "90th pct found (s) |")
    print("|---|---|---|---|---|---|---|---|---|")
    base = get_scenario("paper-interaction-4")
    for policy, preset, params in (("mechanical-pso@paper", "paper", {}),
                                   (f"mechanical-pso, {cap} m/s", None, {"max_speed": cap})):
        for mode in FAILED_BESTS:
            s = dataclasses.replace(base, comms=dataclasses.replace(
                base.comms, failed_bests=mode, forget_after=10.0))
            rs = run_batched_episodes("mechanical-pso", list(range(seeds)), s, n_arenas=10,
                                      preset=preset, policy_params=params, max_time=max_time)
            fail_time = float(base.faults[0].time)
            wins = [r for r in rs if r["success"]]
            t = np.array([r["search_time"] for r in wins])
            before = sum(r["search_time"] <= fail_time for r in wins)
            during = sum(1 for r in rs if not r["success"] or r["search_time"] > fail_time)
            low, high = wilson(len(wins), len(rs))
            label = mode + (" (10 s)" if mode == "forget" else "")
            print(f"| {policy} | {label} | {len(rs)} | {100 * len(wins) / len(rs):.0f}% "
                  f"({100 * low:.0f}-{100 * high:.0f}) | {before} | {len(wins) - before} | "
                  f"{during}/{len(rs)} | {np.median(t):.0f} | {np.percentile(t, 90):.0f} |",
                  flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=30)
    parser.add_argument("--max-time", type=float, default=600.0,
                        help="s; the scenarios' own 300 s would cut the paper-preset runs")
    parser.add_argument("--calibrate", action="store_true",
                        help="run Sec. 4.2 with the preset at several speed caps")
    parser.add_argument("--caps", type=float, nargs="+", default=list(CALIBRATION_CAPS),
                        help="m/s, the speed caps of --calibrate")
    parser.add_argument("--readings", action="store_true",
                        help="run Sec. 4.2 under each reading of a failed robot's bests")
    parser.add_argument("--workers", type=int, default=os.cpu_count())
    args = parser.parse_args()
    if args.readings:
        readings(args.seeds, args.max_time)
        return
    head = ("| experiment | paper: pure search time | policy | speed cap | runs | "
            "success (95% CI) | median, all runs (s) | median, found (s) | 90th pct, found (s) | "
            "robot 4 failed during the search | "
            "shortest path (m) | contacts per run |")
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    if args.calibrate:
        name = "paper-interaction-4"
        tasks = [{"layout": name, "cap": cap, "policy": "mechanical-pso@paper", "n": None,
                  "seed": seed, "max_time": args.max_time}
                 for cap in args.caps for seed in range(args.seeds)]
        rows = run(tasks, args.workers)
        for cap in args.caps:
            print(line(name, "mechanical-pso@paper", cap, [r for r in rows if r["cap"] == cap]))
        return
    tasks = [{"layout": name, "cap": cap, "policy": policy, "n": None, "seed": seed,
              "max_time": args.max_time}
             for name in PAPER for policy, cap in ROWS for seed in range(args.seeds)]
    rows = run(tasks, args.workers)
    for name in PAPER:
        for policy, cap in ROWS:
            print(line(name, policy, cap, [r for r in rows if r["layout"] == name
                                           and r["policy"] == policy]))


if __name__ == "__main__":
    main()
