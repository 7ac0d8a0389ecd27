# Interlocks evaluated every sample on the plant side (ehfls_ros/core/safety.py). SI units.
# Missed valve commands (1 ms each) before the valve goes to null: 20 ms, since on this 2-core
# machine a healthy realtime graph is silent now and then for longer than 5 or 10 ms
# (docs/decisions/008-watchdog-window.md; false trips per window: python bench/faults.py).
watchdog_samples: 20
force:                       # N; the load cell's range is +-20 kN
  lower: -18000.0
  upper: 18000.0
  action: stop
stroke:                      # m; the load cylinder's end stops are at +-50 mm
  lower: -0.045
  upper: 0.045
  action: stop
pressure:                    # Pa; load pressure, P_s = 9 MPa
  lower: -8.5e6
  upper: 8.5e6
  action: indicate
disturbance_stroke:          # m
  lower: -0.045
  upper: 0.045
  action: stop
# a second writer on valve_command (docs/interface.md, exclusive control): stop sends the
# valve to null at once; hold freezes it at the last accepted command and stops after
# command_conflict_stop_after. A frozen valve keeps its flow, and holding for 50 ms drove the
# force from -2.1 to +18.3 kN (docs/decisions/009-command-conflict.md), so the default is stop
command_conflict: stop
command_conflict_stop_after: 0.05   # s (hold only)
# plausibility of the readings (docs/safety.md): a reading bit-identical for stuck_samples
# samples is a stuck transducer; the load cell's force and A P_L with opposite signs, both
# above sign_min_force, for sign_samples samples disagree. Indicate: reported, the valve
# untouched (python bench/faults.py measures what each detects and after how long)
plausibility:
  stuck_samples: 50
  stuck_action: indicate
  sign_min_force: 2000.0     # N
  sign_samples: 20
  sign_action: indicate
# error detectors (ehfls_ros/core/detectors.py, docs/safety.md): what each reading should be
# against the others and the rig's design model, beyond a band for a time. The bands are
# set from the healthy spreads over the robustness study's plants and laws
# (python bench/detectors.py: no trip there); indicate: reported, the valve untouched
detectors:
  following_band: 2000.0     # N: |r - F| ...
  following_time: 0.1        # s: ... this long
  following_action: indicate
  consistency_band: 1000.0   # N: F against k_f (x + x_ex), k_f and the zero estimated on line
  consistency_time: 0.02     # s
  consistency_memory: 5.0    # s
  consistency_action: indicate
  noise_band: 250.0          # N: RMS of the residual's sample-to-sample change
  noise_window: 0.05         # s
  noise_action: indicate
  flow_band: 0.4             # the pressure equation's flow residual / the valve's flow
  flow_time: 0.02            # s
  flow_window: 0.02          # s
  flow_memory: 5.0           # s: the valve's gain and the oil's compliance estimated on line
  flow_floor: 0.02           # of the rated flow
  flow_action: indicate
  accel_band: 2.0e-4         # m: disturbance LVDT's second difference against its accelerometer
  accel_window: 0.05         # s
  accel_action: indicate
