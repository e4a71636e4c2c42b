# predator_ros: one-command environment, tests and demo on Debian 12 with Python 3.11.
# Every target is idempotent; stamps under .venv/.stamps record finished steps, and an existing
# .venv is reused as it is, never deleted or recreated.

SHELL := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c
.DEFAULT_GOAL := help

PYTHON ?= python3
VENV := $(CURDIR)/.venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip
STAMPS := $(VENV)/.stamps
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

# cmake/g++/make build the interface packages; the libraries are what open3d-cpu links against.
APT_PACKAGES := cmake g++ make libusb-1.0-0 libgl1 libegl1 libx11-6 libudev1 libgomp1

# The ROS 2 wheels live in the venv: it is the ament prefix for lookups and for cmake builds.
ROS_ENV := PATH="$(VENV)/bin:$$PATH" AMENT_PREFIX_PATH="$(VENV)" CMAKE_PREFIX_PATH="$(VENV)"
# Tests talk DDS on this machine only, in a domain of their own (a pid-derived id in 1..100).
ifndef ROS_DOMAIN_ID
ROS_DOMAIN_ID := $(shell echo $$(( $$$$ % 100 + 1 )))
endif
TEST_ENV := $(ROS_ENV) ROS_DOMAIN_ID=$(ROS_DOMAIN_ID) ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST

INTERFACE_PACKAGES := interfaces/tf2_msgs predator_ros_interfaces
INTERFACE_SOURCES := $(shell find $(INTERFACE_PACKAGES) -type f)
PACKAGE_SOURCES := setup.py setup.cfg package.xml resource/predator_ros \
                   $(wildcard config/*.yaml config/*.rviz config/*.json bags/sample_drive/*) \
                   $(shell find predator_ros -name '*.py') \
                   $(wildcard predator_ros/weights/*.pt predator_ros/model/*.npy)

.PHONY: help setup apt test test-fast demo clean

help:
	@echo "make setup  apt packages, .venv (torch CPU, ROS 2 wheels, requirements.txt), interfaces, predator_ros"
	@echo "make lint   setup, then ruff check and ruff format --check (ruff.toml)"
	@echo "make test   setup and lint, then the test suite (pytest tests/) on loopback DDS; PYTEST_ARGS=... narrows it"
	@echo "make test-fast  setup, then the tests not marked slow (pytest -m 'not slow')"
	@echo "make demo   setup, then the end-to-end demo"
	@echo "make clean  remove build/ (keeps .venv)"

setup: apt $(STAMPS)/package

apt:
	@missing=""; for p in $(APT_PACKAGES); do \
	  dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" || missing="$$missing $$p"; \
	done; \
	if [ -n "$$missing" ]; then \
	  echo "apt: installing$$missing"; \
	  $(SUDO) apt-get update -qq; \
	  DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq --no-install-recommends $$missing; \
	fi

$(PY):
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info[:2] == (3, 11) else \
	  "predator_ros needs Python 3.11 (the ROS 2 wheels are cp311); got " + sys.version + "; set PYTHON=")'
	$(PYTHON) -m venv $(VENV)

# torch first and on its own: an unpinned torch (or a package asking for one) pulls a CUDA build.
$(STAMPS)/torch: | $(PY)
	$(PIP) install torch==2.13.0
	@mkdir -p $(STAMPS) && touch $@

$(STAMPS)/requirements: requirements.txt $(STAMPS)/torch
	$(PIP) install -r requirements.txt
	@touch $@

# The wheels' exported cmake targets hard-code the include dirs of the machine that built them;
# point them at this venv's Python and numpy headers, then build the interfaces into the venv.
$(STAMPS)/interfaces: $(STAMPS)/requirements $(INTERFACE_SOURCES)
	py_inc=$$($(PY) -c 'import sysconfig; print(sysconfig.get_paths()["include"])'); \
	np_inc=$$($(PY) -c 'import numpy; print(numpy.get_include())'); \
	{ grep -rl --include='*.cmake' /opt/python/cp311-cp311 $(VENV)/share || true; } | xargs -r sed -i \
	  -e "s|/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include|$$np_inc|g" \
	  -e "s|/opt/python/cp311-cp311/include/python3.11|$$py_inc|g"
	for pkg in $(INTERFACE_PACKAGES); do \
	  build=build/cmake/$$(basename $$pkg); \
	  $(ROS_ENV) cmake -S $$pkg -B $$build -DCMAKE_INSTALL_PREFIX=$(VENV) -DPython3_EXECUTABLE=$(PY) \
	    -DBUILD_TESTING=OFF -DCMAKE_BUILD_TYPE=Release --log-level=WARNING; \
	  $(ROS_ENV) MAKEFLAGS=--no-print-directory cmake --build $$build -j 2; \
	  $(ROS_ENV) cmake --install $$build > /dev/null; \
	done
	@touch $@

# A real install (not -e): only that puts the ament index marker, package.xml and config in share/.
# setuptools leaves build/lib behind, and would ship deleted modules from it next time: remove it.
$(STAMPS)/package: $(STAMPS)/interfaces $(PACKAGE_SOURCES)
	rm -rf build/lib build/bdist.* predator_ros.egg-info
	$(PIP) install --no-deps --no-build-isolation --quiet .
	rm -rf build/lib build/bdist.* predator_ros.egg-info
	@touch $@

# ruff.toml: lint and formatting, checked before the tests (pre-commit runs the same on each commit).
lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

# PYTEST_ARGS narrows a run, e.g. make test PYTEST_ARGS="-k conversions". A run that collects no
# test exits 5, which fails the target.
test: setup lint
	$(TEST_ENV) $(PY) -m pytest -p no:cacheprovider $(PYTEST_ARGS) tests

# The quick subset: still real rclpy, DDS, bags and Open3D, without the tests marked slow (tests/conftest.py).
test-fast: setup
	$(TEST_ENV) $(PY) -m pytest -p no:cacheprovider -m "not slow" $(PYTEST_ARGS) tests

demo: setup
	$(TEST_ENV) $(PY) -m predator_ros.replay.demo

clean:
	rm -rf build predator_ros.egg-info
