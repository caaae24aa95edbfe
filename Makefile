# Two entry points for a fresh Debian machine (see README):
#   make demo   -- set up, then run the main job on a small default case
#   make test   -- set up, then run the test suite
# Both are idempotent: system packages and the virtual environment are
# installed only when missing or when pyproject.toml changed.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
NUMBA_STAMP := $(VENV)/.numba-cache-stamp
# Shared libraries that the gmsh and VTK wheels load (off-screen EGL rendering for pyvista).
SYSPKGS := libglu1-mesa libgl1 libxcursor1 libxft2 libxinerama1 libgomp1 libegl1 libegl-mesa0 libgl1-mesa-dri
export VTK_DEFAULT_OPENGL_WINDOW := vtkEGLRenderWindow
export MPLBACKEND := Agg

.PHONY: setup sysdeps demo test bench clean

setup: sysdeps $(STAMP) $(NUMBA_STAMP)

# Numba's on-disk cache (cache=True) is keyed on each kernel's own file only: a change in a
# helper it inlines from another file would leave stale machine code. Clear it whenever any
# source file changed.
$(NUMBA_STAMP): $(shell find dem porescale chemcompact -name '*.py' 2>/dev/null) | $(STAMP)
	find dem porescale chemcompact -name '*.nbi' -delete -o -name '*.nbc' -delete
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

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test,dev]'
	touch $(STAMP)

demo: setup
	$(BIN)/python workflows/demo.py --out outputs/demo

test: setup
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup --perturb 3

bench: setup
	$(BIN)/python benchmarks/dem_throughput.py

clean:
	rm -rf $(VENV) outputs .pytest_cache
