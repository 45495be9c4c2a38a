"""Shared code of the tests and the benchmarks, imported as ``tests.helpers`` (``tests/`` is a
package; pytest puts the checkout's root, or the wheel job's copy's, on the path, and
``python -m benchmarks.NAME`` from the root finds it the same way). This file imports nothing
of ``gyroservice``: the independent truth stays independent.

:mod:`helpers.bases` is the independent truth of the real bases (PyPI ``python-ins``
trajectories, the tests' own motions and sensor error model, nothing from
``gyroservice.sim``): ``make_base(kind, duration_s, rate_hz, lat_deg, heading_deg, seed,
sensor) -> (t_s, gyro_rad_s, accel_mps2, truth)``. The other modules, imported by name:

- :mod:`.harness`: the daemon in-process (pty, 127250 listener, config writer);
- :mod:`.daemon_proc`: the daemon as a real process (sd_notify socket, fault injection);
- :mod:`.daemon_cycle`: one full daemon cycle as a subprocess (hardening, gpsd checks);
- :mod:`.aiding`: a stand-in pipeline and a poll for the aiding reader tests;
- :mod:`.imu_errors`: ``python-ins`` truth for the static aligners plus real units' errors;
- :mod:`.robust_common`: an aligner run on a generated case, coverage of its sigma;
- :mod:`.voyage`: ``python-ins`` truth of a ship under way (navigation, under-way tests);
- :mod:`.psins_files`: PSINS ``.imu`` files written by the tests;
- :mod:`.seccomp_exec`: a command under the unit's seccomp filters (run as a script);
- :mod:`.straight_leg`: python-ins truth of a straight leg (current, swell) and the north finder on it;
- :mod:`.start_at_sea`: the pipeline started on a ship already under way, aided at 1 Hz;
- :mod:`.sea_e2e`: the daemon started under way (129026/129025 or RMC/GGA), a restart at sea;
- :mod:`.alert_sentences`: a parser of the alert sentences from their public field layouts.
"""

from .bases import ENGINE_LINES, KINDS, BaseTruth, make_base  # noqa: F401
from .sensor import FOG, FOG_LOWPASS, FOG_QUANT, RLG_REAL, SENSORS, SensorModel  # noqa: F401
