"""Frames of a running search: arena, obstacles, robots with heading and IR rays, target, trails.

Drawn with Pillow (a matplotlib dependency) straight into an RGB array, fast
enough to record a video of every step without a display. ``human`` mode shows
the same frames in a matplotlib window.

Each robot has the colour it has in the figures (matplotlib's tab10 cycle, robot
i in colour i mod 10) and its number beside it; a robot that dropped out is grey
inside its colour's ring, a real robot has a black ring. A strip above the arena
holds the time and, for a video, its playback speed (:func:`caption`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from .scenario import Scenario

if TYPE_CHECKING:
    from .core import SwarmCore

BACKGROUND = (250, 250, 247)
WALL = (60, 60, 60)
OBSTACLE = (120, 110, 100)
TARGET = (220, 30, 30)
# matplotlib's tab10, the colour cycle of the figures (plots.py): robot i is colour i % 10
ROBOT_COLORS = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
                (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207))
REAL_RING = (0, 0, 0)  # a robot fed by a real Robotino
FAILED = (70, 70, 70)  # a robot that dropped out, inside a ring of its colour
IR_RAY = (40, 160, 220)
TEXT = (20, 20, 20)
TRAIL_ALPHA = 110
MARGIN = 12  # px around the arena


def robot_color(i: int) -> tuple[int, int, int]:
    """Robot ``i``'s colour (0-based), the same as in the figures."""
    return ROBOT_COLORS[i % len(ROBOT_COLORS)]


@functools.lru_cache(maxsize=8)
def _font(size: int) -> Any:
    """Pillow's own scalable font (Pillow >= 10.1), at ``size`` px."""
    return ImageFont.load_default(size=size)


