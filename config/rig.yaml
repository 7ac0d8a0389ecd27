# The emulated EHFLS rig. SI units throughout. Sources: docs/model.md.
# Table 1 of the paper gives the load cylinder, the sensor stiffness and the valve's
# u_max, Q_r and P_s; everything under `effects`, `sensors` and the valve's dynamics is
# what the real rig adds and the controllers do not know (preset `ideal` switches it off).
plant_model: paper             # the load side's truth: paper (eqs. (1)-(7)) or hifi (below)
load_cylinder:
  bulk_modulus: 1.0e9          # beta_e, Pa (Table 1)
  total_volume: 3.8e-4         # V_t, m^3 (Table 1)
  piston_area: 1.88e-3         # A_p, m^2 (Table 1; 70 mm bore, 50 mm rod gives 1.88e-3)
  moving_mass: 530.0           # m, kg (Table 1)
  viscous_damping: 7000.0      # B, N s/m (Table 1)
  leakage_coefficient: 6.9e-13 # C_t, m^3/(s Pa) (Table 1)
  supply_pressure: 9.0e6       # P_s, Pa (Table 1)
  half_stroke: 0.05            # m, assumed +-50 mm stroke (not in the paper)
sensor_stiffness: 1.9e7        # k_f, N/m (Table 1)
valve:                         # Moog G761-3004
  max_voltage: 10.0            # u_max, V (Table 1)
  rated_flow: 6.3333e-4        # Q_r = 38 L/min (Table 1)
  rated_pressure_drop: 7.0e6   # Delta P_r: G761 series rating, 70 bar total drop (not in the paper)
  spool_natural_frequency: 100.0  # Hz, approximate G761 catalogue response (90 deg near 100 Hz)
  spool_damping_ratio: 0.7
sensors:
  force:                       # load cell +-20 kN on a 16-bit A/D (PCI-1716)
    full_scale: 20000.0
    bits: 16
    noise_std: 2.0             # N
  position:                    # load-cylinder LVDT +-50 mm
    full_scale: 0.05
    bits: 16
    noise_std: 1.0e-6          # m
  pressure:                    # load pressure P_L from the chamber transducers, +-10 MPa
    full_scale: 1.0e7
    bits: 16
    noise_std: 5.0e3           # Pa
  disturbance_position:        # disturbance-cylinder LVDT +-50 mm
    full_scale: 0.05
    bits: 16
    noise_std: 1.0e-6
  disturbance_acceleration:    # platform accelerometer +-50 m/s^2
    full_scale: 50.0
    bits: 16
    noise_std: 0.05            # m/s^2
  velocity_filter_cutoff: 150.0  # Hz, filtered differentiator of the LVDT signals
  dac_bits: 12                 # ACL-6126 D/A, 12 bit over +-10 V
effects:
  spool_dynamics: true
  adc_quantization: true
  sensor_noise: true
  dac_quantization: true
  friction: true
  coulomb_friction: 150.0      # N, about 1 % of the 16.9 kN stall force (seal friction estimate)
  coulomb_velocity_scale: 1.0e-3
  extra_viscous_damping: 0.0
  time_varying_parameters: true
  damping_variation: 0.3       # B varies by +-30 % ...
  damping_period: 30.0         # ... over 30 s (oil temperature, seal wear)
  leakage_variation: 0.5       # C_t varies by +-50 % ...
  leakage_period: 45.0         # ... over 45 s
  bulk_modulus_variation: 0.0  # beta_e's change during a run (air out of solution, temperature)
  bulk_modulus_period: 60.0    # s, over which it changes
  command_delay: 0             # samples between the command's sample and its D/A
  command_start: 0             # samples before the controller's first command is in time
  joint_clearance: true
  clearance: 20.0e-6           # m, total dead band of the spherical hinges
integration:
  sample_time: 1.0e-3          # s, 1 kHz like the xPC target
  substeps: 1                  # RK4 steps per sample (docs/model.md: accuracy study)
disturbance_cylinder:          # same cylinder as the load side (the paper: two identical actuators)
  bulk_modulus: 1.0e9
  total_volume: 3.8e-4
  piston_area: 1.88e-3
  moving_mass: 530.0
  viscous_damping: 7000.0
  leakage_coefficient: 6.9e-13
  supply_pressure: 9.0e6
  half_stroke: 0.05
disturbance_valve:
  max_voltage: 10.0
  rated_flow: 6.3333e-4
  rated_pressure_drop: 7.0e6
  spool_natural_frequency: 100.0
  spool_damping_ratio: 0.7
disturbance_servo:
  position_gain: 2000.0        # V/m: loop gain about 76 1/s
  pressure_feedback: 3.5e-7    # V/Pa: adds Kce = 2.5e-11 m^3/(s Pa), hydraulic damping ratio ~0.5
  velocity_feedforward: true
hifi:                          # the higher-fidelity load side (plant_model: hifi; docs/model.md)
  stroke_dependent_volumes: true  # V_A,B = V_t/2 + V_line +- A x (Merritt 5.2)
  line_volume: 4.0e-5          # m^3 a side: ~1 m of 7 mm ID hose (an assumption; not in the paper)
  external_leakage_fraction: 0.1  # C_ex = 0.2 C_t past the rod seals, C_in = 0.9 C_t (C_t = C_in + C_ex/2)
  null_underlap: 0.0046        # of u_max: main-stage null leakage 0.6 L/min at 210 bar (see docs/model.md)
  spool_travel: 1.1            # x u_max: the spool's stops
  spool_rate: 2500.0           # V/s: 0-100 % in 4 ms (two-stage valve of this size, docs/model.md)
  hysteresis: 0.005            # of u_max: play between command and spool (catalogue threshold < 0.5 %)
  return_pressure: 3.0e5       # Pa, tank line back pressure (an assumption)
  supply_dynamics: true        # pump + relief valve + accumulator
  pump_flow: 5.0e-4            # m^3/s, 30 L/min fixed-displacement pump (an assumption)
  relief_override: 5.0e5       # Pa below the setting at full pump flow through the valve
  accumulator_volume: 1.0e-3   # m^3, 1 L bladder accumulator at the valve (an assumption)
  accumulator_precharge: 6.0e6 # Pa, 2/3 of P_s (a common sizing rule)
  polytropic_index: 1.4        # adiabatic gas: the valve's draws last milliseconds
  breakaway_friction: 300.0    # N above the Coulomb level at rest (Stribeck; an estimate)
  stribeck_velocity: 5.0e-3    # m/s
  seal_viscous_friction: 1000.0  # N s/m on top of B
  substeps: 2                  # RK4 steps per sample
