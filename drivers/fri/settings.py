"""The FRI family's section of the robot profile (``fri:``), validated with the profile."""

from __future__ import annotations

from pydantic import Field

from tactcal.devices import ProfileSection

from .loadcheck import PAD_MAX_FORCE_N, G


class FriSettings(ProfileSection):
    """The robot profile's ``fri:`` section: what only the FRI 1.x driver reads."""

    min_quality_start: int = Field(3, ge=1, le=3)
    min_quality_run: int = Field(2, ge=1, le=3)
    # joint impedance: the paper runs 500 Nm/rad; 5000 Nm/rad is the top of the LWR 4's
    # joint-stiffness range as commonly quoted (the KRC clips beyond its own limit)
    stiffness_nm_rad: float = Field(500.0, ge=0.0, le=5000.0)
    damping: float = Field(0.4, ge=0.0, le=1.0)
    # blind cycles before a safe stop: 50 is 0.2 s at the 4 ms cycle
    missed_cycles_stop: int = Field(5, ge=1, le=50)
    # hand guiding runs in T1, where the KRC stops on "excessive commanded joint speed"
    # (CentroEPiaggio/kuka-lwr issue #85); 0.24 rad/s and 0.5 rad/s^2 are the tightest T1
    # planning limits public LWR users set (kuka-lwr pull request #24, t1_joint_limits.yaml):
    # the set-point that follows a guided arm (GRAVITY mode) stays under these, whatever the
    # other caps say
    t1_max_joint_velocity_rad_s: float = Field(0.2, gt=0.0, le=0.24)
    t1_max_joint_acceleration_rad_s2: float = Field(0.5, gt=0.0, le=0.5)

    @property
    def joint_speed_bound_rad_s(self) -> float:
        """The joints' speed a planned motion keeps to (tactcal.profile.joint_speed_bound): in
        T1 the driver holds every command to it."""
        return self.t1_max_joint_velocity_rad_s
    guiding_max_lag_rad: float = Field(
        0.05, gt=0.0, le=0.1, description="set-point behind a guided arm beyond this: stop")
    stiffness_ramp_s: float = Field(
        0.5, ge=0.0, le=5.0, description="stiffness rises from 0 to stiffness_nm_rad over this")
    # a measured joint moves between two packets at most as its top speed (the URDF's) and its
    # drives' torque through the arm's inertia allow (drivers/fri/driver.py), plus this: beyond
    # it a packet is a link fault, never the arm's position
    measurement_margin_rad: float = Field(
        0.001, ge=0.0, le=0.01, description="encoder noise and quantisation a jump may carry "
        "(LWR encoders: about 2e-5 rad)")
    # load data that are set but wrong (drivers/fri/loadcheck.py): the KRC's estExtTcpFT at
    # rest, before the stiffness drops. Its own accuracy: joint torques within about +-1.5 Nm
    # (CentroEPiaggio/kuka-lwr pull request #41 finds its URDF estimate "comparable" to the
    # KRC's), 1.5 Nm over the elbow's 0.5-0.6 m to the tool is 2.5-3 N, 0.25-0.3 kg: the bound
    # stays above it. An unexplained weight presses the pad onto the tip once the operator lets
    # go at zero stiffness: 0.5 kg (4.9 N) stays under the servo's default over-force cap (5
    # N); the pad's own limit (PAD_MAX_FORCE_N, 20 N = 2.04 kg) is the most it may be set to
    max_unexplained_load_kg: float = Field(
        0.5, gt=0.0, le=PAD_MAX_FORCE_N / G,
        description="estExtTcpFT / g at rest beyond this: teach-in is refused")
    load_check_window_s: float = Field(
        0.5, ge=0.05, le=2.0, description="the estimate is averaged over this, arm stiff and at rest")
    # assumed (no public figure for the estimate's noise): a hand on the arm is never this steady
    load_check_steady_n: float = Field(
        1.0, gt=0.0, le=5.0, description="the estimate's spread (std) over the window beyond "
        "this: not at rest (a hand on the arm), the window is taken again")
