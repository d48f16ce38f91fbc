# Suite "hard": staggered walls with offset gaps.
# Two thin walls cross the arena, each with one 0.65 m gap at opposite ends (wall 1 east,
# wall 2 west); the lane between them is 0.74 m wide. The target is in the top east corner,
# above wall 2, whose gap is 2.4 m away at the west end: wall 2 is a local minimum of the
# distance, and from the lane the way leads 2.4 m away from the target before it turns back.
# (Earlier versions defeated every policy within 120 s, so the cell measured nothing: three
# walls; then two walls with 0.55 m gaps and a 0.54 m lane, 8.5 cm either side of a 0.37 m
# robot: at most 13 % success for every policy. With the wider lane and gaps, the trap the
# same, 30 seeds at 120 s: mechanical PSO, the random and Levy walks 63 %, classic PSO 37 %,
# the paper preset 0 %.)
name: hard-staggered
description: >-
  Staggered walls (suite "hard"): two walls across the arena with 0.65 m gaps at opposite
  ends and a 0.74 m lane between them; the target sits above the second wall far from its
  gap, so the path zig-zags and the second wall is a local minimum of the distance.
arena: {width: 3.0, height: 3.0}
field:
  kind: distance
  target: [0.9, 1.05]
target_radius: 0.2
robot_radius: 0.185
timing: {control_dt: 0.1, substeps: 5, max_time: 300.0}
comms: {mode: swarm, comm_range: .inf, packet_loss: 0.0, delay_steps: 0}
obstacles:
  - box: {center: [-0.325, -0.4], size: [2.35, 0.06], angle: 0.0}  # wall 1, gap at the east end
  - box: {center: [0.325, 0.4], size: [2.35, 0.06], angle: 0.0}    # wall 2, gap at the west end
robots:
  # below wall 1, facing up
  - {name: robot_1, pose: [-1.2, -1.25, 1.5708]}
  - {name: robot_2, pose: [-0.6, -1.25, 1.5708]}
  - {name: robot_3, pose: [0.0, -1.25, 1.5708]}
  - {name: robot_4, pose: [0.6, -1.25, 1.5708]}
  - {name: robot_5, pose: [1.2, -1.25, 1.5708]}
  - {name: robot_6, pose: [-0.9, -0.8, 1.5708]}
  - {name: robot_7, pose: [-0.3, -0.8, 1.5708]}
  - {name: robot_8, pose: [0.3, -0.8, 1.5708]}
