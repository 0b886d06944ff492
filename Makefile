# The two commands of the README. Each sets up .venv on first use (scripts/setup.sh).
PY := .venv/bin/python
ARGS ?=

.PHONY: setup run test bench docs clean

setup:
	@bash scripts/setup.sh

# The main job (until the training recipe lands: a short rollout of every env family).
run: setup
	$(PY) scripts/demo_rollout.py $(ARGS)

# The test suite (CI runs exactly this).
test: setup
	$(PY) -m pytest -n 2 -q --timeout 600 $(ARGS)

docs: setup
	$(PY) scripts/render_env_observations.py

clean:
	rm -rf .venv .pytest_cache
