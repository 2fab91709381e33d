# snakenav: `make demo` and `make test` set everything up on a fresh machine.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

.PHONY: demo test bench clean clean-cache

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[rl,test]'
	touch $(STAMP)

## demo: open-loop gaits on both frictions, written with figures under demo/
demo: $(STAMP)
	$(VENV)/bin/snakenav demo --out demo --overwrite

## test: the test suite (CI runs this)
test: $(STAMP)
	$(PY) -m pytest -q

## bench: engine throughput against PyElastica 1.0.0 on this machine
bench: $(STAMP)
	$(PY) benchmarks/engine_scaling.py

## clean-cache: drop numba's compiled-kernel cache (after editing a physics kernel)
clean-cache:
	find src -name '*.nbi' -delete; find src -name '*.nbc' -delete

clean: clean-cache
	rm -rf $(VENV) demo .pytest_cache
