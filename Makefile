# Set up a virtual environment and run the project's jobs. DDS stays on this machine:
# every job here runs with LOCALHOST discovery and its own domain id.
PYTHON ?= python3.11
VENV ?= .venv
BIN := $(VENV)/bin
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= 42

.PHONY: setup demo simulate-demo report-docs test lint format bench clean

$(BIN)/.installed: setup.py setup.cfg package.xml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip
	$(BIN)/pip install -e ".[ros,test]"
	touch $@

setup: $(BIN)/.installed

# The main job with the loop closed (docs/closed_loop.md); `cable-calibration live` alone is the bag job.
demo: setup
	$(BIN)/cable-calibration live --closed-loop --report build/report

# The report of the bundled recording, committed under docs/report/ (docs/report.md).
report-docs: setup
	mkdir -p build
	$(BIN)/cable-calibration replay bags/paper_robot --quiet --output build/paper_robot_result.yaml
	$(BIN)/cable-calibration report build/paper_robot_result.yaml --bag bags/paper_robot --out docs/report

simulate-demo: setup
	$(BIN)/cable-calibration demo

test: setup
	$(BIN)/python -m pytest -q

# The linter and the formatter's check (ruff.toml); `make format` rewrites what the check refuses.
lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: setup
	$(BIN)/ruff format .

bench: setup
	$(BIN)/python bench/identification.py
	$(BIN)/python bench/identification_job.py
	$(BIN)/python bench/sensors.py
	$(BIN)/python bench/change.py
	$(BIN)/python bench/robots.py
	$(BIN)/python bench/rotations.py
	$(BIN)/python bench/replay.py
	$(BIN)/python bench/node.py
	$(BIN)/python bench/sensor_sets.py
	$(BIN)/python bench/guidance.py
	$(BIN)/python bench/window_exchange.py
	$(BIN)/python bench/closed_loop.py

clean:
	rm -rf $(VENV) build *.egg-info
