# Controller gains, SI units (see the schema in ehfls_ros/core/controllers.py).
# Written by `ehfls tune` (docs/tuning.md): every controller tuned by the same procedure
# and budget (600 evaluations of 2 s random + step runs on the rig preset,
# tuning seed 1000). Table 2 mapping: docs/controllers.md.
pid_vf:
  kp: 2.4821641571648595e-07
  ki: 3.6530143605641917e-06
  kd: 7.47782295528867e-08
  derivative_cutoff: 100.0
  kvf: 27.609395696409248
  krf: 1.9902784400102745e-06
backstepping:
  k1: 44.25076543744657
  k2: 15.747493937931337
  k3: 522.6986417189772
  c2: 74621.84962242914
  c3: 31316.479535404404
  f1: 147.82367401261797
  f2: 5920.110593670569
  f3: 1045756224.2924585
  eps1: 50.0
  eps2: 5000.0
  eps3: 500000.0
  gamma2: 1.0e-10
  gamma4: 1.0e-06
  gamma5: 1.0e-12
  theta_low: 0.25
  theta_high: 4.0
  phi1: 0.01
  phi2: 50.0
  phi3: 150.0
  fuzzy_sets: 7
  fuzzy_weight_bound: 3.0
  fuzzy_leakage: 1.0
  blend_time: 0.1
abc:
  k1: 23.463230848402716
  k2: 58.3222953695497
  k3: 400.45265572821967
  c2: 77965.3267628962
  c3: 4079.6974053672693
  f1: 14.728729393198856
  f2: 2119806.46659727
  f3: 3882006552.4126377
  eps1: 50.0
  eps2: 5000.0
  eps3: 500000.0
  gamma2: 1.0e-06
  gamma4: 30261.480563116223
  gamma5: 1.356032561017496e-13
  theta_low: 0.25
  theta_high: 4.0
  phi1: 0.01
  phi2: 50.0
  phi3: 150.0
  fuzzy_sets: 7
  fuzzy_weight_bound: 3.0
  fuzzy_leakage: 1.0
  blend_time: 0.1
nafbc:
  k1: 26.92595002147308
  k2: 57.260639425197006
  k3: 399.2685156411598
  c2: 78793.88157377533
  c3: 1683.1500499933281
  f1: 18.898483447203628
  f2: 2696162.2408271483
  f3: 3887650418.380526
  eps1: 50.0
  eps2: 5000.0
  eps3: 500000.0
  gamma2: 1.0e-06
  gamma4: 30997.991854403
  gamma5: 1.5976063525111415e-13
  theta_low: 0.25
  theta_high: 4.0
  phi1: 0.0001163942773682361
  phi2: 0.1255370758037498
  phi3: 11.430634364486734
  fuzzy_sets: 7
  fuzzy_weight_bound: 3.0
  fuzzy_leakage: 1.0
  blend_time: 0.1
