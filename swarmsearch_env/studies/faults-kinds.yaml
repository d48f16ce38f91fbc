# Study "faults", part 2: the other faults a real swarm meets, half the swarm hit, during the
# search (as part 1): a robot stopping in a passage (the free width through it under 0.6 m),
# radios down for good, a dead wheel motor, a position estimate drifting at 2 cm/s.
name: faults-kinds
grid:
  scenario: [paper-arena, hard-corridor, hard-room, hard-pocket, hard-u-trap]
  policy: [mechanical-pso, classic-pso, random-walk, levy-walk]
  fault_kind: ["dropout:passage", comm_loss, actuator, localisation]
  fault_fraction: [0.0, 0.5]
seeds: 30
max_time: 120.0
layout: scenario
fault_timing: search
fault_window: [0.1, 0.5]
fault_params:
  actuator: {wheel: 1, factor: 0.0}
  localisation: {drift: 0.02}
