# Configuration of a training run (recipes/train.py). Every key can be overridden on the
# command line as key=value (e.g. agent=ppo env=Unlock seed=1 total_frames=300000).
# Per-task defaults from HELM's published MiniGrid settings are in tasks.yaml and apply
# between this file and the command line; with settings=tuned the tuning sweep's choice
# (tuned.yaml) applies over them. A resumed run (resume=<run dir>) reads its own
# config.json instead of these files.

# --- what to train
settings: per_task       # per_task: HELM's per-task settings (tasks.yaml) | tuned: also the tuning sweep's choice for the agent and task family (tuned.yaml)
agent: elsllm            # elsllm | ppo | lstm_ppo | helm | dtqn | elsllm_train_input | elsllm_train_llm
env: DoorKey-5x5         # any id make_env accepts (RandomMaze, DoorKey-5x5, ..., procgen:maze)
env_options: {}          # passed to make_env, e.g. {obs_mode: symbolic}
seed: 0

# --- budget and collection
total_frames: 500000     # environment frames (steps summed over envs); HELM: MiniGrid 500k
num_envs: 16             # envs in total, split over the workers
num_workers: 1           # 1: one process (Collector); >1: MultiSyncCollector, one LM per worker
collector: local         # local: Collector (1 worker) or MultiSyncCollector | ray: num_workers remote collectors on Ray (docs/scale-out.md)
ray_address: null        # collector=ray: a cluster to join ("auto", "HOST:6379", "ray://HOST:10001"); null: a local instance with this machine's cores
ray_worker_cpus: 1       # collector=ray: CPUs Ray reserves for each worker
ray_worker_gpus: 0       # collector=ray: GPU (a fraction) for each worker; > 0 puts the workers' belief LM and policy on it
ray_worker_memory: null  # collector=ray: memory (bytes) Ray reserves for each worker; null: Ray's default
rollout_len: 128         # steps per env per iteration (frames per batch = num_envs * rollout_len)

# --- PPO (HELM's defaults)
epochs: 3
minibatches: 8
lr: 1.0e-4
lr_anneal: false         # linear decay of the learning rate to 0
weight_decay: 0.0        # AdamW
adam_eps: 1.0e-8         # AdamW's epsilon (torch's default; SB3's PPO: 1e-5)
advantage_norm: auto     # auto: per minibatch, or over the whole batch where minibatches are whole env sequences (LSTM-PPO, the ablations) | batch | minibatch | none
gae_per_epoch: true      # recompute GAE with the current critic before every epoch (true) or once per batch (false, as SB3 and CleanRL do)
minibatch_cut: sequences # LSTM-PPO, the ablations: minibatches of whole env sequences drawn at random (sequences) or contiguous spans of the env-major batch from a random offset (spans, SB3-contrib RecurrentPPO's; LSTM-PPO only)
gamma: 0.99
gae_lambda: 0.99
clip_eps: 0.2
ent_coef: 0.05
ent_coef_final: null     # if set, the entropy coefficient decays linearly to it
vf_coef: 0.5
max_grad_norm: 0.5

# --- networks
encoder: auto            # auto: a CNN chosen by the observation shape (IMPALA for Procgen) | vit | flat: no network, the scaled observation flattened (SB3's FlattenExtractor; features ignored)
features: 256            # encoder output width
heads: helm              # helm: HELM's actor (128, LayerNorm, ReLU) and critic (512, ReLU) | sb3: SB3's pi/vf [64, 64] tanh
lstm_hidden: 256         # lstm_ppo
lstm_skip: true          # lstm_ppo: heads read concat(CNN features, LSTM output), like ELSLLM's concat(features, belief)
lstm_shared: true        # lstm_ppo: one LSTM for actor and critic (true) or one each (false, SB3-contrib RecurrentPPO's default)
train_input_hidden: 512  # elsllm_train_input: hidden width of the token -> embedding MLP

# --- the frozen belief (elsllm, helm)
lm: minilm               # minilm | tiny | tiny-gpt2 | path to a Hugging Face model directory
beta: 1.0                # ELSLLM's Hopfield inverse temperature (dot-product retrieval)
helm_beta: 10.0          # HELM's (cosine retrieval)
window: 128              # LM context bound in tokens
lm_layer: -1             # the LM hidden state used as belief: -1 the last, k in 1..layers (docs/results/probes)
jlp_scale: paper         # paper: variance (d_a+d_o)/d_emb (the ELSLLM paper's) | jl: 1/d_emb
similarity: dot          # dot (the paper) | cosine
kebse_seed: 0            # seed of the projection P
random_lm_seed: 1        # elsllm_random_lm: seed of the LM's re-initialised weights
belief_start_cache: 1024 # episode-start LM passes remembered (0: off); same function, a reset skips the LM on a hit
lm_dtype: float32        # float32 | bfloat16 | int8: the frozen LM's step linears (opt-in reduced precision, docs/benchmarks.md)

# --- DTQN (agent=dtqn; defaults from its paper and code; num_envs and rollout_len set
#     the frames collected between update rounds, gamma is shared)
dtqn_network: reference  # reference: the reference code's DTQN (post-norm, ReLU before each gate, MLP head; modules/dtqn.py) | prenorm: this project's earlier network
dtqn_context: 50         # K, observations in the transformer's context
dtqn_layers: 2
dtqn_heads: 8
dtqn_dim: 128            # d_model (64 in the paper, 128 in its code)
dtqn_obs_embed: 8        # per-feature embedding of integer grids
dtqn_gating: residual    # residual | gru
dtqn_lr: 3.0e-4          # Adam
dtqn_batch: 32           # slices per update
dtqn_buffer: 500000      # replay capacity in steps
dtqn_target_update_frames: 10000  # env frames between hard target-network copies (DTQN's paper: every 10k env steps, whatever dtqn_updates_per_step)
dtqn_eps_start: 1.0
dtqn_eps_end: 0.1
dtqn_eps_fraction: 0.1   # epsilon's schedule lasts this fraction of the frames after dtqn_prefill (run.py: num_steps // 10)
dtqn_eps_schedule: geometric  # geometric: DTQN's code (utils/epsilon_anneal.py: eps -= (eps - end) / duration a step; 0.43 after its duration) | linear
dtqn_eval_every: 5000    # env frames between greedy evaluations (run.py --eval-frequency 5000); 0: none
dtqn_eval_episodes: 10   # greedy (epsilon 0) episodes per evaluation (run.py --eval-episodes 10)
dtqn_prefill: 50000      # random steps before learning starts
dtqn_updates_per_step: 1.0  # gradient updates per environment step
dtqn_grad_clip: 1.0
dtqn_double_q: true      # Double Q-learning targets (online argmax, target value); false: max_a Q_target, which overestimates and did not learn here (docs/results)

# --- run directory, logging, checkpoints
run_dir: null            # default: runs/<agent>_<env>_s<seed>
resume: null             # a run directory to continue
checkpoint_every: 10     # iterations between checkpoints (and one at the end)
final_window: 20480      # the paper's "final" figure: mean over the last 20,480 env steps
loggers: []              # extra loggers: tensorboard, wandb (torchrl.record.loggers)
progress: true           # tqdm progress bar
threads: null            # torch threads per process (null: OMP_NUM_THREADS if set, else cores / workers)
device: cpu              # cpu | cuda | cuda:N | auto: where the frozen LM, the retrieval and the learner run (envs step on the CPU)
