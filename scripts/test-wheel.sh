#!/usr/bin/env bash
# The wheel job: test what users install, not the checkout.
#
#   1. build an sdist and, from it, the wheel (python -m build: the sdist->wheel path a
#      user or a packager takes);
#   2. a fresh venv with ONLY the wheel (no extras): the daemon modules import and the
#      daemon commands answer --help without the analysis packages; bench and
#      characterize refuse with "install gyroservice[analysis]", not a traceback;
#   3. the same venv gains the [test,analysis] extras and the host suite runs against the
#      INSTALLED package: a copy of tests/ in a temp dir (the checkout's gyroservice/ and
#      drivers/ are not on sys.path), the venv's own pytest script (not python -m: no cwd on
#      sys.path), --import-mode=prepend (only the copy's dir goes on sys.path: test modules
#      import each other),
#      GYRO_TEST_INSTALLED=1 (tests/test_packaging.py then asserts gyroservice comes from
#      the venv's site-packages). Tests marked `checkout` (they read config/, systemd/, docs/
#      of a source tree) are deselected.
#
# What this suite runs, and what it leaves to the host suite (the rule; tests/conftest.py):
#   it keeps everything installation can break: the console script and the CLI, entry points
#   and the driver/aligner registries, package data (built-in profiles, the DBC), the daemon
#   (in-process and as a process), systemd, packaging. It deselects `physics` tests: pure
#   numerics called in-process (the aligners' and the navigator's Monte Carlo, the simulator,
#   strapdown, statistics, the pipeline fed blocks), which compute the same numbers from the
#   same .py files installed or checked out; the host suite runs them. A module is `physics`
#   by its name in tests/conftest.py PHYSICS_MODULES (its CLI tests listed in PHYSICS_EXCEPT
#   stay here); tests/test_physics_marker.py fails if a marked test names the CLI, a
#   subprocess, the daemon, a pty, a driver or entry points.
#
# Usage: scripts/test-wheel.sh [pytest args...]     Env: PYTHON (builder, default .venv/bin/python),
#        BASE_PYTHON (makes the fresh venv, default python3), GYRO_WHEEL_KEEP=1 keeps the temp dir.
set -euo pipefail

PROJECT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
PYTHON=${PYTHON:-$PROJECT/.venv/bin/python}
BASE_PYTHON=${BASE_PYTHON:-python3}
log() { printf 'test-wheel: %s\n' "$*" >&2; }
die() { log "ERROR: $*"; exit 1; }

WORK=$(mktemp -d /tmp/gswheel-XXXXXX)  # short: the suite makes AF_UNIX sockets under it
if [ "${GYRO_WHEEL_KEEP:-0}" = 1 ]; then log "keeping $WORK"; else trap 'rm -rf "$WORK"' EXIT; fi

log "building sdist and wheel (from the sdist)"
"$PYTHON" -m build --outdir "$WORK/dist" "$PROJECT" >"$WORK/build.log" 2>&1 || { cat "$WORK/build.log"; die "build failed"; }
WHEEL=$(ls "$WORK"/dist/gyroservice-*.whl)
log "built $(basename "$WHEEL")"

VENV=$WORK/venv
"$BASE_PYTHON" -m venv "$VENV"
"$VENV/bin/pip" install --quiet --upgrade pip
log "stage 1: the wheel alone (no extras)"
"$VENV/bin/pip" install --quiet "$WHEEL"
cd "$WORK"  # nowhere near the checkout
for m in matplotlib tqdm allantools; do
    ! "$VENV/bin/python" -c "import $m" 2>/dev/null || die "$m is installed without the [analysis] extra"
done
"$VENV/bin/python" -c 'import gyroservice.daemon.service, gyroservice.daemon.commands, gyroservice_drivers.can_imu'
for cmd in run check-config replay simulate status install-systemd; do
    "$VENV/bin/gyroservice" "$cmd" --help >/dev/null || die "gyroservice $cmd --help failed without the extras"
done
for cmd in "bench --quick --out $WORK/bench" "characterize $WORK/none.csv"; do
    set +e
    out=$("$VENV/bin/gyroservice" $cmd 2>&1); rc=$?
    set -e
    { [ "$rc" = 2 ] && grep -q "gyroservice\[analysis\]" <<<"$out" && ! grep -q Traceback <<<"$out"; } \
        || die "gyroservice $cmd without the extras: exit $rc, wanted 2 and 'gyroservice[analysis]': $out"
done
# docs/guide/install.md: the wheel alone writes the unit and the field config (no checkout file
# used), and the written config checks with no profiles beside it (kvh1750 is a built-in)
"$VENV/bin/gyroservice" --version >/dev/null || die "gyroservice --version failed"
"$VENV/bin/gyroservice" install-systemd --prefix "$WORK/root" >/dev/null || die "install-systemd failed with the wheel alone"
grep -qxF "ExecStart=$(readlink -f "$VENV/bin/gyroservice") run --config /etc/gyroservice/gyroservice.toml" \
    "$WORK/root/etc/systemd/system/gyroservice.service" || die "the written unit's ExecStart= is not the venv's script"
"$VENV/bin/gyroservice" check-config "$WORK/root/etc/gyroservice/gyroservice.toml" >/dev/null \
    || die "check-config of the installed field config failed with the wheel alone"
log "stage 1 passed: daemon imports and --help, bench/characterize name the extra, install-systemd, field config checks"

log "stage 2: + [test,analysis]; the host suite against the installed package"
"$VENV/bin/pip" install --quiet "$WHEEL[test,analysis]"
cp -r "$PROJECT/tests" "$WORK/tests"
rm -rf "$WORK/tests/__pycache__"
printf '[pytest]\naddopts = -ra\n' >"$WORK/pytest.ini"  # the checkout's pyproject stays out of it
GYRO_TEST_INSTALLED=1 "$VENV/bin/pytest" -q -p no:cacheprovider --import-mode=prepend \
    --rootdir "$WORK" -c "$WORK/pytest.ini" -m "not vcan and not checkout and not physics" "$@" "$WORK/tests"
