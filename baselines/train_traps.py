"""The learned policies ``ppo-shielded:traps-memory`` and ``ppo-shielded:boxes-memory``.

    PYTHONPATH=. python baselines/train_traps.py --seed 0 --out runs/traps-mem-0   # 42 min
    PYTHONPATH=. python baselines/train_traps.py --seed 0 --out runs/traps-mem-0 --resume
    PYTHONPATH=. python baselines/train_traps.py --scenario random --max-minutes 32 \
        --seed 1 --out runs/boxes-mem-1        # boxes-memory, the README's learned column

``--scenario random`` trains on random box layouts instead of trap layouts, the one
difference between the two models (docs/learned.md compares them).

Trap layouts (``--scenario traps``: pockets, U-traps, rooms, corridors, staggered walls,
clutter; never the hard suite's, and not the held-out range ``traps-heldout``), each with
a field drawn among exact distance, noisy distance, occluded light and decoy lights; 8
robots, 32 arenas of the batched VecEnv; the memory fields in the observation
(``--memory``); under mechanical PSO's avoidance layer (``--shield``). It starts by
imitating mechanical PSO's desired velocities (behaviour cloning, then two DAgger rounds
in which the network drives: ``--imitate``), lets the critic alone learn for 8 PPO
updates, then fine-tunes with PPO at a low learning rate for the rest of 42 minutes
(evaluations included), evaluating every 3 M agent-steps on held-out trap and box layouts
and keeping the best. Any option of ``swarmsearch train`` given here overrides these.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from swarmsearch_env.training import main as train_main

DEFAULTS = [
    "--algo", "ppo", "--scenario", "traps", "--layout-field", "mixed", "--n-robots", "8",
    "--shield", "--memory", "--imitate", "mechanical-pso", "--imitate-steps", "600000",
    "--imitate-rounds", "3", "--critic-warmup", "8", "--learning-rate", "1e-4",
    "--arenas", "32", "--max-time", "120", "--timesteps", "30000000", "--max-minutes", "42",
    "--eval-every", "3000000", "--eval-episodes", "16", "--eval-scenarios", "traps", "random",
    "--checkpoint-every", "1000000", "--reward-collision", "1.0", "--reward-energy", "0.003",
    "--threads", "1", "--out", "runs/traps-mem",
]


def main(argv: Sequence[str] | None = None) -> int:
    """Train with :data:`DEFAULTS`, overridden by ``argv``."""
    return train_main(DEFAULTS + list(sys.argv[1:] if argv is None else argv))


if __name__ == "__main__":
    sys.exit(main())
