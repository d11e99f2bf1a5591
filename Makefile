# nerfreach: `make demo` and `make test` are the whole set-up on a fresh clone.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
OUT ?= outputs

.PHONY: setup demo test test-fast lint format bench clean

setup: $(STAMP)

# open3d's wheel links libusb-1.0; install it from Debian when it is missing and we may.
$(STAMP): pyproject.toml
	@if ! ldconfig -p 2>/dev/null | grep -q libusb-1.0; then \
	  if command -v apt-get >/dev/null 2>&1 && [ "$$(id -u)" = 0 ]; then \
	    echo "installing libusb-1.0-0 (needed by open3d)"; \
	    apt-get install -y -q libusb-1.0-0 >/dev/null 2>&1 || \
	      (apt-get update -q >/dev/null && apt-get install -y -q libusb-1.0-0 >/dev/null); \
	  else echo "warning: libusb-1.0 not found; open3d needs it (apt-get install libusb-1.0-0)"; fi; \
	fi
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	@# A CPU build of torch first: a bare `torch` requirement would pull a multi-GB CUDA build.
	$(PY) -c "import torch" 2>/dev/null || $(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e ".[test,dev]"
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/nerfreach demo --out $(OUT)

test: $(STAMP)
	$(PY) -m pytest tests

# The edit-test loop: everything but the tests marked slow (full missions, trainings).
test-fast: $(STAMP)
	$(PY) -m pytest tests -m "not slow"

lint: $(STAMP)
	$(VENV)/bin/ruff check nerfreach tests benchmarks examples
	$(VENV)/bin/ruff format --check nerfreach tests benchmarks examples
	$(VENV)/bin/mypy nerfreach/geometry nerfreach/reach nerfreach/planning
	$(PY) -m pytest -q tests/test_import_direction.py

format: $(STAMP)
	$(VENV)/bin/ruff format nerfreach tests benchmarks examples
	$(VENV)/bin/ruff check --fix nerfreach tests benchmarks examples

bench: $(STAMP)
	@for b in benchmarks/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf $(OUT) .pytest_cache .ruff_cache
