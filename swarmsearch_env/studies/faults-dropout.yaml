# Study "faults", part 1: robots dropping out during the search, at random and adversarially.
# The hard scenarios where a failed robot matters (it stays where it stopped, an obstacle the
# others must get past) and the paper arena; 0-75 % of the swarm dropping out at times drawn in
# the first half of the cell's fault-free median search time, so that they fail while the
# search is on. "dropout:swarm_best" takes, each time, the robot whose own best is the swarm's.
#   swarmsearch study faults --out runs/study-faults
name: faults-dropout
grid:
  scenario: [paper-arena, hard-corridor, hard-room, hard-pocket, hard-u-trap]
  policy: [mechanical-pso, classic-pso, random-walk, levy-walk]
  fault_kind: [dropout, "dropout:swarm_best"]
  fault_fraction: [0.0, 0.25, 0.5, 0.75]
seeds: 30
max_time: 120.0
layout: scenario
fault_timing: search
fault_window: [0.1, 0.5]   # fractions of the cell's fault-free median search time
