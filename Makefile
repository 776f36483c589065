# One entry point for set-up, checks and runs. Every target installs what it needs.
PYTHON ?= python3
VENV   ?= .venv
PY      = $(VENV)/bin/python
STAMP   = $(VENV)/.installed

.PHONY: test test-quick lint chromium run compare bench clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev,viz,mujoco,robots,study]'
	# The editable install leaves src/ without bytecode, and where PYTHONDONTWRITEBYTECODE is
	# set (these machines set it) every process compiles comanip's sources again at import:
	# ~0.3-0.5 s per `comanip` command, pytest worker and Dask worker.
	$(PY) -m compileall -q src
	# Compile the numba kernels into their on-disk cache once, here: otherwise the first
	# `make run` pays for it, and under `make test` every pytest worker compiles the same
	# kernels at the same time.
	$(VENV)/bin/comanip warmup
	touch $(STAMP)

lint: $(STAMP)
	$(VENV)/bin/ruff check src tests bench
	$(VENV)/bin/ruff format --check src tests bench
	$(VENV)/bin/mypy

# The replay tests open replay.html in a real headless Chromium from Debian's packages (a
# browser downloaded by a driver package cannot be fetched here). CI starts on a bare machine as
# root: install it there when it is missing.
chromium:
	@command -v chromium >/dev/null 2>&1 || { apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y chromium; }

# One pytest worker per core (pytest-xdist), work-stealing: the closed loops on the Pinocchio and
# MuJoCo backends dominate the suite and balance across the cores. The 15 slowest tests are
# listed at the end: where the suite's time goes.
test: lint chromium
	$(VENV)/bin/pytest -q -n auto --dist worksteal --durations=15

test-quick: lint chromium
	$(VENV)/bin/pytest -q -n auto --dist worksteal -m "not slow"

# The reference scenario (DESIGN §6) with the paper's controller: figures, data and metrics,
# and replay.html (the run in 3-D in a browser) beside them.
run: $(STAMP)
	$(VENV)/bin/comanip run brahmi2013 --out results/brahmi2013
	$(VENV)/bin/comanip replay results/brahmi2013

# Every controller on the reference scenario: one metric table and an overlay error figure.
compare: $(STAMP)
	$(VENV)/bin/comanip compare brahmi2013 --out results/brahmi2013-compare

bench: $(STAMP) chromium
	for f in bench/bench_*.py; do echo "== $$f"; $(PY) $$f || exit 1; done

clean:
	rm -rf $(VENV) build src/*.egg-info .pytest_cache .mypy_cache .ruff_cache
