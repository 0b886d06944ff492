# The tuning sweep's choice per agent (written by recipes/study.py sweep report --apply;
# train.py applies an agent's entry with settings=tuned). Sweep: docs/results/sweep.
ppo:
  configuration: common_lr7e-4
  settings:
    rollout_len: 128
    epochs: 4
    minibatches: 8
    lr: 0.0007
    gae_lambda: 0.95
    ent_coef: 0.01
elsllm:
  configuration: common_lr7e-4
  settings:
    rollout_len: 128
    epochs: 4
    minibatches: 8
    lr: 0.0007
    gae_lambda: 0.95
    ent_coef: 0.01
helm:
  configuration: common_lr7e-4
  settings:
    rollout_len: 128
    epochs: 4
    minibatches: 8
    lr: 0.0007
    gae_lambda: 0.95
    ent_coef: 0.01
lstm_ppo:
  configuration: common_32envs
  settings:
    rollout_len: 64
    epochs: 4
    minibatches: 8
    lr: 0.00025
    gae_lambda: 0.95
    ent_coef: 0.01
    num_envs: 32
dtqn:
  configuration: eps_fraction0.3
  settings:
    dtqn_updates_per_step: 0.0625
    dtqn_prefill: 5000
    dtqn_eps_fraction: 0.3
# Not swept: ELSLLM's two ablations (Figure 8) take ELSLLM's choice, so that they differ from
# it only in the memory path that each ablates.
elsllm_train_input:
  same_as: elsllm
elsllm_train_llm:
  same_as: elsllm
