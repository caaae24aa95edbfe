# Two entry points for a fresh Debian machine (see README):
#   make demo   -- set up, then run the main job on a small default case
#   make test   -- set up, then run the test suite
#   make lock   -- re-resolve requirements.lock from pyproject.toml's ranges (throwaway venv)
# Both are idempotent: system packages and the virtual environment are
# installed only when missing or when pyproject.toml or the lock changed.
# The environment is the lock's exact versions; `make setup LOCK=` (or `make test LOCK=`)
# installs the newest versions pyproject.toml allows instead.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
LOCK   ?= requirements.lock
STAMP  := $(VENV)/.installed$(if $(LOCK),-lock,-latest)
NUMBA_STAMP := $(VENV)/.numba-cache-stamp
# Shared libraries that the gmsh and VTK wheels load (off-screen EGL rendering for pyvista).
SYSPKGS := libglu1-mesa libgl1 libxcursor1 libxft2 libxinerama1 libgomp1 libegl1 libegl-mesa0 libgl1-mesa-dri
export VTK_DEFAULT_OPENGL_WINDOW := vtkEGLRenderWindow
export MPLBACKEND := Agg

.PHONY: setup sysdeps lock petsc demo test bench docs clean

setup: sysdeps $(STAMP) $(NUMBA_STAMP)

# Numba's on-disk cache (cache=True) is keyed on each kernel's own file only: a change in a
# helper it inlines from another file would leave stale machine code. Clear it whenever any
# source file changed.
$(NUMBA_STAMP): $(shell find chemcompact_core dem porescale chemcompact -name '*.py' 2>/dev/null) | $(STAMP)
	find chemcompact_core dem porescale chemcompact -name '*.nbi' -delete -o -name '*.nbc' -delete
	touch $(NUMBA_STAMP)

sysdeps:
	@missing=$$(for p in $(SYSPKGS); do dpkg -s $$p >/dev/null 2>&1 || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  echo "installing system packages: $$missing"; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing; \
	fi; \
	$(PYTHON) -c "import venv, ensurepip" 2>/dev/null || { \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq python3-venv; }

# A fresh venv each time (--clear), so that nothing outside the lock is left over. With a lock:
# its pins (pip, setuptools and wheel included), then the project itself, editable, without
# dependencies and built with the locked setuptools.
$(STAMP): pyproject.toml $(LOCK)
	$(PYTHON) -m venv --clear $(VENV)
ifneq ($(LOCK),)
	$(BIN)/pip install -q -r $(LOCK)
	$(BIN)/pip install -q --no-deps --no-build-isolation -e .
	$(BIN)/python .ci/lock.py --check $(LOCK)
else
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test,dev]'
endif
	$(BIN)/pip check
	touch $(STAMP)

# Re-resolve the lock: the newest versions pyproject.toml's ranges allow (extras test + dev) in a
# throwaway venv, written with exact versions and platform markers by .ci/lock.py.
lock: sysdeps
	@tmp=$$(mktemp -d) && trap 'rm -rf "$$tmp"' EXIT && \
	$(PYTHON) -m venv "$$tmp/venv" && \
	"$$tmp/venv/bin/pip" install -q --upgrade pip setuptools wheel && \
	"$$tmp/venv/bin/pip" install -q '.[test,dev]' && \
	"$$tmp/venv/bin/python" .ci/lock.py --root . --out $(or $(LOCK),requirements.lock)

# Optional: the PETSc back end of the 3-D Stokes solve (porescale.stokes.petsc; docs/install.md
# "Optional: PETSc"). Debian's PETSc (apt petsc-dev, with Open MPI), petsc4py of the same
# version built against it and this venv's numpy (in a throwaway venv: petsc4py 3.18's setup.py
# needs setuptools < 70), and mpi4py. Not part of setup or test; `make setup` after a change of
# pyproject.toml or the lock makes a fresh venv, without them (run `make petsc` again).
PETSC_DIR ?= /usr/lib/petscdir/petsc-real
petsc: setup
	@dpkg -s petsc-dev >/dev/null 2>&1 || { \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq petsc-dev; }
	@if $(BIN)/python -c "import petsc4py, mpi4py" 2>/dev/null; then echo "petsc4py and mpi4py are installed"; else \
	  ver=$$(awk '/define PETSC_VERSION_(MAJOR|MINOR|SUBMINOR) /{v=v (v?".":"") $$3} END{print v}' \
	         $(PETSC_DIR)/include/petscversion.h) && \
	  npv=$$($(BIN)/python -c "import numpy; print(numpy.__version__)") && \
	  tmp=$$(mktemp -d) && trap 'rm -rf "$$tmp"' EXIT && \
	  echo "building petsc4py $$ver against PETSc in $(PETSC_DIR) and numpy $$npv (about 2 minutes)" && \
	  $(PYTHON) -m venv "$$tmp/venv" && \
	  "$$tmp/venv/bin/pip" install -q "numpy==$$npv" "setuptools<70" wheel && \
	  PETSC_DIR=$(PETSC_DIR) "$$tmp/venv/bin/pip" wheel -q --no-build-isolation --no-deps -w "$$tmp/wheels" "petsc4py==$$ver" && \
	  $(BIN)/pip install -q --no-deps "$$tmp"/wheels/petsc4py-*.whl "mpi4py>=4,<5"; fi
	$(BIN)/python -c "from porescale.stokes.petsc import available; assert available(); print('PETSc back end ready')"

demo: setup
	$(BIN)/python workflows/demo.py --out outputs/demo

test: setup
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup --perturb 3 --durations=25

bench: setup
	$(BIN)/python benchmarks/dem_throughput.py

# API reference of the public names (their docstrings) into docs/api/ (git-ignored): pdoc is
# installed into the venv when missing (not part of the lock: nothing else needs it). Optional
# extras that are not installed (petsc4py, mpi4py, OpenPNM) are imported lazily, so every module
# imports without them.
docs: setup
	@$(BIN)/python -c "import pdoc" 2>/dev/null || $(BIN)/pip install -q "pdoc>=14,<16"
	rm -rf docs/api
	$(BIN)/pdoc -o docs/api chemcompact_core dem porescale chemcompact
	@echo "API reference: docs/api/index.html"

clean:
	rm -rf $(VENV) outputs .pytest_cache
