# Per-task values, applied over train.yaml and under the command line.
#
# budgets: each task's frames (the paper's), whatever the settings.
budgets:
  RandomMaze: {total_frames: 2000000}
  maze: {total_frames: 25000000}
  miner: {total_frames: 25000000}
  caveflyer: {total_frames: 25000000}
  dodgeball: {total_frames: 25000000}
# per_task: HELM's published MiniGrid hyperparameters (lr, entropy, rollout length). They are
# the defaults with settings=per_task. With settings=tuned the tuning sweep's choice replaces
# them all: a tuned agent takes no per-task value the sweep did not try (RedBlueDoors'
# entropy decay to 0 among them), so every tuned agent's settings come from the sweep alone.
per_task:
  DoorKey-5x5: {lr: 1.0e-4, ent_coef: 0.005, rollout_len: 32}
  DoorKey-6x6: {lr: 3.0e-4, ent_coef: 0.01, rollout_len: 128}
  Dynamic-Obstacles-Random-6x6: {lr: 3.0e-4, ent_coef: 0.005, rollout_len: 64}
  KeyCorridorS3R1: {lr: 3.0e-4, ent_coef: 0.05, rollout_len: 32}
  RedBlueDoors-6x6: {lr: 3.0e-4, ent_coef: 0.05, ent_coef_final: 0.0, rollout_len: 128}
  Unlock: {lr: 3.0e-4, ent_coef: 0.01, rollout_len: 64}
  FourRooms: {lr: 3.0e-4, ent_coef: 0.01, rollout_len: 128}
