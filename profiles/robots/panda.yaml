# Franka Emika Panda from example-robot-data: shows the core is not tied to one arm.
# (No driver for its own interface ships with tactcal; it runs in simulation.)
name: panda
urdf: "example-robot-data:robots/panda_description/urdf/panda.urdf"
flange_link: panda_link8
joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7]
joint_limit_margin_rad: 0.0524
max_joint_velocity_rad_s: 0.35
max_joint_acceleration_rad_s2: 2.0
max_linear_speed_m_s: 0.05
max_angular_speed_rad_s: 0.3
home_q: [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785]
