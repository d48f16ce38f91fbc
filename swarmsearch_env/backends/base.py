"""What the env needs of one robot, simulated or real: a command in, a reading out, a fault flag.

Frames: ``pose`` is in the arena frame (x right, y up, origin at the arena's
centre); ``velocity`` and commands are in the robot's body frame (x forward,
y left), as the Robotino's omnidrive command and odometry use them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["RobotBackend", "RobotReading"]


@dataclass(frozen=True)
class RobotReading:
    """The latest measurement of one robot."""

    pose: np.ndarray  # (3,) x, y (m), phi (rad): arena frame
    velocity: np.ndarray  # (3,) vx, vy (m/s), omega (rad/s): body frame
    ir: np.ndarray  # (9,) IR distances, m (sensor 1 forward, then counter-clockwise)
    bumper: bool  # the bumper strip is pressed
    stamp: float  # time.monotonic() when the pose arrived
    seq: int  # sequence number of the pose; -1 before the first one
    age: float  # s since the pose arrived (as of the reading() call)


@runtime_checkable
class RobotBackend(Protocol):
    """One robot of the swarm as the env drives it."""

    def command(self, vx: float, vy: float, omega: float) -> None:
        """Set the omnidrive command: body frame, m/s and rad/s.

        Args:
            vx: forward speed, m/s.
            vy: leftward speed, m/s.
            omega: turn rate, rad/s (counter-clockwise).
        """

    def reading(self) -> RobotReading:
        """The latest measurement."""

    @property
    def failed(self) -> bool:
        """True once the robot is lost for good (it then leaves the swarm)."""