def header_height(size: int) -> int:
    """Pixels of the strip above the arena (and its margin), for the time and the speed."""
    return max(14, size // 24)


def _strip_text(image: Image.Image, text: str, x: float, right: bool = False,
                centre: bool = False, margin: int = MARGIN) -> None:
    """``text`` in the strip above the arena: from ``x``, ending at it, or centred on it."""
    draw = ImageDraw.Draw(image)
    strip = header_height(image.width) + margin
    font = _font(max(9, header_height(image.width) - 4))
    anchor = ("r" if right else "m" if centre else "l") + "m"
    draw.text((x, strip / 2 + 1), text, fill=TEXT, font=font, anchor=anchor)


def caption(frame: np.ndarray, text: str) -> np.ndarray:
    """``frame`` with ``text`` at the right of the strip above the arena ("5x real time")."""
    image = Image.fromarray(np.asarray(frame, dtype=np.uint8))
    _strip_text(image, text, image.width - MARGIN, right=True)
    return np.asarray(image, dtype=np.uint8)


def _darker(color: tuple[int, int, int]) -> tuple[int, int, int]:
    return tuple(int(c * 0.7) for c in color)  # type: ignore[return-value]


@dataclass(frozen=True)
class ArenaSnapshot:
    """What a frame shows of one arena: its layout, robots, IR readings, target and time."""

    scenario: Scenario
    names: list[str]
    poses: np.ndarray  # (N, 3) arena frame
    body_radius: np.ndarray  # (N,) m
    trail: Any  # (T, N, 3) recent poses, oldest first
    failed: np.ndarray  # (N,) bool, dropped out
    target: np.ndarray  # (2,)
    ir: np.ndarray  # (N, 9) the last IR distances, m
    ir_offsets: np.ndarray  # (9,) the sensors' angles in the body frame
    ir_range: float  # m, what "nothing seen" reads
    time: float  # s

    @property
    def n_robots(self) -> int:
        return len(self.names)

    @classmethod
    def of(cls, core: SwarmCore, a: int = 0, trail: Any = None) -> ArenaSnapshot:
        """Arena ``a`` of ``core`` now; ``trail`` its recent poses (default: none)."""
        rows = slice(int(core.world.arena_first[a]), int(core.world.arena_first[a + 1]))
        poses = core.world.poses[rows].copy()
        return cls(scenario=core.scenarios[a], names=list(core.names), poses=poses,
                   body_radius=core.world.body_radius[rows], trail=(
                       [poses] if trail is None or len(trail) == 0 else trail),
                   failed=core.dropped[a].copy(), target=core.fields[a].target,
                   ir=core.last_ir[a], ir_offsets=core.ir.offsets,
                   ir_range=core.ir_spec.max_range,
                   time=float(core.steps[a] * core.control_dt))


class Renderer:
    """Turns the env's state into H x W x 3 uint8 frames."""

    def __init__(self, scenario: Scenario, size: int = 480, margin: int = MARGIN) -> None:
        self.size = int(size)
        self.margin = margin
        self.header = header_height(self.size)
        xmin, xmax, ymin, ymax = scenario.arena.bounds()
        self.bounds = (xmin, xmax, ymin, ymax)
        self.scale = (self.size - 2 * margin - self.header) / max(xmax - xmin, ymax - ymin)
        # the arena centred below the strip
        self.origin = (margin + (self.size - 2 * margin - (xmax - xmin) * self.scale) / 2,
                       margin + self.header)
        self.font = _font(max(9, self.header - 4))
        self.scenario = scenario
        corners = self.to_px(np.array([[xmin, ymax], [xmax, ymin]]))
        self._inner = (corners[0] + 3, corners[1] - 3)  # inside the walls
        self._obstacle_boxes = []
        for obstacle in scenario.obstacles:
            pts = self.to_px(np.asarray(obstacle.vertices()))
            self._obstacle_boxes.append((*pts.min(axis=0), *pts.max(axis=0)))
        self._background = self._draw_static()
        # px boxes (x0, y0, x1, y1) of the robots' numbers and bodies in the last frame
        self.label_boxes: list[tuple[float, ...]] = []
        self.body_boxes: list[tuple[float, ...]] = []
        self._figure: Any = None

    def to_px(self, xy: np.ndarray) -> np.ndarray:
        """Arena metres (..., 2) -> pixel coordinates (y down)."""
        xmin, _, _, ymax = self.bounds
        xy = np.asarray(xy, dtype=float)
        px = np.empty_like(xy)
        px[..., 0] = self.origin[0] + (xy[..., 0] - xmin) * self.scale
        px[..., 1] = self.origin[1] + (ymax - xy[..., 1]) * self.scale
        return px

    def _draw_static(self) -> Image.Image:
        image = Image.new("RGB", (self.size, self.size), BACKGROUND)
        draw = ImageDraw.Draw(image)
        xmin, xmax, ymin, ymax = self.bounds
        corners = self.to_px(np.array([[xmin, ymax], [xmax, ymin]]))
        draw.rectangle([tuple(corners[0]), tuple(corners[1])], outline=WALL, width=3)
        for obstacle in self.scenario.obstacles:
            pts = [tuple(p) for p in self.to_px(np.asarray(obstacle.vertices()))]
            draw.polygon(pts, fill=OBSTACLE, outline=WALL)
        return image

    def draw(self, env: ArenaSnapshot) -> np.ndarray:
        """One frame (H, W, 3) uint8 of one arena as ``env`` (an :class:`ArenaSnapshot`) has it."""
        image = self._background.copy()
        overlay = Image.new("RGBA", image.size, (0, 0, 0, 0))
        odraw = ImageDraw.Draw(overlay)
        poses = env.poses
        trail = np.asarray(env.trail[-600:])[:, :, :2]  # last minute of motion
        kinds = [r.kind for r in env.scenario.robots]
        failed = env.failed
        for i in range(env.n_robots):
            pts = [tuple(p) for p in self.to_px(trail[:, i])]
            if len(pts) > 1:
                odraw.line(pts, fill=robot_color(i) + (TRAIL_ALPHA,), width=2)
        image.paste(overlay, (0, 0), overlay)
        draw = ImageDraw.Draw(image)

        # target: a pentagon, as in the paper's figures
        t = env.target
        radius = 0.06
        star = [t + radius * np.array([math.cos(a), math.sin(a)])
                for a in np.pi / 2 + np.arange(5) * 2 * np.pi / 5]
        draw.polygon([tuple(p) for p in self.to_px(np.array(star))], fill=TARGET)
        ring = self.to_px(np.array([t - env.scenario.target_radius,
                                    t + env.scenario.target_radius]))
        draw.ellipse([ring[0, 0], ring[1, 1], ring[1, 0], ring[0, 1]], outline=TARGET, width=1)

        # IR rays: from the body surface to the measured distance
        ir = env.ir
        offsets = env.ir_offsets
        for i in range(env.n_robots):
            x, y, phi = poses[i]
            r = env.body_radius[i]
            ang = phi + offsets
            d = np.stack([np.cos(ang), np.sin(ang)], axis=1)
            start = np.array([x, y]) + r * d
            end = start + ir[i][:, None] * d
            for a, b, dist in zip(self.to_px(start), self.to_px(end), ir[i], strict=True):
                if dist < env.ir_range - 1e-6:
                    draw.line([tuple(a), tuple(b)], fill=IR_RAY, width=1)

        bodies = []
        for i in range(env.n_robots):
            x, y, phi = poses[i]
            r = env.body_radius[i]
            box = self.to_px(np.array([[x - r, y + r], [x + r, y - r]]))
            bodies.append((*box[0], *box[1]))
            color = robot_color(i)
            if kinds[i] == "real":
                draw.ellipse([tuple(box[0] - 3), tuple(box[1] + 3)], fill=REAL_RING)
            if failed[i]:
                draw.ellipse([tuple(box[0]), tuple(box[1])], fill=FAILED, outline=color,
                             width=3)
            else:
                draw.ellipse([tuple(box[0]), tuple(box[1])], fill=color, outline=(30, 30, 30))
            tip = self.to_px(np.array([[x, y], [x + r * math.cos(phi), y + r * math.sin(phi)]]))
            draw.line([tuple(tip[0]), tuple(tip[1])], fill=(255, 255, 255), width=2)
        self.body_boxes = list(bodies)
        taken = bodies + self._obstacle_boxes  # labels avoid bodies, obstacles, other labels
        self.label_boxes = []
        for i in range(env.n_robots):
            label = env.names[i].split("_")[-1]
            box = self._label_box(draw, label, bodies[i], taken)
            draw.text((box[0], box[1]), label, fill=_darker(robot_color(i)), font=self.font,
                      anchor="lt")
            taken.append(box)
            self.label_boxes.append(box)
        _strip_text(image, f"t = {env.time:.1f} s", self.origin[0], margin=self.margin)
        keys = (["black ring: real robot"] if "real" in kinds else []) + (
            ["grey: dropped out"] if failed.any() else [])
        if keys:
            _strip_text(image, ", ".join(keys), self.size / 2, centre=True, margin=self.margin)
        return np.asarray(image, dtype=np.uint8)

    def _label_box(self, draw: ImageDraw.ImageDraw, label: str,
                   body: tuple[float, float, float, float],
                   taken: list[tuple[float, float, float, float]]) -> tuple[float, ...]:
        """Where a robot's number goes (a box): beside its body, inside the walls, and on
        nothing ``taken`` if it can; else inside the walls, overlapping."""
        left, top, right, bottom = draw.textbbox((0, 0), label, font=self.font, anchor="lt")
        w, h = right - left, bottom - top
        x0, y0, x1, y1 = body
        gap = 2
        corners = [(x1 + gap, y0 - h), (x0 - gap - w, y0 - h), (x1 + gap, y1),
                   (x0 - gap - w, y1), ((x0 + x1 - w) / 2, y0 - h - gap),
                   ((x0 + x1 - w) / 2, y1 + gap), (x1 + gap, (y0 + y1 - h) / 2),
                   (x0 - gap - w, (y0 + y1 - h) / 2)]
        lo, hi = self._inner

        def inside(x: float, y: float) -> bool:
            return lo[0] <= x and x + w <= hi[0] and lo[1] <= y and y + h <= hi[1]

        def free(x: float, y: float) -> bool:
            return not any(bx0 < x + w and x < bx1 and by0 < y + h and y < by1
                           for bx0, by0, bx1, by1 in taken)

        x, y = next((c for c in corners if inside(*c) and free(*c)),
                    next((c for c in corners if inside(*c)), corners[0]))
        x = min(max(x, lo[0]), hi[0] - w)  # clamped inside the walls
        y = min(max(y, lo[1]), hi[1] - h)
        return (x, y, x + w, y + h)

    def show(self, frame: np.ndarray, pause: float) -> None:
        import matplotlib.pyplot as plt

        if self._figure is None:
            self._figure = plt.figure("swarmsearch")
            self._image = plt.imshow(frame)
            plt.axis("off")
        else:
            self._image.set_data(frame)
        plt.pause(pause)

    def close(self) -> None:
        if self._figure is not None:
            import matplotlib.pyplot as plt

            plt.close(self._figure)
            self._figure = None
