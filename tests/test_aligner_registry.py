"""The aligner seam (R-PLUGINS): aligners declare name, Options and the window they
need; the registry finds built-ins and third parties through the same entry points; the
pipeline decides from the declaration alone; one state enum from pipeline to wire."""

from __future__ import annotations

import importlib.metadata
import inspect
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from gyroservice.aligners.base import STILL, SWAYING_OK, TWO_POSITIONS, aligner_class, make_aligner, methods
from gyroservice.earth import Site
from gyroservice.state import BaseMotion, DaemonState
from gyroservice.wire.nmea2000 import AlignmentState

SITE = Site.from_deg(45.0)
BUILT_INS = {"coarse", "coarse-direct", "differential", "fine", "two-position", "sway"}


def test_built_ins_come_from_the_entry_points():
    from importlib.metadata import entry_points

    eps = {ep.name for ep in entry_points(group="gyroservice.aligners")}
    assert BUILT_INS <= eps
    assert BUILT_INS <= set(methods())


@pytest.mark.parametrize("method", sorted(BUILT_INS | {"auto"}))
def test_options_are_written_once_in_the_options_model(method):
    """The constructor takes the validated Options object and repeats no option (no
    defaults or ranges of its own): an aligner built without options has the model's
    defaults, one built by make_aligner the values given, and anything else is refused."""
    cls = aligner_class(method)
    assert list(inspect.signature(cls.__init__).parameters) == ["self", "site", "profile", "options"]
    assert cls(SITE).options == cls.Options()
    for name, field in cls.Options.model_fields.items():
        assert getattr(cls(SITE).options, name) == field.default, f"{method}.{name}"
    with pytest.raises(TypeError, match="options must be a"):
        cls(SITE, None, {"tf_s": 0.1})


def test_make_aligner_validates_once_and_passes_the_model():
    a = make_aligner("differential", SITE, tf_s=0.2, steps=3)
    assert (a.tf_s, a.steps, a.options.model_fields_set) == (0.2, 3, {"tf_s", "steps"})
    from gyroservice.aligners.differential import DifferentialOptions

    opts = DifferentialOptions(tf_s=0.3)
    assert make_aligner("differential", SITE, None, opts).options is opts
    with pytest.raises(TypeError, match="not both"):
        make_aligner("differential", SITE, None, opts, steps=2)


@pytest.mark.parametrize(
    "method, options, match",
    [
        ("sway", {"epoch_s": 2.0, "coarse_s": 5.0}, "coarse_s: must be at least 4 epochs"),
        (
            "two-position",
            {"min_turn_deg": 10.0, "nudge_deg": 12.0},
            "nudge_deg: must be smaller than min_turn_deg",
        ),
    ],
)
def test_checks_across_keys_live_in_the_model(method, options, match):
    """What the constructors checked by hand is the Options model's: make_aligner and the
    config refuse it with the key named."""
    from gyroservice.config import AlignmentConfig

    with pytest.raises(ValueError, match=match):
        make_aligner(method, SITE, **options)
    with pytest.raises(ValueError, match=match):
        AlignmentConfig.model_validate({"method": method, method: options})


def test_declared_windows():
    assert aligner_class("differential").needs is STILL
    assert aligner_class("two-position").needs is TWO_POSITIONS
    assert aligner_class("sway").needs is SWAYING_OK
    assert STILL.takes(BaseMotion.STILL) and not STILL.takes(BaseMotion.MOVING)
    assert SWAYING_OK.takes(BaseMotion.SWAYING) and not SWAYING_OK.takes(BaseMotion.MOVING)
    assert TWO_POSITIONS.through_motion and TWO_POSITIONS.self_paced


def test_unknown_option_refused_by_name():
    with pytest.raises(TypeError, match="tf_sec: unknown option"):
        make_aligner("differential", SITE, tf_sec=0.05)
    with pytest.raises(ValueError, match="coarse"):
        make_aligner("differential", SITE, coarse="svd")


