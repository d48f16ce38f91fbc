"""Robot backends: the Robotino REST client, the real-robot proxy and the Robotino emulator.

- :mod:`.base`: the :class:`RobotBackend` protocol and :class:`RobotReading`;
- :mod:`.rest`: :class:`RobotinoClient`, a keep-alive client of the REST interface;
- :mod:`.proxy`: :class:`RealRobotProxy`, one real robot's stand-in in the swarm;
- :mod:`.emulator`: :class:`Emulator`, emulated Robotinos served over HTTP
  (``python -m swarmsearch_env.backends.emulator --help``).
"""

from typing import TYPE_CHECKING, Any

from .base import RobotBackend, RobotReading
from .proxy import ProxyReading, RealRobotProxy, compose_pose
from .rest import (
    LocalisationPose,
    MalformedReply,
    Odometry,
    PowerState,
    RequestRejected,
    RobotinoClient,
    RobotinoError,
    RobotUnreachable,
)

if TYPE_CHECKING:
    from .emulator import (
        EmulatedFleet,
        Emulator,
        EmulatorConfig,
        EmulatorProcess,
        Faults,
        OdometryNoise,
        run_emulator,
    )

# The emulator is imported on first use, so that ``python -m swarmsearch_env.backends.emulator``
# does not find it imported already (runpy warns about that).
_EMULATOR_NAMES = (
    "EmulatedFleet", "Emulator", "EmulatorConfig", "EmulatorProcess", "Faults", "OdometryNoise",
    "run_emulator",
)


def __getattr__(name: str) -> Any:
    if name in _EMULATOR_NAMES:
        from . import emulator

        return getattr(emulator, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "EmulatedFleet",
    "Emulator",
    "EmulatorConfig",
    "EmulatorProcess",
    "Faults",
    "LocalisationPose",
    "MalformedReply",
    "OdometryNoise",
    "Odometry",
    "PowerState",
    "ProxyReading",
    "RealRobotProxy",
    "RequestRejected",
    "RobotBackend",
    "RobotReading",
    "RobotUnreachable",
    "RobotinoClient",
    "RobotinoError",
    "compose_pose",
    "run_emulator",
]
