# The two commands of the README. Each sets up .venv on first use (scripts/setup.sh).
PY := .venv/bin/python
ARGS ?=

.PHONY: setup run test bench docs demo clean

setup:
	@bash scripts/setup.sh

# The main job: ELSLLM with the embedded MiniLM on MiniGrid-DoorKey-5x5 (symbolic view),
# 150k frames at common PPO settings (docs/results/main_elsllm_DoorKey-5x5: five seeds, each
# >= 0.9). SEED=n picks the seed; run it again and it resumes from its checkpoint.
SEED ?= 0
MAIN_RUN ?= runs/main_elsllm_DoorKey-5x5_s$(SEED)
MAIN_ARGS ?= agent=elsllm env=DoorKey-5x5 "env_options={obs_mode: symbolic}" lm=minilm total_frames=150000 \
	rollout_len=128 epochs=4 minibatches=8 lr=2.5e-4 gae_lambda=0.95 ent_coef=0.01 seed=$(SEED)
run: setup
	@if [ -f $(MAIN_RUN)/checkpoint.pt ]; then resume="resume=$(MAIN_RUN)"; else resume="run_dir=$(MAIN_RUN)"; fi; \
	$(PY) recipes/train.py $(MAIN_ARGS) $$resume $(ARGS)

# The test suite (CI runs exactly this): ruff, the layers contract (import-linter), then pytest.
test: setup
	.venv/bin/ruff check .
	.venv/bin/lint-imports --no-cache
	$(PY) -m pytest -n 2 -q --timeout 600 $(ARGS)

bench: setup
	$(PY) bench/belief_throughput.py
	$(PY) bench/belief_kernels.py
	$(PY) bench/main_job_throughput.py
	$(PY) bench/ppo_loop_overhead.py
	$(PY) bench/train_throughput.py
	$(PY) bench/dtqn_throughput.py
	$(PY) bench/dtqn_replay.py
	$(PY) bench/transfo_xl_wt103.py
	$(PY) bench/impala_cnn.py
	$(PY) bench/ray_collector.py
	@if $(PY) -c 'import torch, sys; sys.exit(not torch.cuda.is_available())'; then $(PY) bench/belief_device.py; \
	else echo 'bench/belief_device.py: no GPU here, skipped (its table needs one)'; fi

demo: setup
	$(PY) scripts/demo_rollout.py

docs: setup
	$(PY) scripts/render_env_observations.py

clean:
	rm -rf .venv .pytest_cache
