# EchoTrack: the two commands of a fresh machine.
#   make run   -> sets up .venv and starts the dashboard on a bundled sample session
#   make test  -> sets up .venv and runs ruff, mypy and the whole pytest suite
PY ?= python3.11
VENV := .venv
VPY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: run test venv bench lint clean lock

# Installs exactly the locked versions (hashes checked); re-runs only when a lock file changes.
$(STAMP): requirements.lock requirements-nodeps.lock
	@test -x $(VPY) || $(PY) -m venv $(VENV) || python3 -m venv $(VENV)
	$(VPY) -m pip install -q --require-hashes --no-deps -r requirements.lock
	$(VPY) -m pip install -q --require-hashes --no-deps -r requirements-nodeps.lock
	$(VPY) -m pip install -q --no-deps --no-build-isolation -e .
	@touch $(STAMP)

venv: $(STAMP)

run: $(STAMP)
	$(VPY) -m app

lint: $(STAMP)
	$(VPY) -m ruff check pipeline app tests
	$(VPY) -m mypy

test: $(STAMP)
	$(VPY) -m ruff check pipeline app tests
	$(VPY) -m mypy
	$(VPY) -m pytest; rc=$$?; if [ $$rc -eq 5 ]; then echo "pytest collected no tests: failing"; exit 1; fi; exit $$rc

bench: $(STAMP)
	$(VPY) -m pipeline bench

clean:
	rm -rf $(VENV)

# Regenerate the bundled sample sessions exactly (docs/simulator.md).
.PHONY: samples
samples: $(STAMP)
	$(VPY) -m pipeline.sim.samples

# Re-pin every dependency to the newest versions that pyproject.toml's ranges allow (docs/install.md).
lock: $(STAMP)
	$(VPY) -m piptools compile -q --extra dev --generate-hashes --strip-extras --allow-unsafe \
		--upgrade -o requirements.lock pyproject.toml
	$(VPY) tools/lock_nodeps.py requirements-nodeps.in requirements-nodeps.lock
