# Single entry point. The README names two commands: `make demo` (the main job) and `make test`.
# Every target creates .venv and installs the project on first use, so both work on a fresh machine with Python 3.11.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: install demo test test-full bench results clean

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

test: $(STAMP)
	$(PY) -m pytest

test-full: $(STAMP)
	$(PY) -m pytest -m "full or not full"

bench: $(STAMP)
	$(VENV)/bin/mp3rl bench all

# The laptop-scale sweeps of sweeps/small/ and docs/results.md (hours on 2 cores; resumable, finished ones are kept).
results: $(STAMP)
	$(PY) -m mp3rl.platform.results

clean:
	rm -rf $(VENV) build *.egg-info .results
