# Controller gains, SI units (see the schema in ehfls_ros/core/controllers.py).
# Written by `ehfls tune` (docs/tuning.md): every controller tuned by the same procedure
# and budget (600 evaluations of 2 s random + step runs on the rig preset,
# tuning seed 1000). Table 2 mapping: docs/controllers.md.
pid_vf:
  kp: 5.507894192416512e-07
  ki: 1.334320965932751e-06
  kd: 2.315026418498371e-09
  derivative_cutoff: 100.0
  kvf: 29.632162258596875
  krf: 2.368279653621431e-06
backstepping:
  k1: 14.140544899384203
  k2: 10.0
  k3: 816.9640822168984
  c2: 64135.127566676696
  c3: 64608.94552867111
  f1: 20.563087842222863
  f2: 21511.59408153149
  f3: 4321985838.642679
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
  k1: 14.094659408191882
  k2: 10.386676630256853
  k3: 814.3806787846785
  c2: 63777.383093918615
  c3: 68048.97342764332
  f1: 23.093897816676293
  f2: 23799.07433442606
  f3: 4054334761.14738
  eps1: 50.0
  eps2: 5000.0
  eps3: 500000.0
  gamma2: 1.1205071856024535e-14
  gamma4: 112.09870014092445
  gamma5: 1.1215093026043072e-15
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
  k1: 72.63244636937657
  k2: 11.803077021733392
  k3: 772.305557557916
  c2: 68821.7363528353
  c3: 31137.01235973023
  f1: 1.8878215396714826
  f2: 255.47765491461564
  f3: 69526290.58900376
  eps1: 50.0
  eps2: 5000.0
  eps3: 500000.0
  gamma2: 2.5153639737314502e-08
  gamma4: 36133882.26581832
  gamma5: 5.418395754354208e-11
  theta_low: 0.25
  theta_high: 4.0
  phi1: 0.08038663824572667
  phi2: 7.5000009635033615
  phi3: 5693738.531925752
  fuzzy_sets: 7
  fuzzy_weight_bound: 3.0
  fuzzy_leakage: 1.0
  blend_time: 0.1
