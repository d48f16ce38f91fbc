"""Pictures an emulated Robotino serves: ``/cam0`` (its camera) and ``/sensorimage``.

A real Robotino answers ``GET /cam0`` with its camera's current frame (``image/jpeg``) and
``GET /sensorimage`` with a picture of its distance sensors and bumper (``image/png``; both
from the Robotino wiki's REST API page). Here the camera frame is a simple rendering of what
lies ahead of the robot in the arena: one ray per image column, cast with the sensors'
compiled kernel (:class:`~swarmsearch_env.sensors.LaserScanner`), and walls, obstacles and
other robots drawn as upright slabs of their heights, darker with distance, over a floor
and a background; no textures, no lighting. The sensor image is a top view of the robot,
its nine IR rays (green, red where they see something) and its bumper (red when pressed).

Pillow (a dependency of matplotlib) encodes the images.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass

import numpy as np

from ..sensors import ArenaGeometry, LaserScanner, LaserSpec, StaticGeometry

__all__ = ["CameraSpec", "Camera", "encode", "sensor_image"]

WALL_COLOUR = np.array([200.0, 200.0, 190.0])  # arena walls, light grey
OBSTACLE_COLOUR = np.array([70.0, 110.0, 180.0])  # obstacles, blue
ROBOT_COLOUR = np.array([220.0, 120.0, 40.0])  # other Robotinos, orange
FLOOR_COLOUR = np.array([120.0, 110.0, 95.0])
SKY_COLOUR = np.array([235.0, 235.0, 240.0])


@dataclass(frozen=True)
class CameraSpec:
    """The camera: image size, horizontal field of view, where it sits; heights drawn."""

    width: int = 320  # px
    height: int = 240  # px
    fov: float = math.radians(60.0)  # rad horizontal (a webcam's; unconfirmed)
    mount_x: float = 0.15  # m ahead of the robot's centre
    mount_height: float = 0.25  # m above the floor
    max_range: float = 10.0  # m; beyond: background
    wall_height: float = 0.5  # m of the arena walls (drawn)
    obstacle_height: float = 0.3  # m of the obstacles (drawn)
    robot_height: float = 0.21  # m of the other robots (drawn)
    quality: int = 80  # JPEG quality

    def __post_init__(self) -> None:
        if not (16 <= self.width <= 1920 and 16 <= self.height <= 1080):
            raise ValueError(f"camera image size must be 16..1920 x 16..1080 px, got "
                             f"{self.width} x {self.height}")
        if not 0.1 <= self.fov <= math.radians(170.0):
            raise ValueError(f"camera fov must be 0.1..2.97 rad, got {self.fov!r}")


class Camera:
    """The cameras of N robots in one arena (robot i is circle i of radius ``radii[i]``)."""

    def __init__(self, spec: CameraSpec, n_robots: int, geometry: StaticGeometry,
                 walls: StaticGeometry) -> None:
        """Set up the column rays of the N cameras.

        Args:
            spec: the camera's image size, field of view, mount and drawn heights.
            n_robots: N, the robots in the arena (each has a camera).
            geometry: everything static that the rays hit: the obstacles and the arena's
                walls.
            walls: the arena's walls alone (to tell an obstacle from a wall).
        """
        self.spec = spec
        w = spec.width
        # column c looks through its pixel centre: +fov/2 at the left edge, -fov/2 at the right
        focal = (w / 2.0) / math.tan(spec.fov / 2.0)
        self._offsets = np.arctan(((w - 1) / 2.0 - np.arange(w)) / focal)
        self._focal = focal
        laser = LaserSpec(angle_min=float(self._offsets[-1]), angle_max=float(self._offsets[0]),
                          resolution=float(self._offsets[0] - self._offsets[-1]) / max(w - 1, 1),
                          min_range=0.0, max_range=spec.max_range, noise_std=0.0,
                          mount_x=spec.mount_x)
        self._rays = LaserScanner(laser, n_robots)
        self._rays.angles = self._offsets.copy()  # the exact column angles (not evenly spaced)
        self._everything = ArenaGeometry.from_geometries([geometry])
        self._walls = ArenaGeometry.from_geometries([walls])
        self._first = np.array([0, n_robots])
        self.n = n_robots

    def frame(self, index: int, poses: np.ndarray, radii: np.ndarray) -> np.ndarray:
        """(height, width, 3) uint8 picture of what robot ``index`` sees.

        Args:
            index: the robot whose camera looks, 0..N-1.
            poses: (N, 3) x, y (m), phi (rad) of every robot, arena frame.
            radii: (N,) body radii, m (the other robots are drawn as circles of these).

        Returns:
            The RGB image, (spec.height, spec.width, 3) uint8.
        """
        spec = self.spec
        cast = self._rays.scan_arenas
        near = cast(poses, self._first, self._everything, radii)[index]
        no_robots = cast(poses, self._first, self._everything, np.zeros(self.n))[index]
        walls = cast(poses, self._first, self._walls, np.zeros(self.n))[index]
        colour = np.where((near < no_robots - 1e-9)[:, None], ROBOT_COLOUR,
                          np.where((no_robots < walls - 1e-9)[:, None], OBSTACLE_COLOUR,
                                   WALL_COLOUR))
        tall = np.where(near < no_robots - 1e-9, spec.robot_height,
                        np.where(no_robots < walls - 1e-9, spec.obstacle_height,
                                 spec.wall_height))
        seen = near < spec.max_range
        depth = np.maximum(near * np.cos(self._offsets), 1e-3)  # along the optical axis
        centre = (spec.height - 1) / 2.0
        top = centre - self._focal * (tall - spec.mount_height) / depth
        bottom = centre + self._focal * spec.mount_height / depth
        rows = np.arange(spec.height)[:, None]
        floor_shade = np.clip((rows - centre) / max(centre, 1.0), 0.0, 1.0)  # (H, 1)
        image = np.where((rows > centre)[:, :, None],
                         FLOOR_COLOUR * (0.6 + 0.4 * floor_shade)[:, :, None], SKY_COLOUR)
        image = np.broadcast_to(image, (spec.height, spec.width, 3)).copy()
        fade = np.clip(1.0 - near / spec.max_range, 0.25, 1.0)[:, None] * colour  # (W, 3)
        slab = seen[None, :] & (rows >= top[None, :]) & (rows <= bottom[None, :])
        image[slab] = np.broadcast_to(fade[None, :, :], image.shape)[slab]
        return image.astype(np.uint8)


def sensor_image(ir: np.ndarray, max_range: float, bumper: bool, spacing: float,
                 body_radius: float, size: int = 200) -> np.ndarray:
    """(size, size, 3) uint8 top view (forward up): body, the IR rays, the bumper ring.

    Args:
        ir: (9,) IR distances, m (sensor 1 forward, then counter-clockwise); a ray is red
            where it sees something (below ``max_range``), else green.
        max_range: the IR sensors' range, m.
        bumper: the bumper is pressed (the ring drawn red).
        spacing: angle between neighbouring IR sensors, rad.
        body_radius: the robot's radius, m.
        size: the picture's side, px.

    Returns:
        The RGB image, (size, size, 3) uint8.
    """
    span = body_radius + max_range + 0.05  # m from the centre to the picture's edge
    ahead = span - (np.arange(size) + 0.5) / size * 2.0 * span  # row 0 farthest ahead
    forward, left = ahead[:, None], ahead[None, :]  # column 0 farthest to the left
    r = np.hypot(forward, left)
    angle = np.arctan2(left, forward)
    image = np.full((size, size, 3), 255, dtype=np.uint8)
    ray_angle = np.arange(len(ir)) * spacing
    off = np.abs((angle[:, :, None] - ray_angle + np.pi) % (2 * np.pi) - np.pi)
    width = 1.5 * (2.0 * span / size) / np.maximum(r, 1e-6)  # 1.5 px either side
    on_ray = (off < width[:, :, None]) & (r[:, :, None] >= body_radius) & (
        r[:, :, None] <= body_radius + np.asarray(ir)[None, None, :])
    sees = np.asarray(ir) < max_range - 1e-9
    image[np.any(on_ray & ~sees, axis=2)] = (40, 170, 40)
    image[np.any(on_ray & sees, axis=2)] = (220, 30, 30)
    image[r < body_radius - 0.01] = (150, 150, 150)
    ring = np.abs(r - body_radius) < 0.01
    image[ring] = (220, 30, 30) if bumper else (60, 60, 60)
    return image


def encode(image: np.ndarray, kind: str, quality: int = 80) -> bytes:
    """The image as JPEG or PNG bytes (``kind`` "jpeg" or "png").

    Args:
        image: (H, W, 3) RGB image (converted to uint8).
        kind: "jpeg", or "png" (anything but "jpeg" gives PNG).
        quality: the JPEG quality (Pillow's scale; not used for PNG).

    Returns:
        The encoded file's bytes.
    """
    from PIL import Image

    buffer = io.BytesIO()
    picture = Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8), "RGB")
    if kind == "jpeg":
        picture.save(buffer, "JPEG", quality=int(quality))
    else:
        picture.save(buffer, "PNG")
    return buffer.getvalue()
