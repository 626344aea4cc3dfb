# Two entry points (see README): `make demo` runs the main job, `make test` runs the tests (all but
# the long ones marked slow, which `make test-slow` runs; CI runs both, `make test-all` in one go).
# Both create the virtualenv on first use with the exact versions of constraints.txt.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: demo check-demo test test-slow test-all lint install sysdeps

# Debian 12 packages of ROS 1 (ros_comm 1.15) for the system Python 3.11, and its numpy.
ROS_PACKAGES := python3-rospy python3-roslaunch ros-core python3-sensor-msgs python3-nav-msgs \
  python3-geometry-msgs python3-numpy

# Off-screen rendering on a CPU machine needs Mesa's OSMesa (Debian libosmesa6), the browser test of
# `mjnav replay` a headless Chromium (Debian chromium), the ROS node test ROS 1 (ROS_PACKAGES).
# Installed when running as root with apt and missing; otherwise those tests skip and `mjnav
# render` says what is missing.
sysdeps:
	@if ! ldconfig -p 2>/dev/null | grep -q libOSMesa; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    (apt-get update -qq && apt-get install -y -qq libosmesa6 >/dev/null) || \
	      echo "warning: could not install libosmesa6; rendering tests will be skipped"; \
	  else echo "note: libosmesa6 not found (apt-get install libosmesa6) for CPU rendering"; fi; \
	fi
	@# Headless Chromium for the browser test of `mjnav replay` pages (tests/test_replay.py).
	@if ! command -v chromium >/dev/null; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null) || \
	      echo "warning: could not install chromium; the replay browser test will be skipped"; \
	  else echo "note: chromium not found (apt-get install chromium) for the replay browser test"; fi; \
	fi

	@# ROS 1 (Debian 12's ros_comm) and numpy for the system Python, for the ROS node test
	@# (tests/test_ros_node.py runs train/ros_node.py against a real roscore).
	@if ! command -v roscore >/dev/null || ! /usr/bin/python3 -c "import rospy, numpy" 2>/dev/null; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $(ROS_PACKAGES) >/dev/null) || \
	      echo "warning: could not install ROS 1; the ROS node test will be skipped"; \
	  else echo "note: ROS 1 not found (apt-get install $(ROS_PACKAGES)) for the ROS node test"; fi; \
	fi

$(VENV)/.installed: pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -c constraints.txt -e ".[dev]"
	touch $@

install: $(VENV)/.installed

demo: $(VENV)/.installed sysdeps
	$(BIN)/mjnav demo --force

# The demo again, its table compared with the figure the README quotes (docs/demo.md).
check-demo: $(VENV)/.installed
	mkdir -p out
	$(BIN)/mjnav demo --out '' | tee out/demo_output.txt
	$(BIN)/python train/check_readme_demo.py out/demo_output.txt

# The suite on both cores; the three targets below differ only in which tests they select.
PYTEST := $(BIN)/python -m pytest -q -n 2 --dist worksteal --durations=15

# Every test but the long ones marked slow: 6-7 minutes on the 2-core machine at its fast reading,
# 18 at its slow one (docs/benchmarks.md, "The suite split in two, and the machine's speed").
test: $(VENV)/.installed sysdeps
	$(PYTEST) -m "not slow" tests

# The long tests (multi-process launches and kills, trainings that must learn, the demo): CI runs
# them after `make test`, so nothing lands untested.
test-slow: $(VENV)/.installed sysdeps
	$(PYTEST) -m slow tests

# Both in one pytest session.
test-all: $(VENV)/.installed sysdeps
	$(PYTEST) tests

lint: $(VENV)/.installed
	$(BIN)/ruff check mjnav tests train && $(BIN)/ruff format --check mjnav tests train
