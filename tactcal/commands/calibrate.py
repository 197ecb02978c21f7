"""``tactcal calibrate``."""
