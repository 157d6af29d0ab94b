# The baseline a user would pick instead of DPRL-MTSM: computed-torque PD,
#   tau = M (qd'' + Kd e' + Kp e) + C q' + G - p_hat,
# with the same model, state estimator, observer and saturation. It is the `linear`
# surface s = e' + c2 e with the `exponential` reaching law R = k1 sgn(s) + k2 s at k1 = 0:
# Kd = c2 + k2, Kp = c2 k2. c2 = k2 = 10 rad/s: a critically damped error at 10 rad/s
# (Kp = 100 1/s^2, Kd = 20 1/s), a tenth of the observer's bandwidth (docs/control.md).
controller:
  law:
    surface: linear
    reaching: exponential
    switching: sgn
    joints:
      - {name: joint1, c1: 0.0, c2: 10.0, k1: 0.0, k2: 10.0}
      - {name: joint2, c1: 0.0, c2: 10.0, k1: 0.0, k2: 10.0}
