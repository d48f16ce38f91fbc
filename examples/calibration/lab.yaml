# An empty 4 m x 4 m lab with one robot, for swarmsearch calibrate against the emulator.
name: lab
arena: {width: 4.0, height: 4.0}
robots:
  - {name: robot_1, pose: [0.0, 0.0, 0.0]}
