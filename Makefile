# Everything a fresh machine with python3 needs: a venv in .venv holding exactly the packages of
# requirements.lock (the package, its test tools, the installers and the locking tool uv), checked by hash.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
LOCK := requirements.lock
LATEST_VENV := .venv-latest
ROBOTS_LOCK := requirements-robots.lock
ROBOTS_VENV := .venv-robots
LOCK_FLAGS := pyproject.toml --extra test --group install-tools --universal --python-version 3.11 --generate-hashes

# A new venv each time the lock or pyproject.toml moves: a package the lock dropped does not linger.
$(STAMP): pyproject.toml $(LOCK)
	rm -rf $(VENV)
	python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --require-hashes --no-deps -r $(LOCK)
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	$(PY) -m pip check
	touch $(STAMP)

.PHONY: setup run test lint soak lock test-latest check-robots clean
setup: $(STAMP)

run: $(STAMP)
	$(VENV)/bin/nasrem run configs/puma.yaml

lint: $(STAMP)
	$(VENV)/bin/ruff check nasrem tests scripts
	$(VENV)/bin/ruff format --check nasrem tests scripts
	$(VENV)/bin/mypy
	$(VENV)/bin/lint-imports

test: lint
	$(VENV)/bin/python -m pytest -q

# The real-time checks (they depend on the host's speed, so they are not part of `make test`): the CI
# soak schedule (every fault kind) judged against its goals, then the quick bench against its goals.
SOAK_FAULTS := --fault kill:dynamics@3 --fault stop:dynamics@11:0.6 --fault sensor-nan:joint2@12.9 \
	--fault sensor-spike:joint3@15.1:0.5:0.003 --fault sensor-dropout:wrist@17.3:0.5 \
	--fault stop:kinematics@20:1.5 --fault kill:executor@27
soak: $(STAMP)
	mkdir -p runs
	$(VENV)/bin/nasrem soak configs/puma.yaml --duration 34 --cores 0,1 $(SOAK_FAULTS) --summary runs/soak.json
	$(VENV)/bin/nasrem bench --quick --summary runs/bench-quick.json

# Re-resolve the lock from the newest releases that pyproject.toml's ranges allow.
lock: $(STAMP)
	$(VENV)/bin/uv pip compile $(LOCK_FLAGS) --upgrade --quiet -o $(LOCK)
	$(VENV)/bin/uv pip compile $(LOCK_FLAGS) --extra robots --constraint $(LOCK) --quiet -o $(ROBOTS_LOCK)

# The serial arms of example-robot-data (UR5, Panda) through `nasrem robot check` and configs/any_robot.yaml,
# a table of the results; not in CI (a 131 MB package, in a venv of its own from requirements-robots.lock).
$(ROBOTS_VENV)/.installed-stamp: pyproject.toml $(ROBOTS_LOCK)
	rm -rf $(ROBOTS_VENV)
	python3 -m venv $(ROBOTS_VENV)
	$(ROBOTS_VENV)/bin/python -m pip install --quiet --require-hashes --no-deps -r $(ROBOTS_LOCK)
	$(ROBOTS_VENV)/bin/python -m pip install --quiet --no-deps --no-build-isolation -e .
	$(ROBOTS_VENV)/bin/python -m pip check
	touch $@

check-robots: $(ROBOTS_VENV)/.installed-stamp
	$(ROBOTS_VENV)/bin/python scripts/check_robots.py

# The suite against the newest releases, unpinned, in a venv of its own: drift shows before it bites.
test-latest: $(STAMP)
	rm -rf $(LATEST_VENV)
	python3 -m venv $(LATEST_VENV)
	$(LATEST_VENV)/bin/python -m pip install --quiet --upgrade pip setuptools wheel
	$(LATEST_VENV)/bin/python -m pip install --quiet -e '.[test]'
	$(LATEST_VENV)/bin/python -m pip list --format=freeze
	$(LATEST_VENV)/bin/ruff check nasrem tests scripts
	$(LATEST_VENV)/bin/mypy
	NASREM_UNLOCKED=1 $(LATEST_VENV)/bin/python -m pytest -q

clean:
	-$(VENV)/bin/nasrem clean