def test_config_method_tables(tmp_path):
    from gyroservice.config import AlignmentConfig, load_config
    from gyroservice.errors import ConfigError

    a = AlignmentConfig.model_validate({"method": "differential", "differential": {"tf_s": 0.1, "steps": 3}})
    assert a.method_options() == {"tf_s": 0.1, "steps": 3, "coarse": "triad"}
    # the legacy flat keys still apply, the table wins
    a = AlignmentConfig.model_validate({"method": "differential", "tf_s": 0.2, "differential": {"tf_s": 0.1}})
    assert a.method_options()["tf_s"] == 0.1
    assert AlignmentConfig.model_validate({"method": "two-position"}).method_options() == {}
    from tests.helpers.harness import write_config

    cfg = write_config(
        tmp_path,
        driver="fog100",
        url=str(tmp_path / "cap.bin"),
        transport="file",
        rate_hz=100.0,
        channel="unused",
        duration_s=60.0,
    )  # a complete daemon config, as the demo writes it
    cfg.write_text(cfg.read_text() + "\n[alignment.differential]\ntf_sec = 0.1\n")
    with pytest.raises(
        ConfigError, match=r"alignment\.differential\.tf_sec: unknown key; did you mean 'tf_s'"
    ):
        load_config(cfg)


def test_daemon_state_is_the_wire_state():
    assert [s.name for s in DaemonState] == [s.name for s in AlignmentState]
    for s in DaemonState:
        assert AlignmentState.of(s) is AlignmentState[s.name]
        assert json.dumps(s) == f'"{s.name}"'  # the status JSON keeps its strings
    assert DaemonState.ALIGNED.publishes_heading and not DaemonState.MOTION.publishes_heading


PLUGIN = '''
"""A third-party aligner: one module and one entry point."""
import numpy as np
from gyroservice.aligners.base import STILL, Aligner, AlignerOptions, Solution
from gyroservice.ranges import real

class Options(AlignerOptions):
    heading_deg: real(0, 360, "deg") = 0.0

class ConstantAligner(Aligner):
    """Says a fixed heading once it has seen data (a stand-in for a real method)."""
    name = "constant"
    Options = Options
    needs = STILL

    def __init__(self, site, profile=None, options=None):
        super().__init__(site, profile, options)
        self.heading_deg = self.options.heading_deg

    def reset(self):
        self.n = 0

    def update(self, block):
        self.n += len(block)

    @property
    def samples(self):
        return self.n

    def solution(self):
        h = np.radians(self.heading_deg)
        c, s = np.cos(h), np.sin(h)
        return Solution("constant", np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]]), 1.0, 1.0,
                        samples=self.n)
'''


def test_third_party_aligner_is_one_module_and_one_entry_point(tmp_path):
    site = tmp_path / "site"
    (site / "constant_aligner-0.1.dist-info").mkdir(parents=True)
    (site / "constant_aligner.py").write_text(textwrap.dedent(PLUGIN))
    (site / "constant_aligner-0.1.dist-info" / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: constant-aligner\nVersion: 0.1\n"
    )
    (site / "constant_aligner-0.1.dist-info" / "entry_points.txt").write_text(
        "[gyroservice.aligners]\nconstant = constant_aligner:ConstantAligner\n"
    )
    csv = tmp_path / "still.csv"
    assert (
        subprocess.run(
            [
                sys.executable,
                "-m",
                "gyroservice",
                "simulate",
                "--lat",
                "45",
                "--duration",
                "5",
                "--out",
                str(csv),
            ],
            capture_output=True,
            check=False,
        ).returncode
        == 0
    )
    env = {"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"}
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "gyroservice",
            "align",
            str(csv),
            "--lat",
            "45",
            "--method",
            "constant",
            "--json",
        ],
        capture_output=True,
        text=True,
        env=env,
        check=False,
    )
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["method"] == "constant"
    # the daemon's config accepts it and validates its options by its model
    probe = (
        "from gyroservice.config import AlignmentConfig as A\n"
        "print(A.model_validate({'method': 'constant', 'constant': {'heading_deg': 30}}).method_options())\n"
        "try:\n A.model_validate({'method': 'constant', 'constant': {'heading': 30}})\n"
        "except Exception as e:\n print('refused', e.errors()[0]['loc'])\n"
    )
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, check=False)
    assert r.returncode == 0, r.stderr
    assert "{'heading_deg': 30.0}" in r.stdout and "refused ('constant', 'heading')" in r.stdout


def test_pipeline_decides_from_the_declaration_alone():
    """The pipeline has no method names: an aligner that declares SWAYING_OK / STILL /
    TWO_POSITIONS is restarted (or not) by the declaration."""
    src = Path(__file__).resolve().parent.parent / "gyroservice" / "daemon"
    for f in src.glob("*.py"):
        text = f.read_text()
        for m in BUILT_INS - {"coarse", "fine"}:  # plain words in prose
            assert f'"{m}"' not in text and f"'{m}'" not in text, (f.name, m)


