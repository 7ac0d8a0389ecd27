# The paper's experiment (Section 4): a 5000 N, 15 Hz sinusoidal force reference under two
# disturbance scenarios of the disturbance cylinder. SI units.
duration: 5.0          # s
settle_time: 0.5       # s: metrics are computed over [settle_time, duration]
reference:
  kind: sine
  amplitude: 5000.0    # N
  frequency: 15.0      # Hz
  offset: 0.0
  step_time: 0.1
  chirp_start_frequency: 1.0
  chirp_end_frequency: 30.0
  chirp_duration: 10.0
  random_max_frequency: 15.0
  random_period: 10.0
  csv_file: ""
  stepped_frequencies: [10.0]  # Hz, kind stepped_sine (frequency-response --graph sets its own)
  stepped_periods: [10]
random:                # "random position reference of amplitude 1 mm and frequency 10 Hz"
  scenario: random
  amplitude: 1.0e-3    # m, peak
  max_frequency: 10.0  # Hz
  random_period: 10.0  # s
  step_frequency: 2.0
  sine_frequency: 10.0
  stepped_frequencies: [10.0]
  stepped_periods: [10]
step:                  # "step position reference of amplitude 0.5 mm and frequency 2 Hz"
  scenario: step
  amplitude: 0.5e-3    # m: square wave between +0.5 and -0.5 mm
  max_frequency: 10.0
  random_period: 10.0
  step_frequency: 2.0  # Hz
  sine_frequency: 10.0 # Hz, the sine profile (`ehfls frequency-response` sets its own)
  stepped_frequencies: [10.0]  # Hz, the stepped_sine profile (likewise)
  stepped_periods: [10]
