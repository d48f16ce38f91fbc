"""Search quality: which policy finds the target, how soon, at what cost, on which layouts.

Two modes.

``--suite hard`` (or ``paper``) runs every scenario of a named suite as it is (its
own robots, obstacles and field; ``swarmsearch scenarios --suite hard`` lists
them) with each policy of ``--policies``, ``--seeds`` episodes per cell, at most
``--max-time`` s each, and prints per cell the success rate with its 95 % Wilson
interval, the median and 90th-percentile search time of the successful
episodes, energy, contacts and in how many episodes a robot stayed frozen (path
under 0.1 m in an episode of at least 10 s).

    python benchmarks/search_quality.py --suite hard --seeds 30 --max-time 120
    python benchmarks/search_quality.py --suite hard --seeds 30 \\
        --policies mechanical-pso mechanical-pso@paper random-walk ppo:mixed-fields

Without ``--suite`` it runs the swarm-size study: ``paper-arena`` with N robots at
seeded random free poses and fresh random layouts, at the default cap and the
Robotino driver's 0.2 m/s (``--sizes``, ``--layouts``, ``--caps``).

Policy names: any of ``swarmsearch_env.policies.POLICIES``; ``NAME@PRESET`` for a
preset (``mechanical-pso@paper``; with ``--suite`` every policy runs at ``--cap``:
the preset's calibrated 0.04 m/s would make the suite a test of patience);
``ppo:PATH`` for a trained model, a file or a model shipped with the package
(``ppo:mixed-fields``); ``ppo-shielded:PATH`` for the same under mechanical PSO's
avoidance layer. Learned policies sample their actions, seeded per episode (on the
mode they would repeat one episode for every seed of a scenario with fixed starts).
Writes ``episodes.jsonl``, ``table.md`` and ``suite.png`` (or ``search_time.png``)
to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

POLICIES = ("mechanical-pso", "classic-pso", "random-walk")
SUITE_POLICIES = ("mechanical-pso", "mechanical-pso@paper", "classic-pso", "random-walk",
                  "levy-walk")
GENERATED = {"random": "boxes", "traps": "traps", "traps-heldout": "traps-heldout"}
FROZEN = 0.1  # m: a robot whose path is shorter than this stayed where it started ...
FROZEN_AFTER = 10.0  # s: ... in an episode that lasted this long (a search over in 3 s is not)


def build_policy(spec: str, env, cap: float | None):
    """The policy named by ``spec`` (see the module docstring) for ``env``."""
    from swarmsearch_env.policies import make_policy

    options = {} if cap is None else {"max_speed": cap}
    # a learned policy samples its actions (seeded per episode): acting on the mode, it
    # would run the same episode for every seed of a scenario with fixed starts
    if spec.startswith("ppo-shielded:"):
        return make_policy("ppo:" + spec.partition(":")[2], env, shielded=True,
                           deterministic=False, **options)
    if spec.startswith(("ppo:", "a2c:", "sac:", "td3:")):
        return make_policy(spec, env, deterministic=False, **options)
    name, _, preset = spec.partition("@")
    return make_policy(name, env, preset=preset or None, **options)


def task_scenario(task: dict):
    """The scenario of one episode."""
    from swarmsearch_env.core import generate_layout
    from swarmsearch_env.scenario import get_scenario

    n, seed = task["n"], task["seed"]
    if task["layout"] in GENERATED:  # a generated layout of its family, the seed's
        return generate_layout(seed, n or 8, family=GENERATED[task["layout"]])
    if n is None:  # a named scenario as it is, with its own robots and faults
        return get_scenario(task["layout"])
    # every size, 8 included, at seeded random free poses, at least 0.8 m from the target
    return get_scenario(task["layout"]).with_robots(n, seed, min_target_distance=0.8)


def episode_row(task: dict, m: dict) -> dict:
    """The row of one episode's metrics."""
    paths = list(m["path_length"].values())
    return {**task, "success": m["success"], "search_time": m["search_time"],
            "energy": m["energy_total"], "collisions": m["collisions_total"],
            "min_path": float(min(paths)),
            "frozen": int(sum(p < FROZEN for p in paths)) if m["time"] >= FROZEN_AFTER else 0,
            "failed": m["failed"], "wall_time": m["wall_time"]}


def run_one(task: dict) -> dict:
    """One episode (top level, so that worker processes can import it)."""
    from swarmsearch_env import parallel_env
    from swarmsearch_env.experiments import run_episode

    env = parallel_env(task_scenario(task), max_time=task["max_time"])
    policy = build_policy(task["policy"], env, task["cap"])
    return episode_row(task, run_episode(env, policy, task["seed"]).metrics)


def run_chunk(tasks: list[dict]) -> list[dict]:
    """Episodes of one cell, seeds apart: a hand-written policy's side by side on one core
    (``--arenas``; the same episodes as :func:`run_one`'s), a learned one's
    one by one."""
    from swarmsearch_env.experiments import run_batched_episodes

    first = tasks[0]
    if len(tasks) == 1 and ":" not in first["policy"]:
        return [run_one(task) for task in tasks]
    name, _, preset = first["policy"].partition("@")
    params = {} if first["cap"] is None else {"max_speed": first["cap"]}
    metrics = run_batched_episodes(name, [t["seed"] for t in tasks], n_arenas=len(tasks),
                                   preset=preset or None, policy_params=params,
                                   scenarios=[task_scenario(t) for t in tasks],
                                   max_time=first["max_time"])
    return [episode_row(task, m) for task, m in zip(tasks, metrics, strict=True)]


