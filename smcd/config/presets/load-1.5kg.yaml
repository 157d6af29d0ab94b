# Table 1, 1.5 kg load (M_e = 2.5 kg), plant and nominal model alike, with the paper's own
# gains for that load (how the OCR of Table 1 was read: docs/control.md).
model:
  load: 1.5
controller:
  law:
    joints:
      - {name: joint1, c1: 0.05, c2: 2.8, a: 0.6, k1: 1.0, alpha1: 1.2, k2: 1.5, alpha2: 0.5}
      - {name: joint2, c1: 0.04, c2: 2.8, a: 0.6, k1: 1.0, alpha1: 1.2, k2: 1.5, alpha2: 0.5}
