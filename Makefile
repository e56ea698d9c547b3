# The two commands a user needs: `make train` and `make test`. Both create .venv on first use.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: train test test-fast tensorboard reproduce clean-venv

# Re-install only when setup.py changes (or the venv is missing).
$(STAMP): setup.py
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --disable-pip-version-check -q -e '.[dev]'
	@touch $(STAMP)

train: $(STAMP)
	$(PY) -m experiments.train --config essay-cartpole

test: $(STAMP)
	$(PY) -m pytest

# Everything except the slow learning tests.
test-fast: $(STAMP)
	$(PY) -m pytest -m "not slow"

# Every preset on seeds 0,1,2: docs/results.md and docs/curves/*.png (tens of minutes on 2 cores).
reproduce: $(STAMP)
	$(PY) -m experiments.reproduce $(REPRODUCE_ARGS)

tensorboard: $(STAMP)
	$(PY) -m tensorboard.main --logdir tb_logs --host 127.0.0.1

clean-venv:
	rm -rf $(VENV)
