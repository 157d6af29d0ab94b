# The 6-DOF UR5e of arm6.yaml at 1 kHz on three classical 1 Mbit/s CAN buses, two joints on
# each (about 57 % load per bus; one bus would carry about 150 %). Each bus has its own
# interface, channel and bit rate; the drives on different buses may share node ids (here
# 1 and 2 on every bus). `smcd check-config` prints each bus's load.
#
#   smcd check-config config/examples/arm6-buses.yaml
#   smcd demo --config config/examples/arm6-buses.yaml      # lockstep, against smcd sim
#   smcd sim --config config/examples/arm6-buses.yaml --json
#
# On hardware: interface socketcan and channels can0, can1, can2 (docs/protocol.md,
# "Several buses"). CAN FD on one bus instead: arm6-fd.yaml.
model:                          # the controller's nominal model
  kind: urdf
  urdf: ../models/ur5e.urdf     # relative to this file
  joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint,
           wrist_1_joint, wrist_2_joint, wrist_3_joint]
  g: 9.81
plant:                          # the true arm: the same model unless overridden here
  engine: mujoco                # the emulator's physics: MuJoCo (pip install 'smcd[mujoco]')
  mujoco:                       # on the MJCF of the same UR5e; smcd sim integrates the
    model: ../models/ur5e.xml   # URDF by Pinocchio with RK4 instead
    joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint,
             wrist_1_joint, wrist_2_joint, wrist_3_joint]
    integrator: RK4
  q0: [0.0, -1.5, 1.2, -1.2, -1.5, 0.0]
  dq0: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  friction:
    viscous: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    coulomb: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  disturbance:                  # about the same acceleration on every joint (the wrists are light)
    - {kind: sine, amplitude: [4.0, 4.0, 2.0, 0.2, 0.1, 0.01], omega: [2.0, 1.0, 1.5, 2.0, 1.0, 3.0],
       phase: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]}
  substep: 2.5e-4
controller:
  period: 1.0e-3                # 1 kHz: three 1 Mbit/s buses, each under 70 %
  compensation: observer
  estimator: {kind: kalman, disturbance_std: 0.002727, position_std: 1.7e-6}
  torque_limit: [150.0, 150.0, 150.0, 28.0, 28.0, 28.0]   # UR5e joint torque limits [N m]
  law:
    surface: mtsm
    reaching: dprl
    switching: sgn
    delta: 0.01
    # from `smcd tune --config config/examples/arm6.yaml --budget 6 --seed 0 -o ...`,
    # started from c1 0.05, c2 10, a 0.6, k1 5, alpha1 1.2, k2 10, alpha2 0.5 on every
    # joint and disturbance_std 0.015: objective 13.85 -> 5.28 (rounded to 4 digits here)
    joints:
      - {name: shoulder_pan, c1: 0.1554, c2: 29.64, a: 0.6195, k1: 47.34, alpha1: 1.3, k2: 13.73, alpha2: 0.83}
      - {name: shoulder_lift, c1: 0.08172, c2: 5.27, a: 0.6307, k1: 36.13, alpha1: 1.282, k2: 3.249, alpha2: 0.6921}
      - {name: elbow, c1: 0.03985, c2: 23.03, a: 0.5708, k1: 11.92, alpha1: 1.097, k2: 9.0, alpha2: 0.7244}
      - {name: wrist_1, c1: 0.101, c2: 10.8, a: 0.2988, k1: 6.131, alpha1: 1.166, k2: 13.82, alpha2: 0.7665}
      - {name: wrist_2, c1: 0.5366, c2: 20.51, a: 0.5567, k1: 0.7166, alpha1: 1.212, k2: 8.685, alpha2: 0.2929}
      - {name: wrist_3, c1: 0.02821, c2: 21.42, a: 0.8824, k1: 3.313, alpha1: 1.213, k2: 46.84, alpha2: 0.3891}
trajectory:                     # every joint moves: offset + one sine each
  kind: sines
  offsets: [0.0, -1.5, 1.2, -1.2, -1.5, 0.0]
  sines:
    - [{amplitude: 0.4, omega: 1.0}]
    - [{amplitude: 0.3, omega: 0.8}]
    - [{amplitude: 0.3, omega: 1.2}]
    - [{amplitude: 0.4, omega: 1.5}]
    - [{amplitude: 0.4, omega: 1.0}]
    - [{amplitude: 0.5, omega: 2.0}]
  q: [0.0, -1.5, 1.2, -1.2, -1.5, 0.0]
  start: [0.0, -1.5, 1.2, -1.2, -1.5, 0.0]
  goal: [0.0, -1.5, 1.2, -1.2, -1.5, 0.0]
sim:
  duration: 6.0
tune:                           # a smaller search than the paper arm's: one run per candidate
  disturbances: 1
  duration: 4.0
  popsize: 8
  settle_after: 1.5
bus:                            # the first bus: shoulder pan and lift
  name: arm0
  channel: can0
  joints:
    - {node_id: 1}
    - {node_id: 2}
    - {node_id: 1, bus: arm1}   # elbow, wrist 1
    - {node_id: 2, bus: arm1}
    - {node_id: 1, bus: arm2}   # wrist 2, wrist 3
    - {node_id: 2, bus: arm2}
buses:                          # the same transport as `bus`, each its own channel
  - {name: arm1, channel: can1}
  - {name: arm2, channel: can2}
daemon:
  position_min: [-6.28, -6.28, -3.14, -6.28, -6.28, -6.28]   # UR5e joint ranges [rad]
  position_max: [6.28, 6.28, 3.14, 6.28, 6.28, 6.28]
  velocity_max: [3.14, 3.14, 3.14, 3.14, 3.14, 3.14]          # 180 deg/s
emulator:
  sim_sensor: true              # smcd sim models the encoders and the frames' rounding too
  torque_limit: [150.0, 150.0, 150.0, 28.0, 28.0, 28.0]
  damping: [5.0, 5.0, 5.0, 1.0, 1.0, 1.0]
