# Study "faults", part 4: the shipped learned policy (the rl extra) beside mechanical PSO, half
# the swarm dropping out during the search (as part 1). Skipped without the rl extra.
name: faults-learned
grid:
  scenario: [paper-arena, hard-corridor, hard-room, hard-pocket, hard-u-trap]
  policy: ["ppo-shielded:boxes-memory"]
  fault_kind: [dropout]
  fault_fraction: [0.0, 0.5]
seeds: 30
max_time: 120.0
layout: scenario
fault_timing: search
fault_window: [0.1, 0.5]