def chunks(tasks: list[dict], size: int) -> list[list[dict]]:
    """The tasks in runs of up to ``size`` consecutive seeds of one cell."""
    out: list[list[dict]] = []
    for task in tasks:
        cell = {k: v for k, v in task.items() if k != "seed"}
        if out and len(out[-1]) < size and {k: v for k, v in out[-1][0].items()
                                            if k != "seed"} == cell:
            out[-1].append(task)
        else:
            out.append([task])
    return out


def wilson(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a success rate."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


def summarise(rows: list[dict]) -> list[dict]:
    cells: dict[tuple, list[dict]] = {}
    for r in rows:
        cells.setdefault((r["layout"], r["cap"], r["policy"], r["n"]), []).append(r)
    out = []
    for (layout, cap, policy, n), rs in cells.items():
        times = np.array([r["search_time"] for r in rs if r["success"]])
        wins = sum(bool(r["success"]) for r in rs)
        low, high = wilson(wins, len(rs))
        out.append({
            "layout": layout, "cap": cap, "policy": policy, "n": n, "episodes": len(rs),
            "success": wins / len(rs), "success_low": low, "success_high": high,
            "median_time": float(np.median(times)) if times.size else None,
            "p90_time": float(np.percentile(times, 90)) if times.size else None,
            "energy": float(np.mean([r["energy"] for r in rs])),
            "collisions": float(np.mean([r["collisions"] for r in rs])),
            "frozen_episodes": sum(r.get("frozen", 0) > 0 for r in rs),
        })
    return out


def _cell_text(s: dict) -> list[str]:
    med = "-" if s["median_time"] is None else f"{s['median_time']:.1f}"
    p90 = "-" if s["p90_time"] is None else f"{s['p90_time']:.1f}"
    return [f"{100 * s['success']:.0f}% ({100 * s['success_low']:.0f}-"
            f"{100 * s['success_high']:.0f})", med, p90, f"{s['energy']:.0f}",
            f"{s['collisions']:.1f}", str(s["frozen_episodes"])]


def table(summary: list[dict], order: list[str] | None = None) -> str:
    head = ("| layout | speed cap | policy | N | episodes | success (95% CI) | median t (s) | "
            "p90 t (s) | energy (J) | contacts | episodes with a frozen robot |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    rank = {p: i for i, p in enumerate(order or [])}
    for s in sorted(summary, key=lambda s: (s["layout"], s["cap"] or 0,
                                            rank.get(s["policy"], 99), s["policy"],
                                            s["n"] or 0)):
        cap = "default" if s["cap"] is None else f"{s['cap']} m/s"
        n = "scenario" if s["n"] is None else str(s["n"])
        lines.append(f"| {s['layout']} | {cap} | {s['policy']} | {n} | {s['episodes']} | "
                     + " | ".join(_cell_text(s)) + " |")
    return "\n".join(lines)


def plot_suite(summary: list[dict], policies: list[str], path: Path) -> None:
    """Success rate with its 95 % interval and median time, per scenario and policy."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    layouts = sorted({s["layout"] for s in summary})
    cells = {(s["layout"], s["policy"]): s for s in summary}
    fig, axes = plt.subplots(2, 1, figsize=(max(8.0, 1.1 * len(layouts) + 3), 7.5),
                             sharex=True)
    width = 0.8 / len(policies)
    x = np.arange(len(layouts))
    for k, policy in enumerate(policies):
        offset = x - 0.4 + (k + 0.5) * width
        rate = [cells[(lay, policy)]["success"] if (lay, policy) in cells else np.nan
                for lay in layouts]
        low = [cells[(lay, policy)]["success_low"] if (lay, policy) in cells else np.nan
               for lay in layouts]
        high = [cells[(lay, policy)]["success_high"] if (lay, policy) in cells else np.nan
                for lay in layouts]
        err = np.array([np.subtract(rate, low), np.subtract(high, rate)])
        axes[0].bar(offset, rate, width, yerr=err, capsize=2, label=policy)
        med = [cells[(lay, policy)]["median_time"] if (lay, policy) in cells
               and cells[(lay, policy)]["median_time"] is not None else np.nan
               for lay in layouts]
        axes[1].bar(offset, med, width, label=policy)
    axes[0].set_ylabel("success rate (95% CI)")
    axes[0].set_ylim(0, 1.05)
    axes[0].legend(fontsize=8, ncol=min(7, len(policies)), loc="lower center",
                   bbox_to_anchor=(0.5, 1.0), frameon=False)
    axes[1].set_ylabel("median search time (s),\nsuccessful episodes")
    axes[1].set_xticks(x, layouts, rotation=30, ha="right")
    episodes = summary[0]["episodes"] if summary else 0
    fig.suptitle(f"Search quality by scenario: 8 robots at 0.5 m/s, {episodes} seeds per cell",
                 y=0.995)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_sizes(summary: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = sorted({(s["layout"], s["cap"]) for s in summary}, key=lambda g: (g[0], g[1] or 0))
    fig, axes = plt.subplots(1, len(groups), figsize=(4.5 * len(groups), 3.8), squeeze=False)
    for ax, (layout, cap) in zip(axes[0], groups, strict=True):
        for policy in sorted({s["policy"] for s in summary}):
            pts = sorted((s["n"], s["median_time"]) for s in summary
                         if (s["layout"], s["cap"], s["policy"]) == (layout, cap, policy)
                         and s["median_time"] is not None)
            if pts:
                ax.plot(*zip(*pts, strict=True), "o-", label=policy)
        ax.set_xscale("log", base=2)
        ax.set_xlabel("robots N")
        ax.set_ylabel("median search time (s)")
        ax.set_title(f"{layout}, cap {'default' if cap is None else f'{cap} m/s'}", fontsize=9)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suite", default=None, help="a named suite (e.g. hard, paper)")
    parser.add_argument("--seeds", type=int, default=None,
                        help="episodes per cell (default 30 with --suite, 100 without)")
    # 32 robots of 0.37 m do not fit the 3 m arena at random free poses (random sequential
    # placement jams at about half the free area): ask for it with a bigger arena in mind
    parser.add_argument("--sizes", type=int, nargs="+", default=[2, 4, 8, 16])
    parser.add_argument("--layouts", nargs="+", default=["paper-arena", "random"])
    parser.add_argument("--caps", nargs="+", default=["default", "0.2"])
    parser.add_argument("--policies", nargs="+", default=None)
    parser.add_argument("--max-time", type=float, default=None,
                        help="s per episode (default 120 with --suite, 300 without)")
    parser.add_argument("--cap", type=float, default=0.5,
                        help="m/s, with --suite: every policy's speed cap (the paper preset's "
                             "and a learned one's too), default the policies' default 0.5")
    parser.add_argument("--workers", type=int, default=os.cpu_count())
    parser.add_argument("--arenas", type=int, default=1,
                        help="episodes of a hand-written policy's cell side by side in one "
                             "simulation core (the same episodes, several times "
                             "faster; default 1)")
    parser.add_argument("--out", default=None)
    parser.add_argument("--report", nargs="+", default=None, metavar="EPISODES_JSONL",
                        help="no runs: the table and plot of these episodes files together")
    args = parser.parse_args()
    if args.arenas < 1:
        parser.error(f"--arenas must be >= 1, got {args.arenas}")
    if args.report:
        rows = [json.loads(line) for path in args.report for line in open(path) if line.strip()]
        order = list(dict.fromkeys(r["policy"] for r in rows))
        summary = summarise(rows)
        out = Path(args.out or Path(args.report[0]).parent)
        out.mkdir(parents=True, exist_ok=True)
        text = table(summary, order)
        (out / "table.md").write_text(text + "\n")
        if all(r["n"] is None for r in rows):
            plot_suite(summary, order, out / "suite.png")
        else:
            plot_sizes(summary, out / "search_time.png")
        print(text)
        return
    caps = [None if c == "default" else float(c) for c in args.caps]
    if args.suite is not None:
        from swarmsearch_env.scenario import get_suite

        layouts = list(get_suite(args.suite))  # an unknown suite: an error listing them
        policies = list(args.policies or SUITE_POLICIES)
        seeds, max_time = args.seeds or 30, args.max_time or 120.0
        tasks = [{"layout": layout, "cap": args.cap, "policy": policy, "n": None,
                  "seed": seed, "max_time": max_time}
                 for layout in layouts for policy in policies for seed in range(seeds)]
        out = Path(args.out or f"runs/suite-{args.suite}")
    else:
        policies = list(args.policies or POLICIES)
        seeds, max_time = args.seeds or 100, args.max_time or 300.0
        tasks = [{"layout": layout, "cap": cap, "policy": policy, "n": n, "seed": seed,
                  "max_time": max_time}
                 for layout in args.layouts for cap in caps for policy in policies
                 for n in args.sizes for seed in range(seeds)]
        out = Path(args.out or "runs/search_quality")
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    with ProcessPoolExecutor(args.workers) as pool, open(out / "episodes.jsonl", "w") as f:
        for chunk in pool.map(run_chunk, chunks(tasks, args.arenas)):
            for row in chunk:
                rows.append(row)
                f.write(json.dumps(row) + "\n")
                if len(rows) % 50 == 0 or len(rows) == len(tasks):
                    print(f"  {len(rows)}/{len(tasks)} episodes", flush=True)
    summary = summarise(rows)
    text = table(summary, policies)
    (out / "table.md").write_text(text + "\n")
    if args.suite is not None:
        plot_suite(summary, policies, out / "suite.png")
    else:
        plot_sizes(summary, out / "search_time.png")
    print(text)
    print(f"wrote {out}/table.md, episodes.jsonl and a plot")


if __name__ == "__main__":
    main()
