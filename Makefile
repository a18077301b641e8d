# Two commands from a fresh clone: `make demo` and `make test`.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

.PHONY: demo test test-slow check lint format setup clean clean-cache

$(STAMP): pyproject.toml
	@$(PY) -c 'import sys; assert sys.version_info >= (3, 10), "Python >= 3.10 needed"'
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev,cluster]'
	@$(BIN)/python -c 'import ctypes.util, sys; sys.exit(0 if ctypes.util.find_library("EGL") else 1)' || \
		echo "warning: libEGL not found; headless rendering needs Debian packages libegl1 libgl1-mesa-dri (apt-get install libegl1 libgl1-mesa-dri)"
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(BIN)/stairclimb climb --out runs/demo

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

check: lint

test: $(STAMP) lint
	$(BIN)/pytest -q

test-slow: $(STAMP)
	$(BIN)/pytest -q -m slow

clean: clean-cache
	rm -rf $(VENV) runs .pytest_cache .ruff_cache

# numba's on-disk kernel caches (*.nbi / *.nbc): numba checks each against its own source
# file only, so a change to a kernel another file's kernel calls can leave a stale one.
clean-cache:
	find models perception planning sim scripts -name '*.nb[ic]' -delete
