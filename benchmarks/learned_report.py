"""Learned policies against mechanical PSO, as the field reports it: per scenario, across
scenarios (IQM with stratified-bootstrap intervals, rliable), over training seeds, and the
learning curves.

Reads the ``episodes.jsonl`` files of ``benchmarks/search_quality.py`` runs (any mix of
suites, held-out layouts and policies) and the run folders of ``swarmsearch train``:

    python benchmarks/learned_report.py --episodes runs/eval-suite/episodes.jsonl \\
        runs/eval-heldout/episodes.jsonl --group "traps-mem=runs/traps-mem-*/best_model.zip" \\
        --runs "traps-mem=runs/traps-mem-*" --baseline mechanical-pso --out docs/learned

A group pools the episodes of the policies whose name matches its glob (one per training
seed) and keeps each seed's success rate apart, so the table shows the spread over seeds.

Per scenario: success with its 95 % Wilson interval (pooled), the range of the seeds'
success rates, median and 90th-percentile search time of the successful episodes, contacts,
and episodes with a frozen robot. Across the scenarios: the interquartile mean of the
normalised search score ``success * (1 - t / max_time)`` (1: found at once, 0: not found)
with 95 % stratified-bootstrap intervals (``rliable``; each episode a run, resampled within
its scenario). Writes ``report.md``, ``iqm.json`` and ``curves.png`` (success on the
runs' periodic held-out evaluations against agent-steps and wall time: mean and range over
the seeds) to ``--out``.
"""

from __future__ import annotations

import argparse
import fnmatch
import glob
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from search_quality import wilson  # noqa: E402


def load(paths: list[str]) -> list[dict]:
    rows = []
    for path in paths:
        rows += [json.loads(line) for line in Path(path).read_text().splitlines() if line]
    return rows


def parse_groups(specs: list[str]) -> dict[str, str]:
    out = {}
    for spec in specs:
        name, sep, pattern = spec.partition("=")
        if not sep:
            raise SystemExit(f"--group/--runs takes NAME=GLOB, got {spec!r}")
        out[name] = pattern
    return out


def group_of(policy: str, groups: dict[str, str]) -> tuple[str, str]:
    """(group, member): a policy in a group is a member of it (a seed); others stand alone."""
    for name, pattern in groups.items():
        if fnmatch.fnmatch(policy.partition(":")[2], pattern):
            return name, policy
    return policy, policy


def cells(rows: list[dict], groups: dict[str, str]) -> dict[tuple[str, str], list[dict]]:
    out: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        group, member = group_of(r["policy"], groups)
        out.setdefault((r["layout"], group), []).append({**r, "member": member})
    return out


def summary(rs: list[dict]) -> dict:
    wins = sum(bool(r["success"]) for r in rs)
    low, high = wilson(wins, len(rs))
    times = np.array([r["search_time"] for r in rs if r["success"]])
    members: dict[str, list[bool]] = {}
    for r in rs:
        members.setdefault(r["member"], []).append(bool(r["success"]))
    rates = [float(np.mean(v)) for v in members.values()]
    return {"episodes": len(rs), "seeds": len(members), "success": wins / len(rs),
            "low": low, "high": high, "seed_min": min(rates), "seed_max": max(rates),
            "median": float(np.median(times)) if times.size else None,
            "p90": float(np.percentile(times, 90)) if times.size else None,
            "contacts": float(np.mean([r["collisions"] for r in rs])),
            "frozen": int(sum(r.get("frozen", 0) > 0 for r in rs))}


def scores(rs: list[dict]) -> np.ndarray:
    return np.array([(1.0 - r["search_time"] / r["max_time"]) if r["success"] else 0.0
                     for r in rs])


def iqm_intervals(table: dict[tuple[str, str], list[dict]], policies: list[str],
                  layouts: list[str], reps: int) -> dict[str, dict]:
    """IQM of the normalised search score over ``layouts`` with rliable's stratified
    bootstrap (the episodes of a scenario are its runs; cells of unequal size are cut to the
    smallest)."""
    from rliable import library as rly
    from rliable import metrics

    out = {}
    for policy in policies:
        per_task = [scores(table[(lay, policy)]) for lay in layouts]
        n = min(len(s) for s in per_task)
        matrix = np.stack([s[:n] for s in per_task], axis=1)  # (runs, tasks)
        point, interval = rly.get_interval_estimates(
            {policy: matrix}, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=reps)
        out[policy] = {"iqm": float(point[policy][0]), "low": float(interval[policy][0, 0]),
                       "high": float(interval[policy][1, 0]), "runs": n,
                       "tasks": len(layouts)}
    return out


