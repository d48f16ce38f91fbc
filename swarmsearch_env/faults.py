"""Fault injection: the failures a real swarm meets, reproducible from the seed.

Kinds (``FaultSpec.kind``) and their ``params``:

- ``dropout``: the robot loses its link and stops where it is (the paper's
  robot 4), for good. It stays in the world as an obstacle that the others
  sense and must avoid; its agent terminates in the step it fails.
- ``comm_loss``: the robot keeps moving but neither sends nor receives bests,
  for ``duration`` s or for good; with ``packet_loss`` (probability) it
  instead loses that share of the messages on its own link.
- ``actuator``: motor ``wheel`` (1-3) delivers ``factor`` of its current
  (0 = dead, open circuit; 0.5 = weakened), through the motor model.
- ``sensor``: IR sensors ``sensors`` (list of 1-9, default all) are ``mode``
  "dead" (read the 0.30 m maximum: nothing seen), "stuck" (hold the reading
  they had when the fault began) or "noisy" (``std`` metres of extra noise).
- ``localisation``: the robot's own position estimate drifts at ``drift`` m/s,
  in direction ``angle`` (rad, default random).

Who and when: ``robot`` and ``time`` schedule one fault; with ``robot`` None
the injector picks robots, with ``time`` None it picks times, uniform in
``params.window`` = [t0, t1] s (default the whole episode). ``fraction`` (of
the swarm) or ``count`` robots are drawn without replacement; or each robot
fails at ``rate`` per robot-second (exponential times, from t0, before t1).
Every draw comes from the env's seeded RNG at reset.

Who, adversarially (``params.select``, any kind): "random" (the draw above, at reset),
or at the moment the fault starts, among the robots it has not hit yet that are
still in the game: "swarm_best" (the robot whose own best is the evaluation centre's
best), "nearest_target" (the nearest to the target, in truth) or "passage" (a robot
in a passage: the free width through it, along one of eight axes, below
``params.passage_width``, default 0.6 m, walls and obstacles only; the fault waits
until a robot is in one).

When, on a trigger (``params.trigger``): "time" (at the scheduled time) or
"swarm_best_near" (from the scheduled time on, once the centre's best position is
within ``params.trigger_distance`` m, default 0.5, of the target; with no time nor
window given, from t = 0). A fault whose time
came but whose trigger or passage never did is ``unfired`` at the end, one whose time
never came ``pending``: neither is a fault that happened (:meth:`FaultInjector.outcome`).

A fault scheduled at t starts in the control step that ends nearest to t (the
step ending at 100 s for t = 100 s); one due at t = 0 is there from reset (a
robot dropped at reset terminates in the first step). Faults of a robot that
has dropped out close silently: it is out of the game.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .scenario import FAULT_KINDS, FaultSpec, check_fault_specs

KINDS = FAULT_KINDS  # the fault kinds (their specs are checked with the scenario)


@dataclass
class FaultContext:
    """What adversarial faults and triggers read of an arena at a control step's start."""

    positions: np.ndarray  # (N, 2) m, true positions
    target: np.ndarray  # (2,) m
    self_best_value: np.ndarray  # (N,) each robot's own best (the centre's holder: argmin)
    centre_best: np.ndarray  # (2,) m, the evaluation centre's best position
    passage_width: Any = None  # callable: width (m) -> (N,) bool, robots in a passage


@dataclass(frozen=True)
class FaultEvent:
    """One fault becoming active or ending, as reported in ``infos`` and metrics."""

    time: float
    robot: str
    kind: str
    phase: str  # "start" or "end"
    detail: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {"time": round(self.time, 6), "robot": self.robot, "kind": self.kind,
                "phase": self.phase, **self.detail}


@dataclass
class _Planned:
    kind: str
    robot: int  # -1: chosen when it fires (params "select")
    start: float
    end: float
    params: dict[str, Any]
    group: int = 0  # the spec it came from: one robot at most once per spec


