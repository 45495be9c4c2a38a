# Two commands for a new user:  make demo   and   make test
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: setup demo test test-host test-vcan bench clean clean-vm system-deps

$(BIN)/gyroservice: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $@

setup: $(BIN)/gyroservice

# Simulated FOG100 -> gyroservice daemon -> NMEA 2000 on a virtual CAN bus -> decoded heading.
demo: setup
	$(BIN)/python -m gyroservice.demo

# Host tests, then the real-SocketCAN (vcan) tests.
test: setup
	@[ "$${CI:-}" != true ] || $(MAKE) --no-print-directory system-deps
	$(BIN)/python -m pytest -q -m "not vcan"
	$(MAKE) --no-print-directory test-vcan

test-host: setup
	$(BIN)/python -m pytest -q -m "not vcan"

# Real SocketCAN tests: in a QEMU VM where the kernel has no CAN (docs/vcan.md). VCAN_ARGS go to pytest.
test-vcan: setup
	scripts/vm/run-vcan-tests.sh $(VCAN_ARGS)

bench: setup
	$(BIN)/gyroservice bench --out docs/bench

# System packages host tests need (strace, libseccomp bindings, systemd-analyze: hardening
# checks in tests/test_systemd.py; gpsd: tests/test_gpsd.py). `make test` runs this when
# CI=true (those tests fail there, and skip elsewhere, when a package is missing).
SYSTEM_DEPS := strace python3-seccomp systemd gpsd util-linux
system-deps:
	@if command -v strace >/dev/null && command -v gpsd >/dev/null && command -v systemd-analyze >/dev/null \
	    && /usr/bin/python3 -c 'import seccomp' 2>/dev/null; then echo "system-deps: present"; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $(SYSTEM_DEPS); \
	else echo "system-deps: install $(SYSTEM_DEPS) (apt-get as root)"; exit 1; fi

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache

clean-vm:
	rm -rf .vm
