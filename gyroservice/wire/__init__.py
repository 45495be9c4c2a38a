"""Pure codecs, no I/O: NMEA 2000 frames (:mod:`.nmea2000`: ids, the PGNs sent, ISO
requests, address claim; :mod:`.nmea2000_aiding`: the aiding PGNs' ids and fast-packet
reassembly), ``candump -L`` lines (:mod:`.candump`) and NMEA 0183 sentences
(:mod:`.nmea0183`: checksum, THS/HDT/ROT build, parse)."""
