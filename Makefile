# Two commands for a new user:  make demo   and   make test
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: setup system-deps demo lint test test-host test-host-early test-host-late test-wheel test-vcan test-plugin bench clean clean-vm

# Developer venv: editable install with every extra (tests, bench, plots, the demo's decoder).
# A user's daemon install is just `pip install .` (README).
$(BIN)/gyroservice: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test,analysis]'
	touch $@

setup: $(BIN)/gyroservice

# ---- system packages the test suite needs (apt), installed before any test runs. ------------------
# strace, python3-seccomp, systemd (systemd-analyze), util-linux: the hardening checks in
# tests/test_systemd.py; gpsd: tests/test_gpsd.py; chromium: the status page's browser test
# (tests/test_status_http_browser.py, with PyPI playwright pointed at /usr/bin/chromium). `make test` runs this when CI=true (those tests
# fail there, and skip elsewhere, when a package is missing). Needs root or sudo -n.
SYSTEM_DEPS ?= strace python3-seccomp systemd gpsd util-linux chromium
system-deps:
	@if [ -z "$(strip $(SYSTEM_DEPS))" ]; then exit 0; fi; \
	missing=$$(for p in $(SYSTEM_DEPS); do dpkg -s $$p >/dev/null 2>&1 || echo $$p; done); \
	if [ -z "$$missing" ]; then exit 0; fi; \
	if [ "$$(id -u)" = 0 ]; then sudo=; elif sudo -n true 2>/dev/null; then sudo="sudo -n"; \
	else echo "system-deps: not root, cannot apt-get install $$missing" >&2; exit 0; fi; \
	$$sudo apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$sudo apt-get install -y -qq $$missing

# Simulated FOG100 -> gyroservice daemon -> NMEA 2000 on a virtual CAN bus -> decoded heading.
demo: setup
	$(BIN)/python -m gyroservice.analysis.demo

# ruff (the rules and the 110 columns in pyproject.toml) and its formatter on the tree, mypy strict
# on the whole package, and import-linter (the floors of docs/design/architecture.md): 0 errors.
lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/lint-imports

# Everything CI runs: lint, host suite (editable venv), the wheel suite (installed package), vcan suite.
# system-deps (apt, as root) runs when CI=true; elsewhere the tests that need them skip.
# The host suite and, beside it, lint and the wheel suite (scripts/lanes.sh: CI has 2 cores and
# each suite is one pytest process; the second lane's log is printed when it ends); either
# failing fails `make test`. The host suite's slow numerics modules (HOST_LATE) run in the second
# lane, after the wheel suite, which ends minutes before the rest of the host suite. Then the vcan
# VM alone: QEMU's TCG guest is too slow for its daemons' real-time feeds with a suite beside it.
test: setup
	@[ "$${CI:-}" != true ] || $(MAKE) --no-print-directory system-deps
	@MAKE="$(MAKE)" scripts/lanes.sh "test-host-early test-plugin" "lint test-wheel test-host-late"
	$(MAKE) --no-print-directory test-vcan

test-host: setup
	$(BIN)/python -m pytest -q -m "not vcan"

# test-host in two parts (together: every host test once), for the lanes of `make test`.
HOST_LATE := tests/test_faults.py tests/test_sway.py tests/test_nav_under_way.py \
	tests/test_heave_pipeline.py tests/test_speed_correction.py tests/test_under_way_start.py \
	tests/test_engine_navigation.py tests/test_sway_follow_random.py
test-host-early: setup
	$(BIN)/python -m pytest -q -m "not vcan" $(addprefix --ignore=,$(HOST_LATE))
test-host-late: setup
	$(BIN)/python -m pytest -q -m "not vcan" $(HOST_LATE)

# Build sdist -> wheel, install it in a fresh venv (first alone, then with [test,analysis]) and run
# the host suite against the installed package (scripts/test-wheel.sh). WHEEL_ARGS go to pytest.
test-wheel: setup
	PYTHON=$(BIN)/python BASE_PYTHON=$(PY) scripts/test-wheel.sh $(WHEEL_ARGS)

# The example third-party driver (examples/driver-plugin/), installed from its folder into the
# venv as a hardware maker's package would be, then its own tests: listed by `gyroservice
# drivers`, options validated by check-config, a capture replayed end to end.
test-plugin: setup
	$(BIN)/pip install --quiet ./examples/driver-plugin
	cd examples/driver-plugin && ../../$(BIN)/python -m pytest -q -p no:cacheprovider tests

# Real SocketCAN tests: in a QEMU VM where the kernel has no CAN (docs/guide/vcan.md). VCAN_ARGS go to pytest.
test-vcan: setup
	scripts/vm/run-vcan-tests.sh $(VCAN_ARGS)

bench: setup
	$(BIN)/gyroservice bench --out docs/reports/bench

clean:
	rm -rf $(VENV) build dist *.egg-info .pytest_cache

clean-vm:
	rm -rf .vm
