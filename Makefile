# cyl_locator developer entry points. Everything runs inside .venv (created on first use).
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
DEMO_OUT ?= demo_output

.PHONY: venv test lint demo bench clean

venv: $(STAMP)

# Re-installs only when the pinned requirements or the package metadata change.
$(STAMP): requirements.txt setup.py setup.cfg package.xml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -r requirements.txt
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation --use-pep517 -e .
	touch $(STAMP)

lint: venv
	$(BIN)/ruff check .

test: lint
	$(BIN)/python -m pytest

demo: venv
	$(BIN)/cyl-sim --out $(DEMO_OUT) --n 3 --seed 1
	$(BIN)/cyl-sim --out $(DEMO_OUT)/bad --n 7 --seed 2 --bad
	$(BIN)/cyl-locate --calib $(DEMO_OUT)/stereo.yaml --dir $(DEMO_OUT) --debug-image $(DEMO_OUT)/overlays
	$(BIN)/cyl-locate --calib $(DEMO_OUT)/stereo.yaml --dir $(DEMO_OUT)/bad --debug-image $(DEMO_OUT)/bad/overlays \
		|| echo "demo: the bad cases are refused with their reasons (or located), as they should be"
	@echo "demo: stereo pairs, calibration and ground truth in $(DEMO_OUT)/ (bad cases in $(DEMO_OUT)/bad/);"
	@echo "demo: cyl-locate results above, overlays in $(DEMO_OUT)/overlays/ and $(DEMO_OUT)/bad/overlays/"
	ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST $(BIN)/cyl-demo --cycles 10 --far 3 --out $(DEMO_OUT)/cell

bench: venv
	$(BIN)/python bench/sim_render.py
	$(BIN)/python bench/locator.py
	$(BIN)/python bench/ros_pipeline.py
	$(BIN)/python bench/recognition.py
	ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST $(BIN)/python bench/cell.py
	$(BIN)/python bench/overview.py

clean:
	rm -rf $(VENV) build install log $(DEMO_OUT) *.egg-info