class FaultInjector:
    """Turns fault specs into per-robot fault state over an episode.

    State arrays (N robots), read by the env each step: ``dropped``,
    ``comm_down``, ``link_loss``, ``current_scale`` (N, 3), ``ir_dead``,
    ``ir_stuck``, ``ir_noise`` (N, 9), ``drift_velocity`` (N, 2). ``log``
    holds every :class:`FaultEvent` of the episode.
    """

    def __init__(self, specs: tuple[FaultSpec, ...], names: tuple[str, ...], max_time: float,
                 control_dt: float) -> None:
        check_fault_specs(specs, names)
        self.specs = specs
        self.names = names
        self.n = len(names)
        self.max_time = max_time
        self.control_dt = control_dt
        self._index = {name: i for i, name in enumerate(names)}
        self.reset(np.random.default_rng(0))

    def reset(self, rng: np.random.Generator) -> None:
        """Draw robots and times for this episode; clear all fault state."""
        n = self.n
        self.dropped = np.zeros(n, bool)
        self.comm_down = np.zeros(n, bool)
        self.link_loss = np.zeros(n)
        self.current_scale = np.ones((n, 3))
        self.ir_dead = np.zeros((n, 9), bool)
        self.ir_stuck = np.zeros((n, 9), bool)
        self.ir_noise = np.zeros((n, 9))
        self._stuck_values = np.full((n, 9), np.nan)  # filled from the first reading when stuck
        self.drift_velocity = np.zeros((n, 2))
        self.log: list[FaultEvent] = []
        plan: list[_Planned] = []
        for group, spec in enumerate(self.specs):
            plan.extend(self._expand(spec, rng, group))
        plan.sort(key=lambda p: (p.start, p.robot))
        self._plan = plan
        self._start = np.array([p.start for p in plan])
        self._end = np.array([p.end for p in plan])
        self._robot = np.array([p.robot for p in plan], dtype=int)
        self._is_dropout = np.array([p.kind == "dropout" for p in plan], dtype=bool)
        self._active = np.zeros(len(plan), bool)
        self._done = np.zeros(len(plan), bool)
        self._fired = np.zeros(len(plan), bool)
        self._cancelled = np.zeros(len(plan), bool)  # its robot dropped out before it started
        self._hit = np.zeros((len(self.specs), n), bool)  # [spec, robot]: hits a robot once
        self._last_time = 0.0
        self.needs_context = any(_waits(p.params) for p in plan)
        self.step(0.0)  # faults due at t = 0 are there from the start

    @property
    def planned(self) -> list[dict[str, Any]]:
        """The faults drawn for this episode: kind, robot, start and end time (s)."""
        return [{"kind": p.kind, "robot": self.names[p.robot] if p.robot >= 0 else None,
                 "start": p.start, "end": p.end if math.isfinite(p.end) else None}
                for p in self._plan]

    def outcome(self) -> dict[str, int]:
        """The episode's planned faults so far: ``planned``, ``started``, ``unfired`` (their
        time came, their trigger or passage never did) and ``pending`` (their time never
        came: the episode ended first)."""
        due = self._start <= self._last_time + 0.5 * self.control_dt + 1e-9
        open_ = ~self._fired & ~self._cancelled  # those of robots that dropped out: neither
        return {"planned": len(self._plan), "started": int(self._fired.sum()),
                "unfired": int((due & open_).sum()),
                "pending": int((~due & open_).sum())}

    def _expand(self, spec: FaultSpec, rng: np.random.Generator, group: int) -> list[_Planned]:
        params = dict(spec.params)
        chosen_later = params.get("select", "random") != "random"
        window = params.pop("window", None)
        lo, hi = (0.0, self.max_time) if window is None else (float(window[0]), float(window[1]))
        if window is None and params.get("trigger", "time") != "time":
            hi = 0.0  # a trigger alone: armed from the start
        duration = math.inf if spec.duration is None else float(spec.duration)
        if spec.kind == "localisation" and "angle" not in params:
            params["angle"] = float(rng.uniform(-math.pi, math.pi))  # one direction per spec
        if spec.robot is not None:
            robots = [self._index[spec.robot]]
        elif "fraction" in params:
            count = int(round(float(params.pop("fraction")) * self.n))
            robots = sorted(rng.choice(self.n, size=count, replace=False).tolist())
        elif "count" in params:
            count = int(params.pop("count"))  # at most the swarm (checked with the scenario)
            robots = sorted(rng.choice(self.n, size=count, replace=False).tolist())
        elif "rate" in params:
            rate = float(params.pop("rate"))
            if rate <= 0:
                return []
            times = lo + rng.exponential(1.0 / rate, size=self.n)
            return [_Planned(spec.kind, -1 if chosen_later else i, float(t),
                             float(t) + duration, params, group)
                    for i, t in enumerate(times) if t < hi]
        else:
            robots = [int(rng.integers(self.n))]
        if chosen_later:  # the robots are chosen as the faults start (the draw is kept, so
            robots = [-1] * len(robots)  # that the rest of the plan is the random one's)
        if spec.time is not None:
            starts = np.full(len(robots), float(spec.time))
        else:
            starts = rng.uniform(lo, hi, size=len(robots))
        return [_Planned(spec.kind, i, float(t), float(t) + duration, params, group)
                for i, t in zip(robots, starts, strict=True)]

    def step(self, time: float, ir: np.ndarray | None = None,
             context: FaultContext | None = None) -> list[FaultEvent]:
        """Start and end the faults due by ``time`` (s), the end of this control step.

        ``ir`` (N, 9) is the last reading, which a "stuck" sensor keeps; ``context`` the
        arena's state, which adversarial faults and triggers read (needed when
        :attr:`needs_context`). Returns the events that happened, in time then robot order.
        """
        self._last_time = time
        if self._done.all():
            return []
        due_by = time + 0.5 * self.control_dt + 1e-9
        chosen = self._robot >= 0
        # a dropped robot's faults close silently (neither started, unfired nor pending)
        gone = chosen & self.dropped[np.where(chosen, self._robot, 0)] & ~self._done
        self._done |= gone
        self._cancelled |= gone & ~self._fired
        events = []
        for k in np.flatnonzero(~self._active & ~self._done & (self._start <= due_by)):
            p = self._plan[k]
            if p.robot < 0 or _waits(p.params):
                robot = self._choose(p, context)
                if robot is None:  # its trigger or passage has not come: wait
                    continue
                p.robot = robot
                self._robot[k] = robot
                if time > p.start:  # it starts late: its duration runs from now
                    p.end = self._end[k] = time + (p.end - p.start)
            if self.dropped[p.robot]:  # dropped by an earlier fault of this same step
                self._done[k] = self._cancelled[k] = True
                continue
            self._hit[p.group, p.robot] = True
            self._fired[k] = True
            self._active[k] = True
            self._apply(p, True, ir)
            events.append(FaultEvent(time, self.names[p.robot], p.kind, "start",
                                     _detail(p.params)))
            if p.kind == "dropout":
                self._done[k] = True
        for k in np.flatnonzero(self._active & ~self._done & (self._end <= due_by)):
            p = self._plan[k]
            self._active[k], self._done[k] = False, True
            self._apply(p, False, ir)
            events.append(FaultEvent(time, self.names[p.robot], p.kind, "end", {}))
        self.log.extend(events)
        return events

    def _choose(self, p: _Planned, context: FaultContext | None) -> int | None:
        """The robot fault ``p`` hits now, or None while its trigger or passage waits."""
        if context is None:  # at reset: it waits for the first step, which has the state
            return None
        params = p.params
        if params.get("trigger", "time") == "swarm_best_near":
            gap = np.hypot(*(np.asarray(context.centre_best) - np.asarray(context.target)))
            if not gap <= float(params.get("trigger_distance", 0.5)):
                return None
        if p.robot >= 0:
            return p.robot
        free = ~self.dropped & ~self._hit[p.group]
        select = params.get("select", "random")
        if select == "passage":
            free &= context.passage_width(float(params.get("passage_width", 0.6)))
        if not free.any():
            return None
        if select == "swarm_best":
            score = np.asarray(context.self_best_value, dtype=float)
        else:  # nearest_target; among several in a passage, the nearest one too
            d = np.asarray(context.positions) - np.asarray(context.target)
            score = np.hypot(d[:, 0], d[:, 1])
        candidates = np.flatnonzero(free)
        return int(candidates[np.argmin(score[candidates])])

    def fail(self, robot: int, time: float, reason: str) -> FaultEvent:
        """Drop a robot out now (e.g. a real robot that stopped answering)."""
        self.dropped[robot] = True
        self.comm_down[robot] = True
        event = FaultEvent(time, self.names[robot], "dropout", "start", {"reason": reason})
        self.log.append(event)
        return event

    def _apply(self, p: _Planned, on: bool, ir: np.ndarray | None) -> None:
        i, params = p.robot, p.params
        if p.kind == "dropout":
            self.dropped[i] = True
            self.comm_down[i] = True
        elif p.kind == "comm_loss":
            if "packet_loss" in params:
                self.link_loss[i] = float(params["packet_loss"]) if on else 0.0
            else:
                self.comm_down[i] = on
        elif p.kind == "actuator":
            wheel = int(params.get("wheel", 1)) - 1
            self.current_scale[i, wheel] = float(params.get("factor", 0.0)) if on else 1.0
        elif p.kind == "sensor":
            sensors = [int(s) - 1 for s in _as_tuple(params.get("sensors", range(1, 10)))]
            mode = str(params.get("mode", "dead"))
            if mode == "dead":
                self.ir_dead[i, sensors] = on
            elif mode == "stuck":
                self.ir_stuck[i, sensors] = on
                held = ir[i, sensors] if (on and ir is not None) else np.nan
                self._stuck_values[i, sensors] = held
            else:
                self.ir_noise[i, sensors] = float(params.get("std", 0.05)) if on else 0.0
        elif p.kind == "localisation":
            speed = float(params.get("drift", 0.01)) if on else 0.0
            angle = float(params["angle"])
            self.drift_velocity[i] = speed * np.array([math.cos(angle), math.sin(angle)])

    def corrupt_ir(self, ir: np.ndarray, rng: np.random.Generator, max_range: float,
                   min_range: float) -> np.ndarray:
        """Apply the active sensor faults to the IR readings (N, 9), metres."""
        noisy, stuck, dead = self.ir_noise.any(), self.ir_stuck.any(), self.ir_dead.any()
        if not (noisy or stuck or dead):
            return ir
        out = ir
        if noisy:
            out = np.clip(out + self.ir_noise * rng.standard_normal(out.shape), min_range,
                          max_range)
        if stuck:
            unset = self.ir_stuck & np.isnan(self._stuck_values)
            self._stuck_values[unset] = out[unset]  # stuck before any reading: hold the first
            out = np.where(self.ir_stuck, self._stuck_values, out)
        if dead:
            out = np.where(self.ir_dead, max_range, out)
        return out

    @property
    def any_actuator_fault(self) -> bool:
        return bool(np.any(self.current_scale != 1.0))


def _waits(params: dict[str, Any]) -> bool:
    """Whether a fault of these params waits on the arena's state (a trigger or a choice)."""
    return (params.get("trigger", "time") != "time"
            or params.get("select", "random") != "random")


def _as_tuple(value: Any) -> tuple[Any, ...]:
    return tuple(value) if isinstance(value, (tuple, list, range)) else (value,)


def _detail(params: dict[str, Any]) -> dict[str, Any]:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in params.items()}
