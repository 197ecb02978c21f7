# One taxel image as the device sent it (recorded once per seq).
float64 host_time        # s, arrival in the run's clock
float64 device_time      # s, the sensor's own stamp (NaN: none)
int64 seq
uint16 rows
uint16 cols
uint16[] raw             # row-major, 12-bit readings
float32[] pressure       # raw minus baseline as the driver computed it (float32 driver)
float64[] pressure64     # the same for a float64 driver; exactly one of the two is filled
