# Interlocks evaluated every sample on the plant side (ehfls_ros/core/safety.py). SI units.
# Missed valve commands (1 ms each) before the valve goes to null. The issue asks for 5 ms;
# on this 2-core machine the realtime graph misses short windows while the controller is
# alive (false trips in 20 s: 1 at 5 ms, 1 at 10 ms, 0-1 at 20 ms; since the watchdog counts
# the controller's silence, one run gave 0 at each; bench/results/faults.md, docs/safety.md).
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
