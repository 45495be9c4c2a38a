"""The driver registry (gyroservice.drivers) and `gyroservice drivers`: drivers come only from
the entry points, each declares name, kind and Options, and a broken entry point is named."""

from __future__ import annotations

import importlib.metadata
import json
import sys
import types

import pytest

import gyroservice.drivers as D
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
    _fake_entry_points(monkeypatch, {"missing": "no_such_module_xyz:Driver", "plain": "fake_plugin_mod:NotADriver",
                                     "abstract": "fake_plugin_mod:Abstract", "misnamed": "fake_plugin_mod:Misnamed"})
    with pytest.raises(D.DriverLoadError, match=r"'missing'.*module 'no_such_module_xyz' / class 'Driver'"):
        D.load_driver("missing")
    with pytest.raises(D.DriverLoadError, match="fake_plugin_mod.NotADriver is not a StreamDriver or CanDriver"):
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
    p.write_text('[site]\nlatitude_deg = 45.0\nlongitude_deg = 0.0\n[input]\ndriver = "broken"\n'
                 'transport = "file"\nurl = "x.bin"\nrate_hz = 100.0\nsensor = "kvh1750"\n[input.broken]\nx = 1\n')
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
