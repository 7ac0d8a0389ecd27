# Controller gains, SI units (see the schema in ehfls_ros/core/controllers.py).
# Written by `ehfls tune` (docs/tuning.md): every controller tuned by the same procedure
# and budget (600 evaluations of 2 s random + step runs on the rig preset,
# tuning seed 1000). Table 2 mapping: docs/controllers.md.
pid_vf:
  kp: 2.252830050159518e-07
  ki: 3.633536416239302e-06
  kd: 7.619222139662752e-08
  derivative_cutoff: 100.0
  kvf: 27.620191229451734
  krf: 1.9845402690453307e-06
backstepping:
  k1: 28.780948457885984
  k2: 31.19099402930148
  k3: 509.12002379331153
  c2: 74172.08814138292
  c3: 33115.319667819625
  f1: 25.260765602014658
  f2: 9179.300890718649
  f3: 1259605063.9896226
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
  k1: 11.928986668936
  k2: 38.965879058572106
  k3: 394.4675165589199
  c2: 70535.37276282234
  c3: 29898.920824172877
  f1: 22.82463430824343
  f2: 2290498.8546770057
  f3: 4241196880.373204
  eps1: 50.0
  eps2: 5000.0
  eps3: 500000.0
  gamma2: 4.77813753228033e-07
  gamma4: 18338.112253580293
  gamma5: 1.1454408918968407e-13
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
  k1: 405.9161544566899
  k2: 50.04017349652892
  k3: 123.69424310951368
  c2: 252.69680990430254
  c3: 62787.35831287323
  f1: 3.7745926007649926
  f2: 406374.167296016
  f3: 295738952.64101875
  eps1: 50.0
  eps2: 5000.0
  eps3: 500000.0
  gamma2: 8.001594504038743e-13
  gamma4: 289224.3516559762
  gamma5: 8.898678286857502e-11
  theta_low: 0.25
  theta_high: 4.0
  phi1: 33.783177758301996
  phi2: 24855.70729819079
  phi3: 7970.142708148568
  fuzzy_sets: 7
  fuzzy_weight_bound: 3.0
  fuzzy_leakage: 1.0
  blend_time: 0.1
