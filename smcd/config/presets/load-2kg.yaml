# Table 1, 2 kg load (M_e = 3 kg): the paper's main run, gains of eq (31).
model:
  load: 2.0
controller:
  law:
    joints:
      - {name: joint1, c1: 0.05, c2: 3.0, a: 0.6, k1: 1.0, alpha1: 1.2, k2: 1.5, alpha2: 0.5}
      - {name: joint2, c1: 0.06, c2: 3.0, a: 0.6, k1: 1.0, alpha1: 1.2, k2: 1.5, alpha2: 0.5}
