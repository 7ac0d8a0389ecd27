# Named experiments that are not holdouts: variants of the paper's experiment for another
# purpose than evaluating the laws. Each replaces the reference and one disturbance profile of
# config/experiment.yaml and runs as that profile's kind, like config/holdout.yaml's
# (core/scenarios.py); `ehfls sim|launch|robustness --scenario NAME`. SI units.
identify:
  reason: "an identification experiment (docs/identify.md): a random force reference over the loop's band and the disturbance cylinder moving, so that one bag excites the specimen, the force balance and the pressure equation for `ehfls identify`; run it with the tuned pid_vf"
  kind: random
  # a multisine of equal amplitudes at every 0.1 Hz up to 30 Hz (the tuned laws follow to
  # ~20 Hz), 3 kN peak (0.89 kN RMS)
  reference: {kind: random, amplitude: 3000.0, random_max_frequency: 30.0, random_period: 10.0}
  # the paper's 1 mm peak, to 20 Hz instead of 10 Hz: the piston's velocity keeps the valve
  # open, away from its null (docs/identify.md, the experiment)
  disturbance: {amplitude: 1.0e-3, max_frequency: 20.0, random_period: 10.0}
