# smcd tune: seed 0, 20 generations, best objective 15.9875 (paper gains 35.5466).
controller:
  estimator:
    disturbance_std: 0.0054291278443134566
  law:
    surface: mtsm
    reaching: dprl
    switching: sgn
    joints:
    - name: joint1
      c1: 0.013407805900579866
      c2: 3.637874399085213
      a: 0.43662407418786564
      k1: 0.7502909022618073
      alpha1: 1.0377904717177318
      k2: 3.24938072419309
      alpha2: 0.34832932822679474
    - name: joint2
      c1: 0.1028548126022492
      c2: 3.3442641333418304
      a: 0.6760270455664357
      k1: 0.06095217247717692
      alpha1: 1.4954094757249694
      k2: 5.493767606510518
      alpha2: 0.5445481168343118
