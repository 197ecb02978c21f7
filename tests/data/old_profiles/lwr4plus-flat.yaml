# KUKA LWR 4+ on a KRC2lr, driven over FRI 1.x.
name: lwr4plus
urdf: lwr4plus.urdf
flange_link: lwr_flange
joints: [lwr_a1, lwr_a2, lwr_e1, lwr_a3, lwr_a4, lwr_a5, lwr_a6]
joint_limit_margin_rad: 0.0524     # 3 deg inside the URDF limits
max_joint_velocity_rad_s: 0.35     # 20 deg/s: far below the arm's 110-180 deg/s
max_joint_acceleration_rad_s2: 2.0
max_linear_speed_m_s: 0.05
max_angular_speed_rad_s: 0.3
max_tracking_error_rad: 0.05
# elbow bent, wrist tilted: well inside the limits, away from singularities
home_q: [0.0, 0.6, 0.0, -1.4, 0.0, 0.9, 0.0]
fri_cycle_s: 0.004
fri_min_quality_start: 3           # PERFECT before command mode
fri_min_quality_run: 2             # OK to continue
fri_stiffness_nm_rad: 500.0        # the paper's joint-space compliance
fri_damping: 0.4
fri_missed_cycles_stop: 5
# a person guiding the arm (teach-in, T1): the set-point following the hand keeps
# under the KRC's T1 monitor (0.24 rad/s, 0.5-0.8 rad/s^2 in public field reports)
t1_max_joint_velocity_rad_s: 0.2
t1_max_joint_acceleration_rad_s2: 0.5
guiding_max_lag_rad: 0.05          # set-point this far behind the hand (too fast for T1): stop
fri_stiffness_ramp_s: 0.5          # 0 -> 500 Nm/rad after teach-in or a fault in it
# How far a real LWR 4+ may differ from this URDF, 1-sigma per joint (harsh simulation, and
# what the frame's covariance should carry). No per-joint figure is published: see source.
kinematic_accuracy:
  joint_origin_std_m: 2.0e-4       # 0.2 mm per axis
  joint_origin_std_rad: 2.0e-4     # 0.011 deg per axis
  joint_offset_std_rad: 3.0e-4     # 0.017 deg
  source: >-
    Assumed, not measured: the order of an uncalibrated arm's geometric errors (joint origins a
    few tenths of a mm, tilts and zero offsets hundredths of a degree). KUKA's LWR 4+ figures are
    a pose repeatability of +-0.05 mm (as commonly quoted; the datasheet itself was not at hand
    here), no absolute accuracy; kinematic
    calibration of KUKA and Franka cobots with nominal models reports end-effector errors of the
    order of 10 mm before and 0.2 mm after (Franzese, Spahn, Kober, Della Santina, MUKCa,
    arXiv:2503.12584, 2025), so an arm never calibrated may be worse than these figures: measure
    yours, or raise them.
