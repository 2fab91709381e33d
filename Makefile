# snakenav: `make demo` and `make test` set everything up on a fresh machine.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
# three.js for `snakenav view`, from the npm registry into a git-ignored folder (never committed);
# the same version as snakenav.viewer.html.THREE_VERSION (tests/viewer/test_viewer_html.py checks it)
THREE_VERSION := 0.183.2
THREE := .viewer-deps/node_modules/three/package.json

.PHONY: demo test bench clean clean-cache viewer-deps

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[rl,test,viz,geo,tune]'
	touch $(STAMP)

# the CUDA extra for the test suite: numba-cuda and the CUDA toolkit wheels (~460 MB), so that
# the CUDA driver's tests run in numba-cuda's simulator and its PTX compile test runs (no GPU needed)
CUDA_STAMP := $(VENV)/.cuda-stamp
$(CUDA_STAMP): $(STAMP)
	$(PY) -m pip install --quiet -e '.[cuda]'
	touch $(CUDA_STAMP)

# the Ray extra for the test suite: the --ray tests start their own Ray cluster on this machine
RAY_STAMP := $(VENV)/.ray-stamp
$(RAY_STAMP): $(STAMP)
	$(PY) -m pip install --quiet -e '.[ray]'
	touch $(RAY_STAMP)

## viewer-deps: three.js for `snakenav view` (npm install into .viewer-deps/)
viewer-deps: $(THREE)

$(THREE): Makefile
	@if command -v npm >/dev/null 2>&1; then \
	  npm install --prefix .viewer-deps --no-save --no-audit --no-fund --loglevel=error three@$(THREE_VERSION) \
	  && touch $(THREE); \
	else echo "npm not found: snakenav view needs three.js (Debian: apt-get install npm; then make viewer-deps)"; fi

## demo: open-loop gaits on both frictions, written with figures under demo/
demo: $(STAMP) $(THREE)
	$(VENV)/bin/snakenav demo --out demo --overwrite

## test: the test suite (CI runs this)
test: $(STAMP) $(CUDA_STAMP) $(RAY_STAMP) $(THREE)
	$(VENV)/bin/snakenav compile --jobs 2
	$(PY) -m pytest -q -n 2 --dist loadgroup --durations=25

## bench: engine throughput against PyElastica 1.0.0 on this machine
bench: $(STAMP)
	$(PY) benchmarks/engine_scaling.py

## clean-cache: drop numba's compiled-kernel cache (after editing a physics kernel)
clean-cache:
	find src -name '*.nbi' -delete; find src -name '*.nbc' -delete

clean: clean-cache
	rm -rf $(VENV) demo .pytest_cache .viewer-deps
