"""smcd.control: pure math of the arm and the DPRL-MTSM law (no I/O, no clock).

model (M, C, G), dynamics (the N-joint interface, the closed form behind it), sliding
(surfaces, reaching laws, switching), law (eq 27, numpy), fast (the 2-DOF float twins for
the hot loop), observer (disturbance estimate), trajectory, disturbance, plant (RK4 with ZOH
torque), controller (one cycle), bounds.
"""
