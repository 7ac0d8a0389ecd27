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
