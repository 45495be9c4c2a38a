"""The driver registry (gyroservice.drivers) and `gyroservice drivers`: drivers come only from
the entry points, each declares name, kind and Options, and a broken entry point is named."""

from __future__ import annotations

import importlib.metadata
import json
import sys
import types

import pytest

import gyroservice.drivers as D  # noqa: N812 - short alias, used throughout
from gyroservice.cli import main

BUILTINS = {"kvh1750": "stream", "fog100": "stream", "csv": "stream", "psins": "stream", "can-imu": "can"}


def test_builtins_declare_name_kind_and_options():
    for name, kind in BUILTINS.items():
        cls = D.load_driver(name)
        assert cls.name == name and cls.kind == kind
        assert issubclass(cls, D.StreamDriver if kind == "stream" else D.CanDriver)
        assert issubclass(cls.Options, D.DriverOptions)
        assert cls.Options.model_config["extra"] == "forbid"


def test_bases_have_abstract_methods():
    assert D.StreamDriver.__abstractmethods__ == {"feed", "reset"}
    assert D.CanDriver.__abstractmethods__ == {"feed_can", "can_filters", "reset"}


def test_drivers_json_lists_name_kind_schema_distribution(capsys):
    assert main(["drivers", "--json"]) == 0
    got = {d["name"]: d for d in json.loads(capsys.readouterr().out)}
    for name, kind in BUILTINS.items():
        assert got[name]["kind"] == kind
        assert got[name]["distribution"].startswith("gyroservice ")
        assert got[name]["options_schema"]["additionalProperties"] is False
    temp = got["kvh1750"]["options_schema"]["properties"]["temperature_c"]["anyOf"][0]
    assert (temp["minimum"], temp["maximum"], temp["unit"]) == (-100, 200, "deg C")
    assert got["kvh1750"]["options_schema"]["properties"]["format"]["anyOf"][0]["enum"] == ["A", "B"]


