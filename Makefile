# cyl_locator developer entry points. Everything runs inside .venv (created on first use).
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
DEMO_OUT ?= demo_output

.PHONY: venv test lint demo bench bench-full docs fuzz clean fallback-tf2-msgs

venv: $(STAMP)

INTERFACES := $(wildcard cyl_locator_interfaces/*.txt cyl_locator_interfaces/*.xml cyl_locator_interfaces/msg/*.msg \
	cyl_locator_interfaces/srv/*.srv cmake/*.cmake ros_fallback/*/*.txt ros_fallback/*/*.xml ros_fallback/*/msg/*.msg)
# The venv is an install prefix like the ROS wheels in it: the typed interfaces are built and installed into it.
ROS_ENV := AMENT_PREFIX_PATH=$(CURDIR)/$(VENV) CMAKE_PREFIX_PATH=$(CURDIR)/$(VENV) PATH=$(CURDIR)/$(BIN):$$PATH

# Re-installs only when the pinned requirements, the package metadata or the interfaces change.
$(STAMP): requirements.txt setup.py setup.cfg package.xml $(INTERFACES)
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -r requirements.txt
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation --use-pep517 -e .
	mkdir -p build
	$(ROS_ENV) $(BIN)/cmake -S cyl_locator_interfaces -B build/interfaces -DCMAKE_INSTALL_PREFIX=$(CURDIR)/$(VENV) \
		-DPython3_EXECUTABLE=$(CURDIR)/$(BIN)/python -DBUILD_TESTING=OFF > build/interfaces.log 2>&1 \
		|| (cat build/interfaces.log; exit 1)
	$(ROS_ENV) $(BIN)/cmake --build build/interfaces -j2 >> build/interfaces.log 2>&1 || (cat build/interfaces.log; exit 1)
	$(BIN)/cmake --install build/interfaces >> build/interfaces.log 2>&1 || (cat build/interfaces.log; exit 1)
	$(BIN)/python -c "import tf2_msgs" 2>/dev/null || $(MAKE) --no-print-directory fallback-tf2-msgs
	$(BIN)/python -c "from cyl_locator.locate.pipeline import warm_up; print(f'locator kernels compiled in {warm_up():.0f} s')"
	touch $(STAMP)

# tf2_msgs is not on the package index: its TFMessage built into the venv (ros_fallback/tf2_msgs, see there)
fallback-tf2-msgs:
	$(ROS_ENV) $(BIN)/cmake -S ros_fallback/tf2_msgs -B build/tf2_msgs -DCMAKE_INSTALL_PREFIX=$(CURDIR)/$(VENV) \
		-DPython3_EXECUTABLE=$(CURDIR)/$(BIN)/python -DBUILD_TESTING=OFF > build/tf2_msgs.log 2>&1 \
		|| (cat build/tf2_msgs.log; exit 1)
	$(ROS_ENV) $(BIN)/cmake --build build/tf2_msgs -j2 >> build/tf2_msgs.log 2>&1 || (cat build/tf2_msgs.log; exit 1)
	$(BIN)/cmake --install build/tf2_msgs >> build/tf2_msgs.log 2>&1 || (cat build/tf2_msgs.log; exit 1)

lint: venv
	$(BIN)/ruff check .

# two workers, a module at a time each, the longest modules first (test/conftest.py's LONGEST_FIRST; README)
test: lint
	$(BIN)/python -m pytest -n 2 --dist loadfile --no-loadscope-reorder

demo: venv
	$(BIN)/cyl-sim --out $(DEMO_OUT) --n 3 --seed 1
	$(BIN)/cyl-sim --out $(DEMO_OUT)/bad --n 7 --seed 2 --bad
	$(BIN)/cyl-locate --calib $(DEMO_OUT)/stereo.yaml --dir $(DEMO_OUT) --debug-image $(DEMO_OUT)/overlays
	$(BIN)/cyl-locate --calib $(DEMO_OUT)/stereo.yaml --dir $(DEMO_OUT)/bad --debug-image $(DEMO_OUT)/bad/overlays \
		|| echo "demo: the bad cases are refused with their reasons (or located), as they should be"
	@echo "demo: stereo pairs, calibration and ground truth in $(DEMO_OUT)/ (bad cases in $(DEMO_OUT)/bad/);"
	@echo "demo: cyl-locate results above, overlays in $(DEMO_OUT)/overlays/ and $(DEMO_OUT)/bad/overlays/"
	ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST $(BIN)/cyl-demo --cycles 10 --far 3 --out $(DEMO_OUT)/cell

# About 20 minutes on two cores; the locator, recognition, overview and cell benches run part of their sets
# (bench-full: all of them, --full, about 55 minutes). Then doc/benchmarks.md from the results.
bench: venv
	$(BIN)/python bench/sim_render.py
	$(BIN)/python bench/locator.py $(FULL)
	$(BIN)/python bench/ros_pipeline.py
	$(BIN)/python bench/recognition.py $(FULL)
	ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST $(BIN)/python bench/cell.py $(FULL)
	$(BIN)/python bench/bag_replay.py
	$(BIN)/python bench/ursim_clock.py
	$(BIN)/python bench/overview.py $(FULL)
	$(BIN)/python tools/benchmark_docs.py

bench-full:
	$(MAKE) bench FULL=--full

docs: venv
	$(BIN)/python tools/parameter_docs.py
	$(BIN)/python tools/benchmark_docs.py

fuzz: venv
	OPENBLAS_NUM_THREADS=1 $(BIN)/python bench/fuzz.py

clean:
	rm -rf $(VENV) build install log $(DEMO_OUT) *.egg-info
