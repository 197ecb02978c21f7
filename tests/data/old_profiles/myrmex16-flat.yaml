# 16 x 16 Myrmex-type module (AGNI serial protocol, 2nd generation).
name: myrmex16
rows: 16
cols: 16
pitch_m: 0.005            # 80 x 80 mm pad
adc_bits: 12
# Grid and sensor frame (DESIGN.md): taxel (row 0, column 0) is the corner at
# x = y = -37.5 mm, +x runs with the column index, +y with the row index, z out of
# the pad. Seen from outside the pad with +x to the right, +y points up: row 0 is
# the bottom row, column 0 the left column. Which physical corner of the module
# that is (relative to its connector) is not stated publicly: check it on the
# real module with 'tactcal doctor --sensor URL --watch' (docs/agni.md).
taxel_map: myrmex_v2      # the public placement (taxel_maps/myrmex_v2.yaml); identity: word k = taxel k
address_layout: channel-major  # what ?address=check expects; the driver learns it by default
# Force lowers a reading: an unloaded taxel reads near the 12-bit maximum (4095) and a press
# pulls it towards 0. Public code that reads this module says so:
#   llach/learn_placing myrmex_gripper_controller/src/myrmex_gripper_controller/myrmex_processor.cpp
#     (zero force reads the maximum, force reduces it; it uses 4095 - reading)
#   llach/myrmex_tools myrmex_tools/processing.py (normalised force = 1 - reading / 4095)
#   ubi-agni/tactile_toolbox tactile_calibration/tactile_state_calibrator/config/test.calib.yaml
#     (reading 0 -> 1.0, reading 4095 -> 0.0)
# Pressure, the baseline bound, the saturation check and doctor's messages follow this key;
# a pad that does not light up under a press on 'doctor --sensor URL --watch' has it wrong.
reading: falling
newton_per_unit: 0.0005   # 1 N sums to about 2000 load units (reading below its baseline) over the blob
compliance_m_per_n: 0.0003  # foam indentation at the tip, 0.3 mm per newton
compliance_rel_error: 0.1   # how well that figure is known
centroid_bias_m: 0.0001   # centroid bias from the taxels' gain pattern: no averaging removes it
pairing_delay_std_s: 0.002  # a frame's transfer delay no timestamp shows (1-sigma, docs/honesty.md)
max_sensor_delay_s: 0.04   # the batch fits the delay behind the robot's clock; more is a timing fault (docs/honesty.md)
contact_threshold: 25     # load units: a reading this far below its baseline
region_growth: 1          # taxel rings added around the blob (see tactcal/tactile.py)
min_contact_force_n: 0.15
period_s: 0.004           # 250 Hz, as the paper's robot loop
baseline_frames: 50
max_baseline: 800         # an unloaded taxel reads less than this below full scale; more means the pad is touched
max_frame_age_s: 0.05
