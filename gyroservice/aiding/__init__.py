"""External aiding for navigation: speed, course and position from NMEA 2000 (129026,
129025, 129029, 128259) or NMEA 0183 (RMC, VTG, VHW, GGA), as typed records on the
IMU's data clock. Parsing lives in this package; the navigation filter
(:mod:`gyroservice.nav`) consumes the records of :mod:`.records`."""
