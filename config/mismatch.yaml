# Named mismatch cases: the plant's true parameters scaled by these factors, while the
# controller's model keeps the nominal ones (config/rig.yaml). `ehfls sim|launch|reproduce|
# tune|resim --mismatch NAME` (core/mismatch.py: PARAMETERS are factors on config/rig.yaml's
# value; SETTINGS, which the model has none of, are values: command_delay in samples,
# bulk_modulus_drift as a relative amplitude, late_start in samples).
entrained_air:
  reason: "air entrained in the oil (a cold start, a leaking suction line) halves the effective bulk modulus"
  factors: {bulk_modulus: 0.5}
stiff_specimen:
  reason: "a specimen 30 % stiffer than the one the model was identified with"
  factors: {sensor_stiffness: 1.3}
soft_specimen:
  reason: "a specimen 30 % softer than the one the model was identified with"
  factors: {sensor_stiffness: 0.7}
worn_valve:
  reason: "a worn servo-valve: spool and bushing eroded, 20 % less flow gain"
  factors: {flow_gain: 0.8}
leaking_seals:
  reason: "worn piston seals: three times the leakage"
  factors: {leakage: 3.0}
heavy_fixture:
  reason: "a heavier fixture or specimen: 30 % more moving mass"
  factors: {mass: 1.3}
worn_rig:
  reason: "the three wear cases at once: air in the oil, a worn valve, leaking seals"
  factors: {bulk_modulus: 0.5, flow_gain: 0.8, leakage: 3.0}
late_command:
  reason: "a slower target or a network hop: the command answering sample k reaches the D/A one sample later"
  factors: {command_delay: 1}
warming_oil:
  reason: "oil warming over a run and air coming out of solution: beta_e off by up to +-30 %, drifting with a 60 s period"
  factors: {bulk_modulus_drift: 0.3}
