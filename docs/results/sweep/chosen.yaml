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
dtqn:
  configuration: eps_fraction0.3
  settings:
    dtqn_updates_per_step: 0.0625
    dtqn_prefill: 5000
    dtqn_eps_fraction: 0.3
