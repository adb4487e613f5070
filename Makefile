# `make demo` and `make test` each set up .venv when needed, then do their job.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: setup demo test lint bench clean

setup: $(STAMP)

# The install is editable (scikit-build-core's editable mode): Python files are
# used from the source tree, the compiled part (masterhelper._cascade, from
# src/*.cpp) is built into build/<wheel tag>/ and installed into the venv.
# `make setup` after a C++ or CMake change rebuilds it incrementally (only what
# changed; no build isolation, so the build requirements of pyproject.toml are
# installed into the venv first).
$(STAMP): pyproject.toml CMakeLists.txt $(wildcard src/*.cpp) $(wildcard src/*.hpp)
	@command -v c++ >/dev/null 2>&1 && command -v cmake >/dev/null 2>&1 || \
	  { echo "masterhelper builds a C++17 extension: install a C++ compiler and CMake >= 3.18 (Debian/Ubuntu: apt-get install g++ cmake)"; exit 1; }
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -c 'import sys, tomllib; print("\n".join(tomllib.load(open("pyproject.toml", "rb"))["build-system"]["requires"]))' > $(VENV)/build-requirements.txt
	$(PY) -m pip install --quiet -r $(VENV)/build-requirements.txt
	@# With --no-build-isolation below, a dependency published only as an sdist
	@# (empy, under the ROS 2 message packages) is built in this venv, whose
	@# setuptools needs the wheel package for it.
	$(PY) -m pip install --quiet wheel
	$(PY) -m pip install --quiet --no-build-isolation -e '.[test,bench,ros2]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/masterhelper demo

# On every core (pytest-xdist), a test file's tests on one worker (--dist loadfile), so
# that a module-scoped fixture (a simulated run, a Dask cluster, the built wheel) is
# built once.
# The ROS 2 tests run real-time loops (two processes at 1 kHz): alone, after the
# parallel suite, so that its workers do not take their cores.
test: $(STAMP)
	$(PY) -m pytest -q -n auto --dist loadfile --ignore tests/test_ros2.py
	@# The ROS 2 real-time loops share 2 cores with the machine: a loop held off its
	@# core for tens of ms fails a timing assertion now and then. The failed tests run
	@# once more (pytest --last-failed); failing twice fails the suite.
	$(PY) -m pytest -q tests/test_ros2.py || $(PY) -m pytest -q --last-failed tests/test_ros2.py

lint: $(STAMP)
	$(VENV)/bin/ruff check masterhelper tests benchmarks robots

bench: $(STAMP)
	$(PY) benchmarks/bench_cascade.py --json benchmarks/results/cascade.json
	$(PY) benchmarks/bench_sim.py --json benchmarks/results/sim.json

clean:
	rm -rf $(VENV) runs build *.egg-info
