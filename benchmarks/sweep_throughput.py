"""Episodes per second of a fault sweep: one env per episode against episodes side by side.

    PYTHONPATH=. python benchmarks/sweep_throughput.py [--seeds 32] [--arenas 8] [--workers 1 2]
        [--baseline DIR]

The sweep of the issue's goal: mechanical PSO, 8 robots on paper-arena, half the swarm
dropping out at random times in the first 5 s (``layout: per_seed``), ``--max-time`` s. It
runs with ``arenas=1`` (each episode on its own PettingZoo env, the sweeps of before the one
core) and with ``--arenas`` (a job's episodes side by side in one core, the policy on
arrays), for each ``--workers``, in this process one after the other, and prints episodes/s,
the ratio, and how far the rows of the two runs are apart (success and search time must be
equal; the floats too, but for the last bits of a velocity or energy where a robot's
several contacts are solved in another order).

``--baseline DIR`` (a checkout of older code, e.g. ``git worktree add /tmp/base <commit>``)
also runs the same sweep, one env per episode, with that code, in a subprocess with DIR on
its ``PYTHONPATH``, for each ``--workers``: the goal's anchor is our own past, so it runs
beside this code in the same run, and the ratio of this code's side-by-side sweep to it is
printed.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from swarmsearch_env.sweeps import run_sweep, sweep_spec_from_dict


def raw_spec(seeds: int, max_time: float) -> dict:
    """The sweep's spec as a YAML file would give it."""
    return {
        "name": "sweep-throughput",
        "grid": {"scenario": "paper-arena", "n_robots": [8], "policy": ["mechanical-pso"],
                 "fault_kind": ["dropout"], "fault_fraction": [0.5]},
        "seeds": seeds, "max_time": max_time, "layout": "per_seed", "fault_window": [0.0, 5.0],
    }


def spec(seeds: int, max_time: float):
    return sweep_spec_from_dict(raw_spec(seeds, max_time))


def run(seeds: int, max_time: float, arenas: int, workers: int) -> tuple[float, dict]:
    """(episodes/s, rows by seed) of one run into a fresh results file."""
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        summary = run_sweep(spec(seeds, max_time), Path(tmp) / "rows.jsonl", workers=workers,
                            progress=False, arenas=arenas)
        wall = time.perf_counter() - start
    if summary.errors:
        raise RuntimeError(f"{summary.errors} episodes failed")
    return summary.ran / wall, {r["seed"]: r for r in summary.rows}


_BASELINE_RUN = """
import json, sys, tempfile, time
from pathlib import Path
import swarmsearch_env
from swarmsearch_env.sweeps import run_sweep, sweep_spec_from_dict
spec, workers, tree = json.loads(sys.argv[1]), int(sys.argv[2]), Path(sys.argv[3])
if not Path(swarmsearch_env.__file__).resolve().is_relative_to(tree):
    sys.exit(f"imported {swarmsearch_env.__file__}, not the code at {tree}")
with tempfile.TemporaryDirectory() as tmp:
    start = time.perf_counter()
    summary = run_sweep(sweep_spec_from_dict(spec), Path(tmp) / "rows.jsonl", workers=workers,
                        progress=False)
    wall = time.perf_counter() - start
print(json.dumps({"ran": summary.ran, "errors": summary.errors, "wall": wall}))
"""


def run_baseline(tree: Path, seeds: int, max_time: float, workers: int) -> float:
    """Episodes/s of the same sweep, one env per episode, with the code checked out at
    ``tree`` (a subprocess with it first on ``PYTHONPATH``)."""
    tree = tree.resolve()
    env = {**os.environ, "PYTHONPATH": str(tree)}
    done = subprocess.run([sys.executable, "-c", _BASELINE_RUN,
                           json.dumps(raw_spec(seeds, max_time)), str(workers), str(tree)],
                          cwd=tree, env=env, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"the baseline at {tree} failed:\n{done.stderr[-2000:]}")
    result = json.loads(done.stdout.strip().splitlines()[-1])
    if result["errors"]:
        raise RuntimeError(f"the baseline at {tree}: {result['errors']} episodes failed")
    return result["ran"] / result["wall"]


def largest_difference(a: dict, b: dict) -> tuple[int, float]:
    """(episodes whose success or search time differ, largest difference of a float)."""
    outcome, largest = 0, 0.0
    for seed, row in a.items():
        other = b[seed]
        outcome += (row["success"], row["search_time"]) != (other["success"],
                                                            other["search_time"])
        for key, value in row.items():
            if key != "wall_time" and isinstance(value, float):
                largest = max(largest, abs(value - other[key]))
    return outcome, largest


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=32, help="episodes (default: %(default)s)")
    parser.add_argument("--max-time", type=float, default=60.0, help="s (default: %(default)s)")
    parser.add_argument("--arenas", type=int, default=8, help="default: %(default)s")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2],
                        help="default: %(default)s")
    parser.add_argument("--baseline", type=Path, default=None, metavar="DIR",
                        help="a checkout of older code to run the same sweep with, one env "
                             "per episode, beside this code")
    args = parser.parse_args()
    if args.baseline is not None and not (args.baseline / "swarmsearch_env").is_dir():
        parser.error(f"--baseline {args.baseline}: no swarmsearch_env package there")
    results = []
    for workers in args.workers:
        one, rows_one = run(args.seeds, args.max_time, 1, workers)
        many, rows_many = run(args.seeds, args.max_time, args.arenas, workers)
        outcome, largest = largest_difference(rows_one, rows_many)
        result = {"workers": workers, "arenas": args.arenas,
                  "episodes_per_s_one_env_each": round(one, 2),
                  "episodes_per_s_side_by_side": round(many, 2),
                  "ratio": round(many / one, 2), "outcomes_differing": outcome,
                  "largest_float_difference": largest}
        print(f"workers {workers}: one env per episode {one:.2f} episodes/s, "
              f"{args.arenas} side by side {many:.2f} episodes/s, ratio {many / one:.2f}; "
              f"outcomes differing {outcome} of {args.seeds}, largest float difference "
              f"{largest:.1e}")
        if args.baseline is not None:
            base = run_baseline(args.baseline, args.seeds, args.max_time, workers)
            result.update(baseline=str(args.baseline), episodes_per_s_baseline=round(base, 2),
                          ratio_to_baseline=round(many / base, 2))
            print(f"workers {workers}: baseline {args.baseline} one env per episode "
                  f"{base:.2f} episodes/s; {args.arenas} side by side with this code "
                  f"{many / base:.2f}x that")
        results.append(result)
    print(json.dumps(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
