# Study "faults", part 3: the paper's own fault experiment (Sec. 4.2): four robots, robot 4
# losing its link at 100 s (the scenario's fault); mechanical PSO as the paper states it
# (preset "paper", 0.05 m/s) and the package's own, 600 s.
name: faults-sec42
grid:
  scenario: [paper-interaction-4]
  policy: ["mechanical-pso@paper", mechanical-pso]
  fault_fraction: [0.0]
seeds: 30
max_time: 600.0
layout: scenario
