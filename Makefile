# Two entry points: `make demo` (the main job) and `make test` (lint, then the suite; .ci/run calls
# it). `make test-fast` lints and runs tests/unit only (pure logic in one process, under a minute).
# Each creates .venv from requirements.lock on first use; nothing needs to be installed by hand.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
UV_VERSION := 0.13.14

.PHONY: venv demo test test-fast test-compose lock schemas clean browser

# Dependencies are compiled to bytecode once, here: where PYTHONDONTWRITEBYTECODE is set (as on this
# machine) every process would otherwise compile scipy, pydantic, ... from source again at each import
# (measured: 5.3 s of CPU to import the services' modules, 1.8 s compiled).
$(BIN)/.installed: requirements.lock pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --disable-pip-version-check uv==$(UV_VERSION)
	$(BIN)/uv pip sync --quiet --compile-bytecode --python $(BIN)/python requirements.lock
	$(BIN)/uv pip install --quiet --python $(BIN)/python --no-deps -e .
	$(BIN)/python -c 'import services.robot.motion'  # numba compiles the robot's kernels (IK, pose limiter) into its cache (~25 s, once)
	touch $@

venv: $(BIN)/.installed

demo: venv
	$(BIN)/teleop up --duration 20 --shape square --profile realistic --rerun save:demo.rrd

test: venv browser
	$(BIN)/ruff check .  # lint first (seconds; [tool.ruff] in pyproject.toml): a finding fails the suite
	$(BIN)/ruff format --check .  # the code as ruff format writes it
	$(BIN)/python -m pytest -q -rs  # -rs: each skipped test with its reason

# While you work: tests/integration (processes, a real router, franky-sim, a browser, long
# simulations) left out.
test-fast: venv
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python -m pytest tests/unit -q -rs

# The containers, run: build the image, bring up docker-compose.yml and deploy/compose.secure.yml, judge
# each settled stack from the host (teleop/compose_check.py), take them down (deploy/test_compose.sh;
# its runs on this machine: docs/test-compose.md).
test-compose: venv
	deploy/test_compose.sh

# Headless Chromium for the web viewer test, from Debian's packages (root only; the test is
# reported as skipped where it cannot be installed).
browser:
	@command -v chromium >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 && \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null) || \
	  echo "chromium not installed: the web viewer test will be skipped"; }

lock: venv
	$(BIN)/uv pip compile --quiet -p 3.11 requirements.in -o requirements.lock

schemas: venv
	$(BIN)/python -m schemas.export

clean:
	rm -rf $(VENV) demo.rrd
