# The uncertainty of the hifi plant's truth (`ehfls robustness --plant-model hifi
# --uncertainty config/uncertainty.hifi.yaml`): config/uncertainty.yaml's factors and what a
# design model leaves out, each a factor on config/rig.yaml's value with its physical reason,
# and, last, three the model has none of, drawn as values (core/mismatch.SETTINGS): beta_e's
# change during a run, the command's delay and a late start. The controllers' model stays the
# paper's, nominal.
bulk_modulus:        # air in the oil lowers it, down to half; a stiffer hose raises it a little
  distribution: uniform
  low: 0.5
  high: 1.1
sensor_stiffness:    # specimens of another stiffness
  distribution: uniform
  low: 0.7
  high: 1.3
flow_gain:           # valve wear
  distribution: uniform
  low: 0.8
  high: 1.05
leakage:             # seal wear: up to four times the nominal leakage
  distribution: lognormal
  mean: 1.5
  std: 0.5
  low: 1.0
  high: 4.0
mass:                # fixtures and specimens
  distribution: uniform
  low: 0.9
  high: 1.3
damping:             # seal friction, oil temperature
  distribution: uniform
  low: 0.7
  high: 1.3
volume:              # cylinder and manifold volumes as built, not as drawn
  distribution: uniform
  low: 0.9
  high: 1.2
line_volume:         # hose length and diameter of the installation
  distribution: uniform
  low: 0.5
  high: 2.0
supply_pressure:     # the relief valve's setting drifts; a worn pump
  distribution: uniform
  low: 0.9
  high: 1.05
spool_frequency:     # the catalogue's response is at 210 bar; at 90 bar and with a worn
  distribution: uniform  # pilot stage the spool is slower
  low: 0.7
  high: 1.1
spool_damping:
  distribution: uniform
  low: 0.7
  high: 1.3
null_leakage:        # a new valve leaks less, a worn one (rounded edges) more
  distribution: uniform
  low: 0.5
  high: 3.0
coulomb_friction:    # seals new or worn, oil temperature
  distribution: uniform
  low: 0.5
  high: 2.0
breakaway_friction:
  distribution: uniform
  low: 0.5
  high: 2.0
pump_flow:           # pump wear
  distribution: uniform
  low: 0.8
  high: 1.0
force_noise:         # cabling, grounding
  distribution: uniform
  low: 0.5
  high: 3.0
pressure_noise:
  distribution: uniform
  low: 0.5
  high: 3.0
bulk_modulus_drift:  # beta_e changing during a run (oil warming, air coming out of solution
  distribution: uniform  # at low pressure): its relative amplitude over a run, a value
  low: 0.0
  high: 0.3
command_delay:       # the target's computation and transport: the command answering sample
  distribution: uniform  # k reaches the D/A at k + n, n whole samples (a value)
  low: 0
  high: 2
late_start:          # the controller's first commands late, as in a realtime start (a value
  distribution: uniform  # in samples; the valve has no command until then)
  low: 0
  high: 20