def test_drivers_text_lists_every_driver(capsys):
    assert main(["drivers"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert {ln.split()[0] for ln in lines} >= set(BUILTINS)


def _fake_entry_points(monkeypatch, extra: dict[str, str]):
    """The real entry points plus ``extra`` (name -> "module:attr")."""
    real = importlib.metadata.entry_points(group=D.ENTRY_POINT_GROUP)
    fakes = [importlib.metadata.EntryPoint(n, v, D.ENTRY_POINT_GROUP) for n, v in extra.items()]
    monkeypatch.setattr(importlib.metadata, "entry_points", lambda group=None: list(real) + fakes)


def test_broken_entry_points_are_named(monkeypatch, capsys):
    mod = types.ModuleType("fake_plugin_mod")

    class NotADriver:
        pass

    class Abstract(D.StreamDriver):  # forgets feed()
        name = "abstract"

        def reset(self):
            pass

    class Misnamed(D.StreamDriver):
        name = "other"
        feed = reset = lambda self, *a: None

    mod.NotADriver, mod.Abstract, mod.Misnamed = NotADriver, Abstract, Misnamed
    monkeypatch.setitem(sys.modules, "fake_plugin_mod", mod)
    _fake_entry_points(
        monkeypatch,
        {
            "missing": "no_such_module_xyz:Driver",
            "plain": "fake_plugin_mod:NotADriver",
            "abstract": "fake_plugin_mod:Abstract",
            "misnamed": "fake_plugin_mod:Misnamed",
        },
    )
    with pytest.raises(D.DriverLoadError, match=r"'missing'.*module 'no_such_module_xyz' / class 'Driver'"):
        D.load_driver("missing")
    with pytest.raises(
        D.DriverLoadError, match=r"fake_plugin_mod\.NotADriver is not a StreamDriver or CanDriver"
    ):
        D.load_driver("plain")
    with pytest.raises(D.DriverLoadError, match="does not implement feed"):
        D.load_driver("abstract")
    with pytest.raises(D.DriverLoadError, match="declares name 'other', not 'misnamed'"):
        D.load_driver("misnamed")
    with pytest.raises(D.UnknownDriver, match="unknown driver 'nope'"):
        D.load_driver("nope")
    # the listing shows the good ones and names the broken ones, and fails
    assert main(["drivers", "--json"]) == 1
    listed = json.loads(capsys.readouterr().out)
    assert set(BUILTINS) <= {d["name"] for d in listed if "name" in d}
    assert sum("error" in d for d in listed) == 4


def test_config_names_a_broken_driver(tmp_path, monkeypatch):
    from gyroservice.config import load_config
    from gyroservice.errors import ConfigError

    _fake_entry_points(monkeypatch, {"broken": "no_such_module_xyz:Driver"})
    p = tmp_path / "gs.toml"
    p.write_text(
        '[site]\nlatitude_deg = 45.0\nlongitude_deg = 0.0\n[input]\ndriver = "broken"\n'
        'transport = "file"\nurl = "x.bin"\nrate_hz = 100.0\nsensor = "kvh1750"\n[input.broken]\nx = 1\n'
    )
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert "no_such_module_xyz" in str(e.value) and "'broken'" in str(e.value)


def test_framed_driver_reports_the_bytes_a_window_needs():
    d = D.make_driver("kvh1750", 100.0, {})
    assert d.bytes_wanted(10) == 360
    d.feed(b"\xfe\x81\xff\x55\x00")  # a frame's first 5 bytes are held back
    assert d.bytes_wanted(10) == 360 - 5
    assert D.make_driver("csv", 100.0, {}).bytes_wanted(10) is None


def test_can_imu_declares_its_filters():
    filters = D.make_driver("can-imu", 100.0, {}).can_filters()
    assert [(f["can_id"], f["extended"]) for f in filters] == [(0x310, False), (0x311, False), (0x312, False)]


# ---------------------------------------------------------------- the name rule (gyroservice.plugins)
def _third_party(root, dist: str, version: str, group: str, entries: dict[str, str], module: str) -> None:
    """A distribution ``dist`` installed under ``root``: its dist-info declares ``entries``
    (name -> "module:attr") in ``group``; ``module``.py raises on import (it must not be)."""
    info = root / f"{dist.replace('-', '_')}-{version}.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: {version}\n")
    lines = "".join(f"{n} = {v}\n" for n, v in entries.items())
    (info / "entry_points.txt").write_text(f"[{group}]\n{lines}")
    (root / f"{module}.py").write_text("raise RuntimeError('a shadowed plugin was imported')\n")


def test_a_plugin_with_a_builtins_name_is_ignored_and_named(tmp_path, monkeypatch, capsys, caplog):
    """A third party declaring ``kvh1750`` does not replace the built-in (it used to: the
    last entry point won, silently): the built-in is used, a warning names the plugin's
    distribution, ``gyroservice drivers`` lists it as ignored, and it is never imported."""
    _third_party(
        tmp_path,
        "shadow-imu",
        "1.2",
        D.ENTRY_POINT_GROUP,
        {"kvh1750": "shadow_imu_mod:Kvh"},
        "shadow_imu_mod",
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    with caplog.at_level("WARNING", logger="gyroservice.plugins"):
        cls = D.load_driver("kvh1750")
    assert cls.__module__ == "gyroservice_drivers.kvh1750"
    assert any("shadow-imu 1.2" in r.getMessage() and "'kvh1750'" in r.getMessage() for r in caplog.records)
    assert "shadow_imu_mod" not in sys.modules
    assert [(i.name, i.distribution) for i in D.ignored_drivers()] == [("kvh1750", "shadow-imu 1.2")]
    assert main(["drivers", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    kvh = [r for r in rows if r.get("name") == "kvh1750"]
    assert [r["distribution"].split()[0] for r in kvh] == ["gyroservice", "shadow-imu"]
    assert "ignored" not in kvh[0] and kvh[1]["ignored"] == "a built-in has this name"
    assert main(["drivers"]) == 0
    err = capsys.readouterr().err
    assert "ignored: entry point 'kvh1750' (shadow_imu_mod:Kvh) of shadow-imu 1.2" in err


def test_a_name_two_plugins_declare_is_refused_naming_both(tmp_path, monkeypatch, capsys):
    for dist in ("imu-one", "imu-two"):
        _third_party(
            tmp_path,
            dist,
            "0.1",
            D.ENTRY_POINT_GROUP,
            {"twin": f"{dist.replace('-', '_')}_m:D"},
            f"{dist.replace('-', '_')}_m",
        )
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(
        D.DriverLoadError, match=r"'twin'.*more than one distribution: imu-(one|two) 0.1.*imu-(one|two) 0.1"
    ):
        D.load_driver("twin")
    assert main(["drivers", "--json"]) == 1
    errors = [r["error"] for r in json.loads(capsys.readouterr().out) if "error" in r]
    assert len(errors) == 1 and "imu-one 0.1" in errors[0] and "imu-two 0.1" in errors[0]


def test_an_aligner_with_a_builtins_name_is_ignored(tmp_path, monkeypatch, caplog):
    """The aligners go through the same loader: a third-party ``coarse`` is ignored, named."""
    import gyroservice.aligners.base as B  # noqa: N812 - short alias

    _third_party(
        tmp_path,
        "shadow-align",
        "3.0",
        B.ENTRY_POINT_GROUP,
        {"coarse": "shadow_align_mod:Coarse"},
        "shadow_align_mod",
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(B, "_REGISTRY", {})
    monkeypatch.setattr(B, "_loaded", False)
    with caplog.at_level("WARNING", logger="gyroservice.plugins"):
        cls = B.aligner_class("coarse")
    assert cls.__module__ == "gyroservice.aligners.coarse"
    assert any("shadow-align 3.0" in r.getMessage() for r in caplog.records)
    assert "shadow_align_mod" not in sys.modules


def test_a_command_that_uses_the_drivers_warns_once(tmp_path, monkeypatch, caplog):
    """The parser's --format choices read the drivers silently; check-config, which uses the
    configured driver, says once that the third-party entry point is ignored."""
    _third_party(
        tmp_path / "site",
        "shadow-twice",
        "0.3",
        D.ENTRY_POINT_GROUP,
        {"fog100": "shadow_twice_mod:Fog"},
        "shadow_twice_mod",
    )
    monkeypatch.syspath_prepend(str(tmp_path / "site"))
    cfg = tmp_path / "gs.toml"
    cfg.write_text(
        '[site]\nlatitude_deg = 45.0\n[input]\ndriver = "fog100"\ntransport = "file"\n'
        'url = "x.bin"\nrate_hz = 100.0\nsensor = "fog100"\n'
    )
    with caplog.at_level("WARNING", logger="gyroservice.plugins"):
        assert main(["check-config", str(cfg)]) == 0
        assert main(["check-config", str(cfg)]) == 0
    said = [r.getMessage() for r in caplog.records if "shadow-twice 0.3" in r.getMessage()]
    assert len(said) == 1 and "'fog100' is a built-in's name" in said[0]


def test_a_qualified_name_selects_one_distributions_entry_point(tmp_path, monkeypatch):
    """``"distribution:name"`` reaches the entry point the bare name cannot: one of two
    conflicting plugins (the distribution's name normalised as packaging does), a plugin a
    built-in shadows; an unknown distribution is an unknown driver."""
    for dist in ("imu-one", "imu-two"):
        mod = f"{dist.replace('-', '_')}_m"
        _third_party(tmp_path, dist, "0.1", D.ENTRY_POINT_GROUP, {"twin": f"{mod}:D"}, mod)
    _third_party(tmp_path, "shadow-q", "1.0", D.ENTRY_POINT_GROUP, {"csv": "shadow_q_m:Csv"}, "shadow_q_m")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(D.DriverLoadError, match="more than one distribution"):
        D.load_driver("twin")
    # selected: its module is imported (and raises on import, so the error names it)
    with pytest.raises(D.DriverLoadError, match=r"module 'imu_two_m'"):
        D.load_driver("IMU_Two:twin")
    with pytest.raises(D.DriverLoadError, match=r"module 'shadow_q_m'"):
        D.load_driver("shadow-q:csv")
    assert D.load_driver("csv").__module__ == "gyroservice_drivers.csv_driver"  # the bare name: the built-in
    assert {"imu-one:twin", "imu-two:twin", "shadow-q:csv"} <= set(D.available_drivers())
    with pytest.raises(D.UnknownDriver):
        D.load_driver("nobody:twin")
