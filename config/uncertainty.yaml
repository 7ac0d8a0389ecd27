# The uncertainty of the plant's truth for `ehfls robustness` (core/robustness.py): a
# distribution of each parameter's factor on config/rig.yaml's value, with bounds. uniform:
# low-high; normal: mean, std (truncated to low-high); lognormal: mean = median, std of the
# log (truncated). The controllers' model stays nominal.
bulk_modulus:        # air in the oil lowers it, down to half; a stiffer hose raises it a little
  distribution: uniform
  low: 0.5
  high: 1.1
sensor_stiffness:    # specimens of another stiffness
  distribution: uniform
  low: 0.7
  high: 1.3
flow_gain:           # valve wear, supply pressure below nominal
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
