# Holdout scenarios: variants of the paper's experiment for evaluation only. `ehfls tune`
# never runs them (it tunes on the paper's random and step scenarios), so a ranking on them
# is out of sample. Each replaces the reference and one disturbance profile of
# config/experiment.yaml and runs as that profile's kind (core/scenarios.py). SI units.
sine_8hz:
  reason: "a slower force reference than the paper's 15 Hz"
  kind: random
  reference: {kind: sine, frequency: 8.0}
  disturbance: {}
sine_25hz:
  reason: "a faster force reference, closer to the loop's bandwidth"
  kind: random
  reference: {kind: sine, frequency: 25.0}
  disturbance: {}
chirp:
  reason: "a swept force reference, 1 to 30 Hz over 5 s"
  kind: random
  reference: {kind: chirp, chirp_start_frequency: 1.0, chirp_end_frequency: 30.0, chirp_duration: 5.0}
  disturbance: {}
step_1hz_1mm:
  reason: "a step disturbance of another period and amplitude: 1 Hz, +-1 mm"
  kind: step
  reference: {}
  disturbance: {amplitude: 1.0e-3, step_frequency: 1.0}
random_20hz:
  reason: "a random disturbance with a wider band: up to 20 Hz, 0.7 mm peak"
  kind: random
  reference: {}
  disturbance: {amplitude: 0.7e-3, max_frequency: 20.0}
