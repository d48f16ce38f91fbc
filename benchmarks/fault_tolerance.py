"""Fault tolerance: mechanical vs classic PSO when part of the swarm drops out.

The sweep of examples/sweeps/fault_tolerance.yaml: paper arena, 8 and 16
robots (random start poses per seed), dropout of 0, 25, 50 and 75 % of the
swarm at random times in ``--window`` (s), 50 seeds a cell. Prints the table,
writes the plot and tables, and checks the goal: mechanical PSO succeeds in at
least 90 % of runs when half the swarm drops out. Resumable (re-run to finish).

    python benchmarks/fault_tolerance.py                       # the full sweep
    python benchmarks/fault_tolerance.py --seeds 10            # a quicker look
    python benchmarks/fault_tolerance.py --arenas 8            # 8 episodes a core, side by side
    python benchmarks/fault_tolerance.py --throughput          # episodes/s, local vs Ray
    python benchmarks/fault_tolerance.py --policies mechanical-pso ppo-shielded:traps-mem
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from swarmsearch_env.sweeps import (
    load_sweep_spec,
    markdown_table,
    run_sweep,
    summarize,
    sweep_spec_from_dict,
    write_report,
)

SPEC = Path(__file__).resolve().parent.parent / "examples" / "sweeps" / "fault_tolerance.yaml"
GOAL = 0.90  # success rate of mechanical PSO with half the swarm dropped out


def build_spec(args: argparse.Namespace) -> Any:
    spec = load_sweep_spec(SPEC)
    data: dict[str, Any] = {
        "name": spec.name,
        "grid": {"scenario": list(spec.scenarios), "n_robots": args.n_robots,
                 "policy": list(args.policies or spec.policies), "fault_kind": "dropout",
                 "fault_fraction": args.fractions},
        "seeds": args.seeds,
        "max_time": args.max_time,
        "layout": spec.layout,
        "fault_window": args.window,
        "policy_params": {k: dict(v) for k, v in spec.policy_params.items()
                          if k in (args.policies or spec.policies)},
    }
    return sweep_spec_from_dict(data, f"{SPEC} (with the script's arguments)")


def check_goal(table: list[dict[str, Any]]) -> bool:
    ok = True
    for line in table:
        if line["policy"] == "mechanical-pso" and line["fault_fraction"] == 0.5:
            rate = line["success_rate"]
            passed = rate is not None and rate >= GOAL
            ok &= passed
            print(f"goal, {line['n_robots']} robots, half dropped: success "
                  f"{100 * rate:.0f} % of {line['episodes']} "
                  f"(95 % interval {100 * line['success_lo95']:.0f}-"
                  f"{100 * line['success_hi95']:.0f} %) -> {'met' if passed else 'NOT met'}")
    return ok


def throughput(workers: int, seeds: int) -> None:
    """Episodes per second of one small sweep, local processes then Ray, same rows."""
    data = {
        "name": "throughput",
        "grid": {"scenario": "paper-arena", "n_robots": [8], "policy": ["mechanical-pso"],
                 "fault_kind": "dropout", "fault_fraction": [0.0, 0.5]},
        "seeds": seeds, "max_time": 60.0, "layout": "per_seed", "fault_window": [0.0, 20.0],
    }
    spec = sweep_spec_from_dict(data)
    with tempfile.TemporaryDirectory() as tmp:
        results = {}
        for backend in ("local", "ray"):
            start = time.perf_counter()
            summary = run_sweep(spec, Path(tmp) / f"{backend}.jsonl", backend=backend,
                                workers=workers, progress=False)
            total = time.perf_counter() - start
            if summary.errors:
                first = next(r for r in summary.rows if r["status"] != "ok")
                raise RuntimeError(f"{backend}: {summary.errors} episodes failed: "
                                   f"{first['error']}\n{first.get('traceback', '')}")
            sim = sum(r["time"] for r in summary.rows)
            cpu = sum(r["wall_time"] for r in summary.rows)
            results[backend] = {r["key"]: {k: v for k, v in r.items() if k != "wall_time"}
                                for r in summary.rows}
            print(f"{backend:5s}: {summary.ran} episodes in {total:.1f} s with {workers} "
                  f"workers = {summary.ran / total:.2f} episodes/s (start-up included); "
                  f"{summary.ran / cpu:.2f} episodes/s per busy worker; "
                  f"{sim / cpu:.0f}x real time per worker")
        same = results["local"] == results["ray"]
        print(f"same rows from both backends (but wall_time): {same}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=50, help="seeds per cell (>= 50 for claims)")
    parser.add_argument("--max-time", type=float, default=300.0, help="s per episode")
    parser.add_argument("--window", type=float, nargs=2, default=[0.0, 20.0],
                        metavar=("T0", "T1"), help="random dropout times, s")
    parser.add_argument("--n-robots", type=int, nargs="+", default=[8, 16])
    parser.add_argument("--fractions", type=float, nargs="+", default=[0.0, 0.25, 0.5, 0.75])
    parser.add_argument("--policies", nargs="+", default=None,
                        help="instead of the spec's: names, or learned models "
                             "(ppo:PATH, ppo-shielded:PATH)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--backend", choices=["local", "ray"], default="local")
    parser.add_argument("--arenas", type=int, default=1,
                        help="episodes of a cell side by side in one core per job (the rows "
                             "are those of one env each)")
    parser.add_argument("--out", default="runs/fault_tolerance.jsonl")
    parser.add_argument("--report", default="runs/fault_tolerance")
    parser.add_argument("--throughput", action="store_true",
                        help="only measure episodes/s, local vs Ray")
    parser.add_argument("--throughput-seeds", type=int, default=20)
    args = parser.parse_args(argv)
    if args.throughput:
        throughput(args.workers, args.throughput_seeds)
        return 0
    if args.arenas < 1:
        parser.error(f"--arenas must be at least 1, got {args.arenas}")
    spec = build_spec(args)
    summary = run_sweep(spec, args.out, backend=args.backend, workers=args.workers,
                        arenas=args.arenas)
    print(f"{summary.total} episodes ({summary.done_before} already done, {summary.ran} run in "
          f"{summary.wall_time:.0f} s, {summary.episodes_per_second:.2f} episodes/s), "
          f"{summary.errors} errors; window {args.window} s, max_time {args.max_time} s")
    table = summarize(summary.rows)
    print(markdown_table(table))
    paths = write_report(summary.rows, args.report, title=f"{spec.name}: dropout at random "
                         f"times in {args.window[0]:g}-{args.window[1]:g} s")
    print("report: " + ", ".join(str(p) for p in paths.values()))
    return 0 if check_goal(table) and not summary.errors else 1


if __name__ == "__main__":
    sys.exit(main())
