"""What the engine is told: one frozen :class:`EngineOptions`, built once from the
validated configuration (:meth:`EngineOptions.from_config`, by the daemon, ``replay`` and
the tests) and read by :class:`~gyroservice.engine.pipeline.Pipeline`.

The engine never imports the configuration package: :meth:`EngineOptions.from_config`
reads the validated sections by attribute (the daemon's ``[site]``, ``[input]``,
``[stationarity]``, ``[alignment]``, ``[navigation]``, ``[aiding]`` and ``[mounting]`` models), so the
mapping from settings to engine options is written here once and the rest of the engine
sees numbers, names and option models only. The input's driver is not an option: the
daemon and ``replay`` make it (it reads the ``[input.<driver>]`` table) and hand it in.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ..earth import Site
from ..nav import NavigatorOptions
from .heave import HeaveOptions
from .mounting import Mounting


@dataclass(frozen=True)
class EngineOptions:
    """Every setting the engine reads (units in the names; the sections they come from in
    docs/configuration.md)."""

    #: input sample rate, Hz ([input] rate_hz)
    rate_hz: float
    #: where the unit stands ([site])
    site: Site
    #: the sensor profile (a validated SensorProfile) or None
    profile: Any
    #: the motion classifier ([stationarity]): limits, window, and its further options
    max_rate_dps: float = 0.0
    max_vibration_mg: float = 0.0
    window_s: float = 1.0
    classifier_options: dict[str, Any] = field(default_factory=dict)
    #: the aligner ([alignment]): method, its options (an instance of the method's ``Options``
    #: model, validated; None: its defaults), the window, the periodic re-alignment (s of
    #: data, None: off)
    method: str = "auto"
    aligner_options: Any = None
    duration_s: float = 60.0
    realign_interval_s: float | None = None
    #: navigation mode ([navigation]): on, the navigator's filter options, the DEGRADED limit (deg)
    navigation: bool = True
    nav_filter: NavigatorOptions = field(default_factory=NavigatorOptions)
    degraded_sigma_deg: float = 0.5
    #: aiding ([aiding]): configured, and lost after this much data (s) without a record
    aiding_expected: bool = False
    lost_after_s: float = 10.0
    #: the IMU's mounting on the vessel ([mounting]): offsets and lever arm
    mounting: Mounting = field(default_factory=Mounting)
    #: the heave filter's band ([heave]); None: off (no output reads heave)
    heave: HeaveOptions | None = None

    @classmethod
    def from_config(cls, cfg: Any) -> EngineOptions:
        """The engine's options from a validated configuration (``gyroservice.config.load_config``)."""
        inp, st, al, nv, mo = cfg.input, cfg.stationarity, cfg.alignment, cfg.navigation, cfg.mounting
        return cls(
            rate_hz=float(inp.rate_hz),
            site=Site.from_deg(cfg.site.latitude_deg, cfg.site.longitude_deg, cfg.site.height_m),
            profile=cfg.sensor_profile,
            max_rate_dps=st.max_rate_dps,
            max_vibration_mg=st.max_vibration_mg,
            window_s=st.window_s,
            classifier_options=st.classifier_options(),
            method=al.method,
            aligner_options=al.aligner_options(),
            duration_s=al.duration_s,
            realign_interval_s=al.realign_interval_s or None,
            navigation=bool(nv.enabled),
            nav_filter=nv.filter,
            degraded_sigma_deg=float(nv.degraded_sigma_deg),
            aiding_expected=bool(cfg.aiding.enabled),
            lost_after_s=float(cfg.aiding.lost_after_s),
            mounting=Mounting.from_deg(mo.roll_deg, mo.pitch_deg, mo.heading_deg, mo.lever_arm_m),
            heave=heave_options(cfg),
        )


def heave_options(cfg: Any) -> HeaveOptions | None:
    """The ``[heave]`` band when an output reads heave (``[output.tss1]`` enabled,
    ``[output.nmea2000] heave``, PASHR among the 0183 sentences) or ``[heave] enabled``;
    None otherwise (the filter costs nothing when nobody reads it)."""
    hv = cfg.heave
    out = cfg.output
    tss1 = out.plugins.get("tss1")
    wanted = (
        bool(hv.enabled)
        or bool(getattr(tss1, "enabled", False))
        or bool(out.nmea2000.enabled and out.nmea2000.heave)
        or bool(out.nmea0183.enabled and "PASHR" in out.nmea0183.sentences)
    )
    return HeaveOptions(hv.period_min_s, hv.period_max_s) if wanted else None
