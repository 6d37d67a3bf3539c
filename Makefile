# cone_manipulator: set-up, tests, demo, lint.
#   make setup   create .venv, install pinned dependencies, build the interfaces
#   make test    run the test suite (ROS traffic stays on loopback)
#   make demo    run the demo
#   make lint    ruff (flake8 + pydocstyle rules, see ruff.toml)
#   make bench   run the benchmark scripts bench/bench_*.py
#   make colcon-check   build the repository with colcon in a temporary copy

VENV := .venv
PY := $(VENV)/bin/python

# ROS 2 traffic of tests, demo and benchmarks stays on this machine, in a
# domain of its own (test/conftest.py also gives each test process its own
# domain id, or CONE_TEST_DOMAIN_ID).
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= 42

PYTEST_ARGS ?=

.PHONY: setup test demo lint bench colcon-check

setup:
	bash tools/setup.sh

test: setup
	$(PY) -m pytest test -ra --timeout=900 $(PYTEST_ARGS)

demo: setup
	$(VENV)/bin/cone-manipulator demo

lint: setup
	$(VENV)/bin/ruff check cone_manipulator test bench setup.py

# Each bench/bench_*.py is a script; they run one after the other.
bench: setup
	@set -e; found=0; for script in bench/bench_*.py; do \
		[ -e "$$script" ] || continue; found=1; echo "== $$script"; $(PY) "$$script"; done; \
		[ $$found = 1 ] || echo "no bench/bench_*.py scripts yet"

colcon-check: setup
	bash tools/colcon_check.sh
