"""The paper's figures from a run: trajectories (Figs. 12, 16), velocities (Figs. 13, 14).

Robots driven through the REST interface (real, or emulated real robots) are
named so in the legends; their paths and velocities are the measured ones.
A robot that dropped out is marked where and when it stopped.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Polygon as PolygonPatch  # noqa: E402

from .scenario import Scenario  # noqa: E402

if TYPE_CHECKING:
    from .experiments import EpisodeResult


def robot_label(result: EpisodeResult, i: int) -> str:
    """``robot_1``, ``robot_1 (real)`` or ``robot_1 (real, emulated)``."""
    agent = result.agents[i]
    if result.kinds[i] != "real":
        return agent
    emulated = agent in result.metrics.get("emulated_robots", ())
    return f"{agent} (real, emulated)" if emulated else f"{agent} (real)"


def dropout_times(result: EpisodeResult) -> dict[int, float]:
    """Robot index -> time (s) it dropped out, for the robots that failed in the run."""
    failed = set(result.metrics.get("failed", ()))
    times: dict[int, float] = {}
    for event in result.metrics.get("faults", ()):
        robot = event.get("robot")
        if (robot in failed and event.get("kind") == "dropout"
                and event.get("phase", "start") == "start" and robot in result.agents):
            times.setdefault(result.agents.index(robot), float(event["time"]))
    return times


def computed_segments(ref: np.ndarray, steps: int | None) -> np.ndarray:
    """One robot's computed trajectory (T, 2) as a polyline with NaN breaks between segments.

    A search iteration computes a segment from where the robot then is (or the last
    waypoint) to the next waypoint, every ``steps`` control steps; joining the end of
    one segment to the start of the next would draw a path that nothing computed.
    Each segment gets its start point back (the reference moves linearly along it).
    """
    if not steps or steps < 2 or len(ref) < 2:
        return ref
    pieces = []
    for first in range(0, len(ref), steps):
        segment = ref[first:first + steps]
        if len(segment) >= 2:
            start = segment[0] - (segment[1] - segment[0])
            segment = np.vstack([start, segment])
        pieces.extend([segment, np.full((1, 2), np.nan)])
    return np.vstack(pieces)


def run_label(metrics: dict) -> str:
    """The policy, its preset and the seed of a run, as its plots' titles name it."""
    policy = str(metrics.get("policy", ""))
    if metrics.get("preset"):
        policy += f" (preset {metrics['preset']})"
    return policy + (f", seed {metrics['seed']}" if metrics.get("seed") is not None else "")


def plot_trajectories(result: EpisodeResult, path: str | Path, scenario: Scenario) -> Path:
    """Robot paths in the arena, start and end marked, and (dotted) the computed trajectory
    the policy tracked: for the real robots when there are any, as in the paper's Fig. 12;
    a robot that dropped out is crossed out where it stopped."""
    fig, ax = plt.subplots(figsize=(8.6, 6))
    xmin, xmax, ymin, ymax = scenario.arena.bounds()
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    for o in scenario.obstacles:
        ax.add_patch(PolygonPatch(np.asarray(o.vertices()), closed=True, color="0.55"))
    colors = plt.cm.tab10(np.linspace(0, 1, 10))
    any_real = any(k == "real" for k in result.kinds)
    dropped = dropout_times(result)
    drew_computed = False
    for i in range(len(result.agents)):
        xy = result.poses[:, i, :2]
        c = colors[i % 10]
        ax.plot(xy[:, 0], xy[:, 1], color=c, lw=1.4, label=robot_label(result, i))
        ax.plot(*xy[0], "o", color=c, ms=6)
        ax.plot(*xy[-1], "s", color=c, ms=6)
        if result.computed is not None and (result.kinds[i] == "real" or not any_real):
            # the paper's Fig. 12: computed (mechanical PSO) against real trajectories
            ref = computed_segments(result.computed[:, i], result.computed_steps)
            ax.plot(ref[:, 0], ref[:, 1], ":", color=c, lw=1.1)
            drew_computed = True
        if i in dropped:
            k = min(int(np.searchsorted(result.times, dropped[i] - 1e-9)), len(xy) - 1)
            ax.plot(*xy[k], "X", color=c, mec="k", ms=11)
            ax.annotate(f"out at {dropped[i]:.0f} s", xy[k], xytext=(6, -12),
                        textcoords="offset points", fontsize=7)
    ax.plot(*result.target, marker="p", color="red", ms=14, ls="none")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    status = (f"found after {result.metrics['search_time']:.1f} s"
              if result.metrics.get("success") else "not found")
    ax.set_title(f"{scenario.name}: {run_label(result.metrics)}, {status}", fontsize=10)
    # the legend stands beside the arena, so that it hides no path
    keys = [Line2D([], [], marker="o", color="k", ls="none", label="start"),
            Line2D([], [], marker="s", color="k", ls="none", label="end")]
    if drew_computed:
        keys.append(Line2D([], [], ls=":", color="k", lw=1.1,
                           label="computed, per iteration" + (" (real robots)" if any_real
                                                              else "")))
    if dropped:
        keys.append(Line2D([], [], marker="X", color="w", mec="k", ms=9, ls="none",
                           label="dropped out"))
    keys.append(Line2D([], [], marker="p", color="red", ms=10, ls="none", label="target"))
    robots = ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0),
                       title="paths (real robots: measured)" if any_real else "paths",
                       title_fontsize=7)
    ax.add_artist(robots)
    ax.legend(handles=keys, fontsize=7, loc="lower left", bbox_to_anchor=(1.02, 0.0))
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


