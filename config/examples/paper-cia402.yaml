# The paper's two-link arm driven by CiA 402 servo drives in cyclic synchronous torque
# (docs/protocol.md, "CiA 402"), EPOS4-class: each joint a motor with a 4096-increment
# encoder (1024 lines, quadrature) and 0.5 N m rated torque behind a 100:1 gearhead, node
# ids 1 and 2 on one 1 Mbit/s bus, the daemon as CANopen master (node id 127).
#
#   smcd sim  --config config/examples/paper-cia402.yaml
#   smcd demo --config config/examples/paper-cia402.yaml   # lockstep: tracks as sim does
#
# At start the daemon configures each drive by SDO (mode 10, 0x1006, heartbeats, PDO
# mapping) and checks 0x608F / 0x6091 / 0x6076 against the values below. Torque goes out in
# per mille of 0x6076 (0.5 mN m at the motor, 0.05 N m at the joint); 0x6071's INTEGER16
# carries ±1638 N m, so the torque limits fit. One increment is 2 pi / 409600 = 1.5e-5 rad of
# joint; `emulator.sim_sensor` makes `smcd sim` measure through the emulator's encoder model
# and the drive's rounding to whole increments (and increments per second).
#
# Bus load at 1 kHz: SYNC, two RPDO1 (4 bytes), two TPDO1 (8) and two TPDO2 (statusword, 2)
# are 66.7 % of 1 Mbit/s with the heartbeats (`smcd check-config`); with torque actual mapped into TPDO2
# (`torque_actual: true`, the default) it would be 70.7 %, above the 70 % limit.
bus:
  profile: cia402
  cia402:
    encoder_increments: 4096
    rated_torque_mnm: 500
    torque_actual: false
  joints:
    - {node_id: 1, gear_ratio: 100.0}
    - {node_id: 2, gear_ratio: 100.0}
controller:
  torque_limit: [300.0, 150.0]
emulator:
  sim_sensor: true
