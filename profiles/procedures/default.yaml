# The calibration procedure: the paper's primitives and estimators, with their gains, and
# exploration that ends when the data pin the frame (explore:). paper.yaml: the paper's
# fixed sequence.
name: default
# the arm's commanded or guided time over a whole run at most (a calibration takes minutes):
# beyond it a safe stop; lists that plan more are refused on load
max_robot_time_s: 1800
servo:
  f_des_n: 1.0             # contact force held along the normal estimate
  k_stiff_m_s_n: 0.01      # Eq. 2: m/s per newton of force error
  max_force_n: 5.0         # over this: safe stop
  lost_contact_s: 0.3      # contact gone this long inside a primitive: safe stop
  settle_s: 1.0
teach_in:
  timeout_s: 60.0
  window_s: 1.0
  min_travel_m: 0.01
ep1:
  speed_m_s: 0.02         # the slide only steers what follows (explore.steer_angle_rad)
  border_m: 0.012
  max_travel_m: 0.06
  start_offset_m: 0.004    # without explore, later rounds start EP1 this far inside border_m (+x)
ep2:
  speed_m_s: 0.03          # the paper's 0.02 adds 4 s for nothing the batch needs
  corners_taxel: [[7.5, 7.5], [3, 3], [3, 12.5], [12.5, 12.5], [12.5, 3], [3, 3]]
  reach_m: 0.0015
  k_contact: 4.0
ep3:
  amplitude_rad_s: 0.22    # peak; the swing is amplitude x period / 2 pi = 0.14 rad (8 deg)
  period_s: 4.0            # peak angular acceleration 2 pi amplitude / period = 0.35 rad/s^2
  cycles_per_axis: 3       # at most: explore ends the rolls once they pin the translation
  axes: [x, y, z]
  interleave: true         # passes x y z x y z: every direction seen after the first
  k_contact: 6.0
estimators:
  gamma_n: 2.0
  beta_n: 0.99
  gamma_r: 1.5
  beta_r: 0.9
  update_every: 5
  median_window: 15
  derivative_window: 25
  velocity_window: 10
  max_rounds: 3            # with explore: a further round only while the rotation is not pinned
  settle_rad: 0.002        # without explore: the rotation change that ends the rounds
  max_excitation_std_m: 2.0e-4     # warn when the data pin a translation direction worse
  max_excitation_std_rad: 1.0e-3   # ... or a rotation direction
explore:                   # when a primitive has seen enough (tactcal/estimators/information.py)
  enabled: true
  target_std_translation_m: 3.0e-4  # the noise part of the 1-sigma; EP3 rolls until it is met
  target_std_rotation_rad: 1.2e-3   # 0.07 deg; EP2 (and further rounds) until it is met
  correlation_s: 0.5       # one contact sample per this time counts as independent
  ep2_min_goals: 1         # EP2 reaches at least this many goals of its square (of 6)
  active: true             # EP3 chooses each roll and slide by what it teaches per second
  steer_angle_rad: 0.02    # EP1 ends once it gives the angle about the normal this well
  settle_tolerance: 0.15   # settle ends once the force is this close to f_des (share) ...
  settle_steady_s: 0.1     # ... for this long
  retreat_speed_m_s: 0.04  # the retreat's speed off the tip (2 cm: 0.8 s with its ramps)
verify:                    # tactcal verify (docs/verify.md)
  pivot_angle_rad: 0.2     # each pivot turns the tool by +- this about the contact point
  pivot_quarter_s: 1.0     # 0 -> +a, +a -> 0, 0 -> -a, -a -> 0: each at least this long
  pivot_axes: [x, y, z]    # tool-frame axes (sums such as x+y are diagonals)
  hold_s: 0.3              # still time before each pivot and each side of the square
  filter_samples: 25       # running median over the contact positions (0.1 s)
  tracking_speed_m_s: 0.02 # mean speed along a side of the square
  max_pivot_drift_mm: 0.2
  max_tracking_error_mm: 0.4
  max_chain_error_mm: 0.25
  max_truth_translation_mm: 1.0   # simulation only: against the true tool
  max_truth_rotation_deg: 0.5
object:                    # the fixed, sharp-tipped object
  tip_radius_m: 1.0e-4     # a "sharp" machined tip is rounded to 0.05-0.3 mm; a ball: its radius
  tip_radius_std_m: 1.0e-4 # how well that radius is known (1-sigma); measure it and say so
quality:                   # a frame is written only when its 1-sigma meets these
  max_std_translation_m: 5.0e-4   # 1-sigma, any direction; through an uncalibrated arm 0.2-0.3 mm
  max_std_rotation_rad: 3.0e-3    # 0.17 deg
