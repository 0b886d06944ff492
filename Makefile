# The two commands of the README. Each sets up .venv on first use (scripts/setup.sh).
PY := .venv/bin/python
ARGS ?=

.PHONY: setup run test bench docs demo clean

setup:
	@bash scripts/setup.sh

# The main job: ELSLLM with the embedded MiniLM on MiniGrid-DoorKey-5x5 (symbolic view),
# 250k frames, about 15 minutes on 2 cores. Run again, it resumes from its checkpoint.
MAIN_RUN ?= runs/main_elsllm_DoorKey-5x5
MAIN_ARGS ?= agent=elsllm env=DoorKey-5x5 "env_options={obs_mode: symbolic}" lm=minilm total_frames=250000 seed=0
run: setup
	@if [ -f $(MAIN_RUN)/checkpoint.pt ]; then resume="resume=$(MAIN_RUN)"; else resume="run_dir=$(MAIN_RUN)"; fi; \
	$(PY) recipes/train.py $(MAIN_ARGS) $$resume $(ARGS)

# The test suite (CI runs exactly this).
test: setup
	$(PY) -m pytest -n 2 -q --timeout 600 $(ARGS)

bench: setup
	$(PY) bench/belief_throughput.py
	$(PY) bench/train_throughput.py
	$(PY) bench/dtqn_throughput.py

demo: setup
	$(PY) scripts/demo_rollout.py

docs: setup
	$(PY) scripts/render_env_observations.py

clean:
	rm -rf .venv .pytest_cache
