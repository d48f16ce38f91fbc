# A drive unlike the simulated default (robotino2), to calibrate against:
# swarmsearch emulate --scenario examples/calibration/lab.yaml --robots robot_1 --base-port 8081 --lockstep --params examples/calibration/hidden.yaml
mass: 14.3                 # kg, default 11 (+30 %)
viscous_friction: 1.725e-5 # N m s/rad, default 2.3e-5 (-25 %)
coulomb_friction: 9.375e-3 # N m, default 7.5e-3 (+25 %)
speed_kp: 0.45             # V s/rad, default 0.6 (-25 %)
speed_ki: 7.5              # V/rad, default 6 (+25 %)
drive_delay: 0.15          # s, default 0
