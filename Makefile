# nerfreach: `make demo` and `make test` are the whole set-up on a fresh clone.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
OUT ?= outputs

.PHONY: setup demo test test-fast lint format bench docs clean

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
	$(PY) -m pip install -q -e ".[test,dev,docs]"
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/nerfreach demo --out $(OUT)

# Tests run on pytest-xdist workers, one per core; tests/conftest.py gives each worker its
# share of the cores for torch, starts the slow tests first and keeps each module's slow tests
# on one worker (--dist loadgroup). `make test TEST_WORKERS=0` runs them in this process.
TEST_WORKERS ?= auto
# Python and pytest keep compiled and assertion-rewritten modules in __pycache__ (gitignored);
# where the environment turns that off (PYTHONDONTWRITEBYTECODE=1, as many container images
# do), every worker recompiles every test and package module on every run (~3 s each).
TEST_ENV := PYTHONDONTWRITEBYTECODE=

test: $(STAMP)
	$(TEST_ENV) $(PY) -m pytest tests -n $(TEST_WORKERS) --dist loadgroup

# The edit-test loop: everything but the tests marked slow (full missions, trainings).
test-fast: $(STAMP)
	$(TEST_ENV) $(PY) -m pytest tests -n $(TEST_WORKERS) --dist loadgroup -m "not slow"

lint: $(STAMP)
	$(VENV)/bin/ruff check nerfreach tests benchmarks examples
	$(VENV)/bin/ruff format --check nerfreach tests benchmarks examples
	$(VENV)/bin/mypy nerfreach/geometry nerfreach/reach nerfreach/planning
	$(PY) -m pytest -q tests/test_import_direction.py

format: $(STAMP)
	$(VENV)/bin/ruff format nerfreach tests benchmarks examples
	$(VENV)/bin/ruff check --fix nerfreach tests benchmarks examples

# Every benchmark writes outputs/bench/NAME.json and exits 1 on a missed target; all of them
# run, then docs/benchmarks.md is generated from the files, then the exit status says whether
# any missed.
bench: $(STAMP)
	@status=0; for b in benchmarks/bench_*.py; do echo "== $$b"; $(PY) $$b || status=1; done; \
	  $(PY) benchmarks/report.py && exit $$status

# The documentation under docs/ as a site in site/; any warning fails the build.
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --site-dir site

clean:
	rm -rf $(OUT) site .pytest_cache .ruff_cache
