# The two commands a user needs: `make train` and `make test`. Both create .venv on first use.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: train play test test-fast lint tensorboard reproduce docs docs-serve clean-venv

# Re-install only when setup.py changes (or the venv is missing).
$(STAMP): setup.py
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --disable-pip-version-check -q -e '.[dev]'
	@touch $(STAMP)

train: $(STAMP)
	$(PY) -m experiments.train --config essay-cartpole

# Play the latest run of `make train` (3 episodes, best checkpoint) and record them to play.gif in its folder.
play: $(STAMP)
	@run=$$(ls -td tb_logs/essay-cartpole/*/ 2>/dev/null | head -n 1); \
	if [ -z "$$run" ]; then echo "make play: no run in tb_logs/essay-cartpole yet; run make train first" >&2; exit 2; fi; \
	run=$${run%/}; \
	$(PY) -m experiments.play "$$run" --episodes 3 --record "$$run/play.gif"

# The whole suite on two workers (pytest-xdist): one per core of the machine the times in README were taken on.
# Tests are handed out two at a time, so the slow ones (collected first) are shared between the workers.
TEST_WORKERS ?= 2
PYTEST := $(PY) -m pytest -n $(TEST_WORKERS) --maxschedchunk 2

test: $(STAMP)
	$(PYTEST)

# Everything except the slow tests (learning runs, Ray clusters, whole-tool runs).
test-fast: $(STAMP)
	$(PYTEST) -m "not slow"

# The linter (ruff, settings in ruff.toml): pyflakes' errors and pycodestyle's, lines up to 120 characters.
lint: $(STAMP)
	$(PY) -m ruff check .

# Every preset on seeds 0,1,2: docs/results.md and docs/curves/*.png (tens of minutes on 2 cores).
reproduce: $(STAMP)
	$(PY) -m experiments.reproduce $(REPRODUCE_ARGS)

tensorboard: $(STAMP)
	$(PY) -m tensorboard.main --logdir tb_logs --host 127.0.0.1

# The documentation site from docs/ and mkdocs.yml: a strict build (a broken link or anchor fails it) into site/.
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(PY) -m mkdocs build --strict --site-dir site

docs-serve: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(PY) -m mkdocs serve --strict --dev-addr 127.0.0.1:8000

clean-venv:
	rm -rf $(VENV)