def curves(run_groups: dict[str, str], path: Path) -> dict[str, list]:
    """Learning curves from the runs' eval.jsonl: mean success over their evaluation
    scenarios, against agent-steps and wall time; mean and range over the seeds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    data: dict[str, list] = {}
    for name, pattern in run_groups.items():
        seeds = []
        for folder in sorted(glob.glob(pattern)):
            evals = Path(folder) / "eval.jsonl"
            if not evals.exists():
                continue
            points = []
            for line in evals.read_text().splitlines():
                rec = json.loads(line)
                rates = [v["success_rate"] for v in rec.values()
                         if isinstance(v, dict) and v.get("episodes")]
                if rates and not rec.get("cut_short"):
                    points.append((rec["timesteps"], rec["wall_time"], float(np.mean(rates))))
            if points:
                seeds.append(np.array(points))
        if not seeds:
            continue
        data[name] = [s.tolist() for s in seeds]
        n = min(len(s) for s in seeds)
        stack = np.stack([s[:n] for s in seeds])
        for ax, col, label in ((axes[0], 0, "agent-steps"), (axes[1], 1, "wall time (min)")):
            x = stack[:, :, col].mean(axis=0) / (60.0 if col == 1 else 1.0)
            y = stack[:, :, 2]
            line, = ax.plot(x, y.mean(axis=0), "o-", label=f"{name} ({len(seeds)} seeds)")
            ax.fill_between(x, y.min(axis=0), y.max(axis=0), alpha=0.2,
                            color=line.get_color())
            ax.set_xlabel(label)
    axes[0].set_ylabel("success on held-out evaluations")
    for ax in axes:
        ax.set_ylim(0, 1.05)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("Learning curves: mean and range over training seeds")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return data


def fmt(x: float | None, digits: int = 1) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", nargs="+", required=True)
    p.add_argument("--group", nargs="*", action="extend", default=[],
                   help="NAME=GLOB of model paths (repeatable)")
    p.add_argument("--runs", nargs="*", action="extend", default=[],
                   help="NAME=GLOB of training run folders (repeatable)")
    p.add_argument("--baseline", default="mechanical-pso")
    p.add_argument("--iqm-layouts", nargs="*", default=None,
                   help="the scenarios of the IQM (default: those starting with hard-)")
    p.add_argument("--reps", type=int, default=2000)
    p.add_argument("--out", default="runs/learned-report")
    args = p.parse_args()

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    groups = parse_groups(args.group)
    table = cells(load(args.episodes), groups)
    layouts = sorted({lay for lay, _ in table})
    policies = sorted({pol for _, pol in table}, key=lambda x: (x != args.baseline, x))
    lines = ["| layout | policy | seeds | episodes | success (95% CI) | seeds' range | "
             "median t (s) | p90 t (s) | contacts | frozen |", "|" + "---|" * 10]
    stats = {}
    for lay in layouts:
        for pol in policies:
            if (lay, pol) not in table:
                continue
            s = stats[(lay, pol)] = summary(table[(lay, pol)])
            spread = (f"{100 * s['seed_min']:.0f}-{100 * s['seed_max']:.0f}%"
                      if s["seeds"] > 1 else "-")
            lines.append(f"| {lay} | {pol} | {s['seeds']} | {s['episodes']} | "
                         f"{100 * s['success']:.0f}% ({100 * s['low']:.0f}-"
                         f"{100 * s['high']:.0f}) | {spread} | {fmt(s['median'])} | "
                         f"{fmt(s['p90'])} | {fmt(s['contacts'])} | {s['frozen']} |")
    report = ["## Per scenario", "", *lines, ""]
    hard = args.iqm_layouts or [lay for lay in layouts if lay.startswith("hard-")]
    complete = [pol for pol in policies if all((lay, pol) in table for lay in hard)]
    if hard and complete:
        iqm = iqm_intervals(table, complete, hard, args.reps)
        (out / "iqm.json").write_text(json.dumps(iqm, indent=2) + "\n")
        report += ["## Across scenarios", "",
                   f"IQM of the normalised search score over {len(hard)} scenarios, 95 % "
                   f"stratified-bootstrap intervals ({args.reps} resamples):", "",
                   "| policy | IQM (95% CI) | episodes a scenario |", "|---|---|---|"]
        report += [f"| {pol} | {v['iqm']:.3f} ({v['low']:.3f}-{v['high']:.3f}) | {v['runs']} |"
                   for pol, v in iqm.items()]
        report.append("")
        base = args.baseline
        for pol in complete:
            if pol == base:
                continue
            won = [lay for lay in hard if stats[(lay, pol)]["success"] >= 0.9]
            faster = [lay for lay in hard if stats[(lay, pol)]["median"] is not None
                      and stats.get((lay, base), {}).get("median") is not None
                      and stats[(lay, pol)]["median"] < stats[(lay, base)]["median"]]
            contacts = np.mean([stats[(lay, pol)]["contacts"] for lay in hard])
            base_contacts = np.mean([stats[(lay, base)]["contacts"] for lay in hard
                                     if (lay, base) in stats])
            report += [f"- **{pol}**: at least 90 % success on {len(won)} of {len(hard)} "
                       f"({', '.join(won) or 'none'}); a shorter median than {base} on "
                       f"{len(faster)} ({', '.join(faster) or 'none'}); contacts "
                       f"{contacts:.2f} an episode against {base_contacts:.2f}."]
        report.append("")
    if args.runs:
        data = curves(parse_groups(args.runs), out / "curves.png")
        (out / "curves.json").write_text(json.dumps(data) + "\n")
        report += ["![learning curves](curves.png)", ""]
    (out / "report.md").write_text("\n".join(report) + "\n")
    print("\n".join(report))


if __name__ == "__main__":
    main()
