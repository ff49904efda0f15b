# Two entry points: `make demo` and `make test`. Each sets everything up on a fresh machine.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

.PHONY: demo test setup lint bench clean

$(STAMP): pyproject.toml requirements.lock scripts/setup-system.sh CMakeLists.txt $(wildcard kernel/*.cpp kernel/*.hpp)
	bash scripts/setup-system.sh
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -c requirements.lock -e ".[dev]"
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(BIN)/opspace demo --out runs

# Tests on both cores (one worker per file: module fixtures are shared within a file). The whole
# suite runs with the compiled kernel; the dynamics, control, strips and cooperation tests then
# run again on the numpy reference (OPSPACE_KERNEL=0), leaving out the kernel-vs-reference ones
# and the long backend-independent ones (marker `once`: robustness, faults, run-folder bookkeeping).
PYTEST          := $(BIN)/python -m pytest -q -n 2 --dist loadfile
REFERENCE_TESTS := tests/test_dynamics.py tests/test_control.py tests/test_robots.py \
                   tests/test_humanoid.py tests/test_force.py tests/test_compliance.py \
                   tests/test_strip.py tests/test_strip_geometry.py tests/test_avoid.py \
                   tests/test_cooperation.py tests/test_augmented.py tests/test_virtual_linkage.py \
                   tests/test_validate.py tests/test_urdf_robots.py tests/test_named_robots.py \
                   tests/test_session.py tests/test_bad_input.py tests/test_safety.py

test: $(STAMP)
	$(PYTEST)
	OPSPACE_KERNEL=0 $(PYTEST) -m "not compiled and not once" $(REFERENCE_TESTS)

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks examples

bench: $(STAMP)
	$(BIN)/opspace bench

clean:
	rm -rf $(VENV) runs .pytest_cache
