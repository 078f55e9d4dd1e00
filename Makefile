# softcath: the two commands of the README, and the steps they are made of.
#   make run   set up, then run the main job on the paper's prototype (simulated hardware)
#   make test  set up everything the tests need, then run the whole test suite

PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
OUT    ?= out

.PHONY: run test test-core setup setup-python setup-system build bench lint clean

# The main job: the teleoperation page on the simulator; it prints the URL to open.
# Other back-ends or flags: make run TELEOP_ARGS="--backend simavr --record out/session.db"
TELEOP_ARGS ?=
run: setup-python
	@mkdir -p $(OUT)
	$(VENV)/bin/softcath teleop $(TELEOP_ARGS)

# Everything a test needs is installed above, so no test may skip (tests/conftest.py).
test: setup build
	SOFTCATH_NO_SKIP=1 $(PY) -m pytest

# The suite on a core-only install (numpy + scipy and the test runner): the
# extras' tests skip, the rest must pass. Run by .ci/run after `make test`.
test-core: build
	PYTHON=$(PYTHON) bash scripts/test-core.sh

setup: setup-system setup-python

# Debian packages for the firmware (avr-gcc, simavr) and the browser tests (chromium).
setup-system:
	bash scripts/setup-system.sh

setup-python: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[all,dev,test]'
	touch $@

# Firmware ELF and the simavr harness (firmware/Makefile).
build:
	@if [ -f firmware/Makefile ]; then $(MAKE) -C firmware; fi

bench: setup-python
	$(VENV)/bin/softcath bench

lint: setup-python
	$(VENV)/bin/ruff check src tests benchmarks

clean:
	rm -rf $(VENV) $(OUT) build dist src/*.egg-info .pytest_cache .hypothesis
	@if [ -f firmware/Makefile ]; then $(MAKE) -C firmware clean; fi
