# Single entry point. The README names two commands: `make demo` (the main job) and `make test`.
# Every target creates .venv and installs the project on first use, so both work on a fresh machine with Python 3.11.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: install demo test test-full lint bench results clean

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip

# torch is installed first and alone so the pinned CPU build is what satisfies every later requirement.
$(STAMP): $(PY) pyproject.toml setup.py
	$(PY) -m pip install "torch==2.13.0"
	$(PY) -m pip install -e ".[test]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/mp3rl demo

# Two pytest-xdist workers, a test file each at a time (files share module-scoped fixtures; each worker has its own
# Ray instance): 2 cores' worth. `pytest tests/...` by hand runs serially.
PYTEST_PARALLEL := -n 2 --dist loadfile
test: $(STAMP)
	$(PY) -m pytest $(PYTEST_PARALLEL)

# The full tests' own needs: the peer (Stable-Baselines3) and server (psycopg2) extras, and a Chromium for the
# dashboard check (Debian's package, installed with apt-get where there is one and no Chromium yet).
test-full: $(STAMP)
	$(PY) -m pip install -q -e ".[test,peer,server]"
	@if ! command -v chromium >/dev/null 2>&1 && ! command -v chromium-browser >/dev/null 2>&1 \
		&& command -v apt-get >/dev/null 2>&1; then \
		sudo=""; [ "$$(id -u)" = 0 ] || sudo="sudo"; \
		$$sudo apt-get update -qq && $$sudo apt-get install -y -qq chromium; \
	fi
	$(PY) -m pytest $(PYTEST_PARALLEL) -m "full or not full"

# ruff (lint + format check) on every Python file; mypy on the typed core. mypy cannot see setup.py's package-dir
# mapping, so it runs on build/typecheck/mp3rl/<folder> links to the top-level folders.
MYPY_PACKAGES := mp3rl.envs.primitives mp3rl.algorithms.projections mp3rl.analysis mp3rl.platform.sweep_spec
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	mkdir -p build/typecheck/mp3rl
	for d in envs algorithms platform analysis; do ln -sfn ../../../$$d build/typecheck/mp3rl/$$d; done
	cd build/typecheck && ../../$(VENV)/bin/mypy --config-file ../../pyproject.toml $(addprefix -p ,$(MYPY_PACKAGES))

bench: $(STAMP)
	$(VENV)/bin/mp3rl bench all

# The laptop-scale sweeps of sweeps/small/ and docs/results.md (hours on 2 cores; resumable, finished ones are kept).
results: $(STAMP)
	$(PY) -m mp3rl.platform.results

clean:
	rm -rf $(VENV) build *.egg-info .results
