# The tuning sweep of issue 14 (recipes/study.py sweep run|report): every agent tries five
# configurations on the same tasks, budgets and seeds, and its best is picked by one rule:
# the largest mean area under the return curve (the frame-weighted mean return over the
# whole run) over the tasks and seeds. Each configuration is a set of train.yaml overrides
# on top of `overrides`; `{}` keeps train.yaml and HELM's per-task settings (tasks.yaml).
tasks:                     # task: frames per run
  DoorKey-5x5: 100000
  Unlock: 200000
seeds: [0, 1]
overrides: ["env_options={obs_mode: symbolic}"]

# The common PPO settings (CleanRL / torch-ac MiniGrid defaults) and HELM's are two
# candidates; the others vary the learning rate, the entropy bonus and the batch shape
# (more envs, shorter rollouts, the same 2,048 frames a batch). lr 7e-4, the grid's largest
# first, was the choice of PPO, HELM and ELSLLM: 1e-3 and 2e-3 extend it past that edge
# (issue 46), for every PPO-family agent.
common: &common {rollout_len: 128, epochs: 4, minibatches: 8, lr: 2.5e-4, gae_lambda: 0.95, ent_coef: 0.01}
grids:
  ppo: &ppo_grid
    helm: {}
    common: *common
    common_lr7e-4: {<<: *common, lr: 7.0e-4}
    common_ent1e-3: {<<: *common, ent_coef: 0.001}
    common_32envs: {<<: *common, num_envs: 32, rollout_len: 64}
    common_lr1e-3: {<<: *common, lr: 1.0e-3}
    common_lr2e-3: {<<: *common, lr: 2.0e-3}
  lstm_ppo: *ppo_grid
  # ELSLLM and HELM trade the entropy variation for a belief setting the probes point to
  # (docs/results/probes: on all four probed tasks the best cell of the beta x layer grid is
  # beta 1 at MiniLM's first layer): the same grid size as the others.
  elsllm:
    helm: {}
    common: *common
    common_lr7e-4: {<<: *common, lr: 7.0e-4}
    common_layer1: {<<: *common, lm_layer: 1}
    common_32envs: {<<: *common, num_envs: 32, rollout_len: 64}
    common_lr1e-3: {<<: *common, lr: 1.0e-3}
    common_lr2e-3: {<<: *common, lr: 2.0e-3}
  helm:
    helm: {}
    common: *common
    common_lr7e-4: {<<: *common, lr: 7.0e-4}
    common_layer1: {<<: *common, lm_layer: 1}
    common_32envs: {<<: *common, num_envs: 32, rollout_len: 64}
    common_lr1e-3: {<<: *common, lr: 1.0e-3}
    common_lr2e-3: {<<: *common, lr: 2.0e-3}
  # DTQN: one update per 16 frames (named paper_ratio1_16 when it was thought the paper's; the
  # reference code makes one a step, which the sweep never tried: an update costs ~0.2 s here)
  # and four variations of the learning rate, the update ratio and the exploration schedule,
  # epsilon linear; the target network is copied every 10k env frames in all.
  dtqn:
    paper_ratio1_16: {dtqn_updates_per_step: 0.0625, dtqn_prefill: 5000, dtqn_eps_schedule: linear,
                      dtqn_network: prenorm}
    lr1e-4: {dtqn_updates_per_step: 0.0625, dtqn_prefill: 5000, dtqn_lr: 1.0e-4, dtqn_eps_schedule: linear,
                      dtqn_network: prenorm}
    ratio1_8: {dtqn_updates_per_step: 0.125, dtqn_prefill: 5000, dtqn_eps_schedule: linear,
                      dtqn_network: prenorm}
    eps_fraction0.3: {dtqn_updates_per_step: 0.0625, dtqn_prefill: 5000, dtqn_eps_fraction: 0.3,
                      dtqn_eps_schedule: linear, dtqn_network: prenorm}
    eps_end0.05: {dtqn_updates_per_step: 0.0625, dtqn_prefill: 5000, dtqn_eps_end: 0.05,
                  dtqn_eps_schedule: linear, dtqn_network: prenorm}
    # the reference code's protocol (train.yaml's DTQN defaults: one update a step, its epsilon,
    # its network, greedy evaluation), its 50k prefill cut to the sweep's 5k, which is all of
    # DoorKey-5x5's 50k sweep frames otherwise (issue 45); not run yet: DTQN's grid is incomplete
    # until it is, and keeps its incumbent in tuned.yaml
    reference_prefill5k: {dtqn_prefill: 5000}
frames_scale: {dtqn: 0.5}   # DTQN's updates cost ~0.4 s each on 2 cores: half the frames, stated in the table
