# Fault tolerance of the swarm search: mechanical vs classic PSO, 8 and 16 robots, 0-75 %
# of the swarm dropping out during the search (times drawn in the first half of each cell's
# fault-free median search time). The whole study: swarmsearch study faults.
#   swarmsearch sweep examples/sweeps/fault_tolerance.yaml --report runs/fault_tolerance
#   swarmsearch sweep examples/sweeps/fault_tolerance.yaml --backend ray   # same rows, on Ray
# Kill it at any time and run it again: it runs only the missing episodes.
name: fault-tolerance
grid:
  scenario: [paper-arena]
  n_robots: [8, 16]
  policy: [mechanical-pso, classic-pso]
  fault_kind: [dropout]
  fault_fraction: [0.0, 0.25, 0.5, 0.75]
seeds: 50                 # per cell: seeds 0..49
max_time: 300.0           # s
layout: per_seed          # random start poses per seed (>= 1 m from the target)
fault_timing: search      # fault_window in fractions of the fault-free median search time
fault_window: [0.1, 0.5]  # dropout times uniform in it
policy_params:
  mechanical-pso: {}
  classic-pso: {}
out: ../../runs/fault_tolerance.jsonl