def test_two_position_on_the_pipelines_verdicts_matches_its_own_classifier(tmp_path):
    """Moving two-position's segmentation onto the pipeline's classifier (bind +
    update_window) finds the same positions and turn as the aligner classifying itself."""
    from gyroservice.config import load_config
    from gyroservice.engine.options import EngineOptions
    from gyroservice.engine.pipeline import Pipeline
    from gyroservice.sim import ImuErrors, Pose
    from gyroservice.sim.two_position import simulate_two_position
    from tests.helpers.harness import write_config

    p = write_config(
        tmp_path,
        driver="kvh1750",
        url=str(tmp_path / "none.bin"),
        rate_hz=100.0,
        channel="tp",
        duration_s=120.0,
        sensor="fog100",
        n2k_enabled=False,
        extra="\n[navigation]\nenabled = false\n",
    )  # the north finder alone: navigation off (tests/test_engine_navigation.py has it on)
    p.write_text(p.read_text().replace('method = "differential"', 'method = "two-position"'))
    cfg = load_config(p)
    pipe = Pipeline(EngineOptions.from_config(cfg))
    alone = make_aligner("two-position", pipe.site, cfg.sensor_profile, min_second_s=60.0)
    pose = Pose(pipe.site, np.radians(0.5), np.radians(-1.0), np.radians(75.0))
    err = ImuErrors.from_profile(cfg.sensor_profile, np.random.default_rng(6))
    for b in simulate_two_position(pose, err, 100.0, 60.0, 170.0, 10.0, 80.0, seed=6, block_s=0.5):
        pipe.process(b)
        alone.update(b)
    assert pipe.aligner._monitor is None  # no second classifier in the daemon
    a, b = pipe.aligner.solution(), alone.solution()
    assert a.details["turn_deg"] == pytest.approx(b.details["turn_deg"], abs=1e-3)
    assert abs(a.heading_deg - b.heading_deg) < 0.05 * b.heading_sigma_deg
    assert a.samples == pytest.approx(b.samples, rel=0.05)


def test_two_position_takes_the_callers_verdict():
    """A bound two-position aligner treats a window the caller calls moving as motion (a
    knock the gyros do not see still ends a position), and does not classify again."""
    from gyroservice.aligners.base import WindowContext
    from gyroservice.sim import ImuErrors, Pose, simulate_static

    pose = Pose(SITE, 0.0, 0.0, np.radians(30.0))
    blk = next(iter(simulate_static(pose, ImuErrors(), 100.0, 1.0, seed=0, block_s=1.0)))
    for verdict, moving in ((BaseMotion.STILL, 0), (BaseMotion.MOVING, 1)):
        a = make_aligner("two-position", SITE)
        a.bind(WindowContext(100.0, 1.0, 120.0, 0.1, 1.0))
        a.update_window(blk, verdict)
        assert a.moving_windows == moving and a._monitor is None
    with pytest.raises(TypeError, match="update_window"):
        a.update(blk)


@pytest.mark.parametrize(
    "module",
    sorted({ep.value.split(":")[0] for ep in importlib.metadata.entry_points(group="gyroservice.aligners")}),
)
def test_an_aligner_module_imports_first(module):
    """Importing an aligner module before anything else works (the option models' ranges
    must not pull in the config, which reads the aligner registry)."""
    r = subprocess.run(
        [sys.executable, "-c", f"import {module}"], capture_output=True, text=True, timeout=120, check=False
    )
    assert r.returncode == 0, r.stderr[-2000:]


@pytest.mark.parametrize(
    "module",
    [
        "gyroservice.nav",
        "gyroservice.nav.navigator",
        "gyroservice.engine.navigation",
        "gyroservice.ranges",
        "gyroservice.drivers",
    ],
)
def test_the_modules_the_config_reads_import_first(module):
    """The config imports the navigator's and the aligners' option models: those modules
    must import on their own too (no circular import through the config)."""
    r = subprocess.run(
        [sys.executable, "-c", f"import {module}"], capture_output=True, text=True, timeout=120, check=False
    )
    assert r.returncode == 0, r.stderr[-2000:]
