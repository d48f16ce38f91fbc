# Tang & Eberhard 2013, Sec. 4.2, Figs. 11-14: real-simulated interaction and fault tolerance.
# In the paper robots 1 and 3 are real and 2 and 4 simulated; here all are simulated
# (kind: sim) so that the scenario runs anywhere. Robot 4 loses its wireless link after
# about 100 s and stops; robot 1 must pass it and the narrow channel below the target.
name: paper-interaction-4
description: >-
  Real-simulated interaction and fault tolerance (Tang & Eberhard 2013, Sec. 4.2,
  Figs. 11-14): the paper's arena with four robots; robot_4 drops out for good at
  t = 100 s and becomes a static obstacle that robot_1 has to get past near the left
  box and the narrow channel below the target. Robots 1 and 3 were real in the paper;
  all four are simulated here.
arena: {width: 3.0, height: 3.0}
field:
  kind: distance
  target: [-0.5, 0.45]
target_radius: 0.2
robot_radius: 0.185
timing: {control_dt: 0.1, substeps: 5, max_time: 300.0}
# the evaluation centre forgets a robot that stops reporting: "after the failure of robot 4,
# only three robots remain as 'particle swarm'" (Sec. 4.2); see docs/faults.md
comms: {mode: swarm, comm_range: .inf, packet_loss: 0.0, delay_steps: 0, failed_bests: drop}
obstacles:
  - box: {center: [-1.05, -0.25], size: [0.5, 0.5], angle: 0.0}  # O1 channel west
  - box: {center: [0.05, -0.25], size: [0.5, 0.5], angle: 0.0}   # O2 channel east
  - box: {center: [-1.0, 0.85], size: [0.3, 0.5], angle: 0.0}    # O3 left box
  - box: {center: [0.75, 0.65], size: [0.5, 0.4], angle: 0.0}    # O4
  - box: {center: [0.85, -1.0], size: [0.4, 0.3], angle: 0.0}    # O5
robots:
  - {name: robot_1, pose: [-0.5, -1.15, 1.5708]}  # bottom centre-left, below the channel (real in the paper)
  - {name: robot_2, pose: [0.6, -0.45, 2.3562]}   # right of O2
  - {name: robot_3, pose: [1.1, 1.15, -2.3562]}   # top right (real in the paper)
  - {name: robot_4, pose: [-1.2, -1.1, 1.5708]}   # bottom left, fails at t = 100 s
faults:
  - {kind: dropout, robot: robot_4, time: 100.0}