MAX_VELOCITY_PANELS = 32  # more robots than this: the figure shows a selection, and says so
_PANELS_PER_COLUMN = 8


def velocity_robots(result: EpisodeResult, limit: int = MAX_VELOCITY_PANELS) -> list[int]:
    """The robots (indices) whose velocities are drawn: all, or ``limit`` of them.

    The real robots and those that dropped out come first, then the lowest-numbered.
    """
    n = len(result.agents)
    if n <= limit:
        return list(range(n))
    dropped = dropout_times(result)
    first = [i for i in range(n) if result.kinds[i] == "real" or i in dropped]
    rest = [i for i in range(n) if i not in first]
    return sorted((first + rest)[:limit])


def plot_velocities(result: EpisodeResult, path: str | Path,
                    max_robots: int = MAX_VELOCITY_PANELS) -> Path:
    """Global x and y velocity of every robot over time, one panel per robot, one scale
    for all; the time a robot dropped out is marked in its panel.

    Panels fill columns of at most 8, so that 32 robots still make a readable figure
    of at most 16 x 12 inches; of more than ``max_robots`` robots only that many are
    drawn (:func:`velocity_robots`), as the title says.
    """
    shown = velocity_robots(result, max_robots)
    n = len(shown)
    cols = math.ceil(n / _PANELS_PER_COLUMN)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(min(16.0, 4.0 + 4.0 * cols), 1.35 * rows + 1.3),
                             sharex=True, sharey=True, squeeze=False)
    dropped = dropout_times(result)
    for k, i in enumerate(shown):
        ax = axes[k % rows, k // rows]  # down the columns: robot order reads top to bottom
        ax.plot(result.times, result.velocities[:, i, 0], lw=1.0, color="C0")
        ax.plot(result.times, result.velocities[:, i, 1], lw=1.0, color="C1")
        ax.axhline(0.0, color="0.6", lw=0.5)
        if k // rows == 0:
            ax.set_ylabel("m/s", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_title(robot_label(result, i), fontsize=8, loc="left", pad=2)
        if i in dropped:
            ax.axvline(dropped[i], color="k", ls="--", lw=0.9)
            late = dropped[i] > result.times[0] + 0.6 * (result.times[-1] - result.times[0])
            text = f"dropped out at {dropped[i]:.0f} s"  # left of the line if it is late
            ax.annotate(f"{text} " if late else f" {text}", (dropped[i], 1.0),
                        xycoords=("data", "axes fraction"), va="top",
                        ha="right" if late else "left", fontsize=7)
        if k % rows == rows - 1 or k == n - 1:  # the lowest panel of its column
            ax.set_xlabel("time (s)", fontsize=8)
            ax.tick_params(labelbottom=True)
    for k in range(n, rows * cols):
        axes[k % rows, k // rows].set_visible(False)
    axes[0, 0].set_xlim(result.times[0], result.times[-1])
    handles = [Line2D([], [], color="C0", label="$v_x$"), Line2D([], [], color="C1",
                                                                 label="$v_y$")]
    if dropped:
        handles.append(Line2D([], [], color="k", ls="--", lw=0.9, label="dropped out"))
    fig.legend(handles=handles, loc="upper right", ncol=len(handles), fontsize=8)
    real = any(k == "real" for k in result.kinds)
    title = (f"{result.metrics.get('scenario', '')}, {run_label(result.metrics)}: global "
             "velocities of the robots"
             + (" (the real robots' measured)" if real else ""))
    if n < len(result.agents):
        title += (f"\n{n} of {len(result.agents)} robots shown: the real and dropped-out "
                  "ones first, then the lowest-numbered")
    fig.suptitle(title, x=0.02, ha="left", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
