# Per-task defaults (HELM's published MiniGrid hyperparameters: lr, entropy, rollout
# length), applied over train.yaml and under the command line.
DoorKey-5x5: {lr: 1.0e-4, ent_coef: 0.005, rollout_len: 32}
DoorKey-6x6: {lr: 3.0e-4, ent_coef: 0.01, rollout_len: 128}
Dynamic-Obstacles-Random-6x6: {lr: 3.0e-4, ent_coef: 0.005, rollout_len: 64}
KeyCorridorS3R1: {lr: 3.0e-4, ent_coef: 0.05, rollout_len: 32}
RedBlueDoors-6x6: {lr: 3.0e-4, ent_coef: 0.05, ent_coef_final: 0.0, rollout_len: 128}
Unlock: {lr: 3.0e-4, ent_coef: 0.01, rollout_len: 64}
FourRooms: {lr: 3.0e-4, ent_coef: 0.01, rollout_len: 128}
RandomMaze: {total_frames: 2000000}
maze: {total_frames: 25000000}
miner: {total_frames: 25000000}
caveflyer: {total_frames: 25000000}
dodgeball: {total_frames: 25000000}
