# Tang & Eberhard 2013, Sec. 4.3, Figs. 15-16: a swarm of eight mixed robots.
# In the paper robots 1-4 are real and 5-8 simulated; here all are simulated (kind: sim).
# Start poses spread over the whole arena as in Fig. 15(a), all >= 0.85 m from the target.
name: paper-mixed-8
description: >-
  Cooperative search by a mixed swarm of eight robots (Tang & Eberhard 2013, Sec. 4.3,
  Figs. 15-16): the paper's arena, robots spread over the arena at least 0.85 m from the
  target. Robots 1-4 were real and 5-8 simulated in the paper; all are simulated here.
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
  - {name: robot_1, pose: [-1.25, -1.25, 0.7854]}   # bottom left corner
  - {name: robot_2, pose: [-0.3, -1.15, 1.5708]}    # bottom centre
  - {name: robot_3, pose: [0.6, -0.45, 2.3562]}     # centre right, between O2 and O5
  - {name: robot_4, pose: [1.25, -1.3, 2.3562]}     # bottom right corner
  - {name: robot_5, pose: [1.25, 0.1, 3.1416]}      # right middle
  - {name: robot_6, pose: [1.2, 1.2, -2.3562]}      # top right corner
  - {name: robot_7, pose: [0.3, 1.2, -1.5708]}      # top centre
  # top left, right of the left box, 1.5 cm off the top wall. Not above the box: that corner is
  # a 0.40 m slot whose 1.5 cm clearances lie under the IR sensors' 4 cm minimum range (a robot
  # there cannot see its way out), and the corner west of the box is narrower than a robot
  - {name: robot_8, pose: [-0.62, 1.3, -1.5708]}
