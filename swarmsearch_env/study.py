"""Shipped studies: sweeps that ask one question, run with one command, with their report.

    swarmsearch study faults --out runs/study-faults

``faults`` asks the paper's question (Sec. 4.2: does the swarm still find the target when
some of its robots fail during the search?) on the scenarios where a failed robot
matters. Its parts are sweep specs shipped in ``swarmsearch_env/studies/``:

- ``faults-dropout``: 0-75 % of the swarm dropping out, at random and adversarially
  (the robot holding the swarm best), during the search;
- ``faults-kinds``: half the swarm hit by another fault (stopping in a passage, radio
  down, a dead wheel, drifting localisation);
- ``faults-sec42``: the paper's own experiment, robot 4 failing at 100 s;
- ``faults-learned``: the shipped learned policy with half the swarm dropping out
  (skipped, with a note, without the rl extra).

All parts append to one results file, so that a killed study resumes where it stopped,
and share their fault-free episodes. Each part's report (tables, and a figure per fault
kind with a panel per scenario) is written to its own folder.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .sweeps import (
    SweepSpec,
    SweepSummary,
    load_sweep_spec,
    run_sweep,
    summarize,
    write_report,
)

STUDIES_DIR = Path(__file__).parent / "studies"
# study -> its parts, the sweep specs in STUDIES_DIR, in the order they run
STUDIES: dict[str, tuple[str, ...]] = {
    "faults": ("faults-dropout", "faults-kinds", "faults-sec42", "faults-learned"),
}
NEEDS_RL = ("faults-learned",)  # parts of learned policies: the rl extra


def study_specs(name: str, *, seeds: int | None = None, max_time: float | None = None,
                parts: Sequence[str] | None = None) -> list[SweepSpec]:
    """The sweep specs of study ``name``, with fewer seeds or a shorter episode if asked.

    Args:
        name: a key of :data:`STUDIES`.
        seeds: the seeds of every cell, 0..seeds-1 (default: the specs' own).
        max_time: s, every episode's limit (default: the specs' own).
        parts: the parts to run (default: all).

    Returns:
        The specs, in the order they run.

    Raises:
        ValueError: for an unknown study or part (listing the known ones), or a bad count.
    """
    if name not in STUDIES:
        raise ValueError(f"unknown study {name!r}; known: {', '.join(STUDIES)}")
    chosen = tuple(parts) if parts else STUDIES[name]
    unknown = [p for p in chosen if p not in STUDIES[name]]
    if unknown:
        raise ValueError(f"unknown parts {unknown} of study {name!r}; known: "
                         f"{', '.join(STUDIES[name])}")
    if seeds is not None and (isinstance(seeds, bool) or not isinstance(seeds, int)
                              or seeds < 1):
        raise ValueError(f"seeds must be an integer >= 1, got {seeds!r}")
    specs = []
    for part in chosen:
        spec = load_sweep_spec(STUDIES_DIR / f"{part}.yaml")
        changes: dict[str, Any] = {}
        if seeds is not None:
            changes["seeds"] = tuple(range(seeds))
        if max_time is not None:
            changes["max_time"] = float(max_time)
        specs.append(dataclasses.replace(spec, **changes))
    return specs


def run_study(name: str, out: str | Path, *, seeds: int | None = None,
              max_time: float | None = None, parts: Sequence[str] | None = None,
              workers: int | None = None, arenas: int = 10, backend: str = "local",
              address: str | None = None, progress: bool = True
              ) -> dict[str, tuple[SweepSummary, dict[str, Path]]]:
    """Run (or resume) study ``name`` into folder ``out`` and write its reports.

    Args:
        name: a key of :data:`STUDIES`.
        out: the folder: ``results.jsonl`` and a report folder per part.
        seeds, max_time, parts: as :func:`study_specs` takes them.
        workers, arenas, backend, address: as :func:`~.sweeps.run_sweep` takes them
            (``arenas`` 10 by default: the batched core).
        progress: progress bars on stderr.

    Returns:
        Part -> its sweep's summary and the files of its report
        (:func:`~.sweeps.write_report`).
    """
    specs = study_specs(name, seeds=seeds, max_time=max_time, parts=parts)
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    results = folder / "results.jsonl"
    reports = {}
    for spec in specs:
        if spec.name in NEEDS_RL and not parts and not _has_rl():
            print(f"{spec.name}: skipped: it needs the rl extra (pip install "
                  "'swarmsearch[rl]')", file=sys.stderr)
            continue
        summary = run_sweep(spec, results, backend=backend, workers=workers, address=address,
                            progress=progress, arenas=arenas)
        print(f"{spec.name}: {summary.total} episodes, {summary.done_before} already done, "
              f"{summary.ran} run now in {summary.wall_time:.0f} s; {summary.errors} errors",
              file=sys.stderr)
        paths = write_report(summary.rows, folder / spec.name, title=spec.name)
        paths["table"] = folder / spec.name / "by_policy.md"
        paths["table"].write_text(policy_table(summarize(summary.rows), spec.name),
                                  encoding="utf-8")
        reports[spec.name] = (summary, paths)
    return reports


def policy_table(table: Sequence[dict[str, Any]], title: str) -> str:
    """The summary as a reader compares policies: per fault kind and share failed, a row per
    scenario and a column per policy, each cell the success rate (95 % interval) and the
    median search time of the runs that found the target.

    Args:
        table: the lines of :func:`~.sweeps.summarize`.
        title: the heading.

    Returns:
        Markdown text.
    """
    def cell(line: dict[str, Any] | None) -> str:
        if line is None or line["success_rate"] is None:
            return "-"
        median = line["search_time_median"]
        return (f"{100 * line['success_rate']:.0f}% ({100 * line['success_lo95']:.0f}-"
                f"{100 * line['success_hi95']:.0f}), "
                + (f"{median:.0f} s" if median is not None else "-"))

    policies = sorted({t["policy"] for t in table})
    out = [f"# {title}: success (95 % interval), median search time of the runs that found "
           "the target\n"]
    for kind, n in sorted({(t["fault_kind"], t["n_robots"]) for t in table}, key=str):
        fractions = sorted({t["fault_fraction"] for t in table if t["fault_kind"] == kind})
        for fraction in fractions:
            lines = {(t["scenario"], t["policy"]): t for t in table
                     if t["fault_kind"] == kind and t["n_robots"] == n
                     and t["fault_fraction"] == fraction}
            if not lines:
                continue
            realised = [t["realised_fraction"] for t in lines.values()
                        if t["realised_fraction"] is not None]
            share = (f", realised {100 * min(realised):.0f}-{100 * max(realised):.0f} %"
                     if realised and fraction else "")
            out.append(f"\n## {kind}, {100 * fraction:.0f} % of {n} robots{share}\n")
            out.append("| scenario | " + " | ".join(policies) + " |")
            out.append("|---|" + "---|" * len(policies))
            for scenario in sorted({k[0] for k in lines}):
                out.append(f"| {scenario} | " + " | ".join(cell(lines.get((scenario, p)))
                                                          for p in policies) + " |")
    return "\n".join(out) + "\n"


def _has_rl() -> bool:
    import importlib.util

    return importlib.util.find_spec("stable_baselines3") is not None


def main_study(args: Any) -> int:
    """``swarmsearch study NAME``: 0 when every episode ran, 1 if some recorded errors.

    Args:
        args: the parsed command line (``name``, ``out``, ``seeds``, ``max_time``,
            ``parts``, ``workers``, ``arenas``, ``backend``, ``address``).

    Returns:
        The exit code.
    """
    out = args.out or f"runs/study-{args.name}"
    reports = run_study(args.name, out, seeds=args.seeds, max_time=args.max_time,
                        parts=args.parts, workers=args.workers, arenas=args.arenas,
                        backend=args.backend, address=args.address)
    for part, (_, paths) in reports.items():
        text = paths["markdown"].read_text(encoding="utf-8")
        print(f"## {part}\n\n{text.partition(chr(10) * 2)[2]}")
        print("figures: " + ", ".join(str(p) for k, p in paths.items() if k.startswith("plot"))
              + f"; by policy: {paths['table']}")
    return 1 if any(summary.errors for summary, _ in reports.values()) else 0


__all__ = ["STUDIES", "STUDIES_DIR", "main_study", "policy_table", "run_study", "study_specs"]
