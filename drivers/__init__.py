"""Device drivers: the I/O edge (sockets, serial ports), installed as ``tactcal.drivers``."""
