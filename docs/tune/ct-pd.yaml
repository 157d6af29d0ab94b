# smcd tune: seed 0, 20 generations, best objective 41.7474 (start gains 8133.08).
controller:
  estimator:
    disturbance_std: 0.008413442798549105
  law:
    surface: linear
    reaching: exponential
    switching: sgn
    joints:
    - name: joint1
      c1: 0.0
      c2: 2.8916190983677046
      a: 0.6
      k1: 0.0
      alpha1: 1.2
      k2: 2.8621320978984977
      alpha2: 0.5
    - name: joint2
      c1: 0.0
      c2: 3.299752776590197
      a: 0.6
      k1: 0.0
      alpha1: 1.2
      k2: 3.174215067763523
      alpha2: 0.5
