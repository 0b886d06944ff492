"""Our LSTM-PPO beside SB3-contrib's RecurrentPPO: the same env, observation scaling,
settings, frames and seeds; one curve PNG and a table of final returns (issue 48).

    .venv/bin/pip install -e ".[peer]"          # the peer: stable-baselines3 and sb3-contrib 2.9.2
    .venv/bin/python bench/recurrent_ppo_side_by_side.py run --seeds 0 1 2 3 4 --jobs 2
    .venv/bin/python bench/recurrent_ppo_side_by_side.py run --which sb3_all sb3_lstms --seeds 0 1 2 3 4
    .venv/bin/python bench/recurrent_ppo_side_by_side.py report
    # the same runs carried on to 750k frames (each resumes from its last checkpoint), reported apart
    .venv/bin/python bench/recurrent_ppo_side_by_side.py run --frames 750000 --seeds 0 1 2 3 4 --jobs 2
    .venv/bin/python bench/recurrent_ppo_side_by_side.py report --frames 750000

The setting: MiniGrid-Unlock, the 7x7 symbolic view scaled to [0, 1] by its true ranges
(object / 10, colour / 5, state / 2: both sides see the same numbers), 32 envs x 64 steps,
lr 2.5e-4, 4 epochs x 8 minibatches (minibatches of 256 steps), gamma 0.99, GAE 0.95, clip
0.2, entropy 0.01, value 0.5, gradient norm 0.5, 600k frames: LSTM-PPO's tuned settings,
the ones its Figure 6 cells ran at. SB3's RecurrentPPO("MlpLstmPolicy") keeps its own
defaults otherwise (an LSTM of 256 for the actor and one for the critic, pi/vf [64, 64]).

Each run writes a run directory under --root (``sb3_recurrent_ppo_Unlock_s<seed>`` in our
metrics.csv / summary.json layout: one row per 2,048-frame rollout, the final-window figure
of the last 20,480 frames; ours: a run of recipes/train.py). Both sides checkpoint and resume:
``run`` again on the same --root goes on from where each run stopped (SB3's side every 25 rollouts;
see :func:`run_sb3`). ``report`` copies them under
docs/results/lstm_ppo_vs_sb3/, draws curves.png and writes README.md with the final returns,
mean over seeds, and the difference by the project's verdict rule. ``--frames`` (default
600,000) carries runs on past the budget they ran at (both sides resume, and their settings
have no schedule that depends on the budget: constant lr and entropy) and reports them under
docs/results/lstm_ppo_vs_sb3/<frames/1000>k/, for a curve that was still rising at 600k.

``--which`` also takes :data:`VARIANTS`: ours with SB3's choice in one respect (an LSTM each
for actor and critic, the flattened observation as the LSTM's input, SB3's heads, advantages
normalised per minibatch, GAE once per batch, Adam's epsilon 1e-5, minibatches cut as
contiguous spans of the rollout) or in all of them (``sb3_all``, SB3's network:
``tests/agents/test_lstm_ppo_sb3.py``, and its minibatches); ``report`` compares each
with ours at its defaults, by the same rule.
"""
from __future__ import annotations

import argparse
import concurrent.futures
import json
import pathlib
import shutil
import statistics
import sys
import time

from _jobs import run_logged

ROOT = pathlib.Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "results" / "lstm_ppo_vs_sb3"
FRAMES = 600_000
SB3_CHECKPOINT_EVERY = 25  # rollouts (51,200 frames) between the SB3 side's checkpoints
ENVS, STEPS, EPOCHS, MINIBATCHES = 32, 64, 4, 8
SETTINGS = dict(learning_rate=2.5e-4, gamma=0.99, gae_lambda=0.95, clip_range=0.2, ent_coef=0.01, vf_coef=0.5,
                max_grad_norm=0.5)
OURS = ["agent=lstm_ppo", "env=Unlock", "env_options={obs_mode: symbolic}", f"num_envs={ENVS}",
        f"rollout_len={STEPS}", f"epochs={EPOCHS}", f"minibatches={MINIBATCHES}", "lr=2.5e-4", "gamma=0.99",
        "gae_lambda=0.95", "clip_eps=0.2", "ent_coef=0.01", "vf_coef=0.5", "max_grad_norm=0.5",
        "progress=false"]

#: ours with one of SB3-contrib RecurrentPPO's choices at a time, then with all of them
#: (issue 48's walk through what differs; docs/training.md describes each option).
#: tests/agents/test_lstm_ppo_sb3.py checks that "sb3_all"'s network is SB3's.
VARIANTS = {
    "sb3_lstms": ["lstm_shared=false"],
    "sb3_input": ["encoder=flat", "lstm_skip=false"],
    "sb3_heads": ["heads=sb3"],
    "sb3_adv_norm": ["advantage_norm=minibatch"],
    "sb3_gae_once": ["gae_per_epoch=false"],
    "sb3_adam_eps": ["adam_eps=1e-5"],
    "sb3_minibatches": ["minibatch_cut=spans"],
}
VARIANTS["sb3_all"] = [o for v in VARIANTS.values() for o in v]
SB3, OURS_LABEL = "sb3_recurrent_ppo", "lstm_ppo"


def run_label(kind: str) -> str:
    """A run directory's prefix: ``sb3_recurrent_ppo``, ``lstm_ppo`` or ``lstm_ppo+<variant>``."""
    return {"sb3": SB3, "ours": OURS_LABEL}.get(kind, f"{OURS_LABEL}+{kind}")


def make_sb3_env(seed: int):
    """Unlock's symbolic view scaled by its true ranges, as a gymnasium env (SB3's side)."""
    import gymnasium as gym
    import minigrid  # noqa: F401  (registers the MiniGrid envs)
    import numpy as np
    from minigrid.wrappers import ImgObsWrapper

    from elsllm_rl.envs.minigrid import minigrid_observation_range

    _, high = minigrid_observation_range("symbolic")

    class Scaled(gym.ObservationWrapper):
        def __init__(self, env):
            super().__init__(env)
            self.observation_space = gym.spaces.Box(0.0, 1.0, env.observation_space.shape, np.float32)

        def observation(self, obs):
            return (obs / high).astype(np.float32)

    env = Scaled(ImgObsWrapper(gym.make("MiniGrid-Unlock-v0")))
    env.reset(seed=seed)
    return env


def run_sb3(seed: int, run_dir: pathlib.Path, threads: int, frames: int = FRAMES) -> None:
    """SB3-contrib's RecurrentPPO on Unlock; metrics.csv and summary.json in our layout.

    Every ``SB3_CHECKPOINT_EVERY`` rollouts, before collecting the next one, it saves the model
    (weights, optimiser, timestep count) with SB3's own ``save`` and our episode log beside it;
    started again on the same run directory, it resumes from there. A resumed run starts its envs
    from fresh episodes and its LSTM states from zero at the resume frame (SB3 does not save them),
    so it is not bit-identical to an uninterrupted one: one extra episode boundary per env. It also
    saves at the end, so that a run carried on to a larger ``frames`` goes on from its last frame.
    """
    import torch
    from sb3_contrib import RecurrentPPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    from elsllm_rl.run import EpisodeLog
    from elsllm_rl.run.checkpoint import write_json
    from elsllm_rl.run.metrics import MetricsWriter

    torch.set_num_threads(threads)
    run_dir.mkdir(parents=True, exist_ok=True)
    model_path, log_path = run_dir / "sb3_checkpoint.zip", run_dir / "sb3_checkpoint_log.json"
    log = EpisodeLog()
    resume = model_path.is_file() and log_path.is_file()
    env_seed = seed * 1000
    if resume:
        saved = json.loads(log_path.read_text())
        log.load_state_dict(saved["episodes"])
        env_seed += 100 * saved["iteration"]  # fresh episodes, not a replay of the first ones
    venv = DummyVecEnv([lambda i=i: Monitor(make_sb3_env(env_seed + i)) for i in range(ENVS)])
    if resume:
        model = RecurrentPPO.load(model_path, env=venv, device="cpu")
        iteration = saved["iteration"]
        print(f"resuming from {model_path} at {model.num_timesteps} frames", flush=True)
    else:
        model = RecurrentPPO("MlpLstmPolicy", venv, n_steps=STEPS, batch_size=ENVS * STEPS // MINIBATCHES,
                             n_epochs=EPOCHS, seed=seed, verbose=0, device="cpu", **SETTINGS)
        iteration = 0
    writer = MetricsWriter(run_dir / "metrics.csv", iteration if resume else None)

    class Record(BaseCallback):
        def __init__(self):
            super().__init__()
            self.returns, self.lengths, self.t0, self.iteration = [], [], time.perf_counter(), iteration

        def save(self) -> None:
            tmp = run_dir / "sb3_checkpoint.tmp.zip"
            self.model.save(tmp)
            write_json(log_path.with_suffix(".tmp"), {"iteration": self.iteration, "episodes": log.state_dict()})
            tmp.replace(model_path)
            log_path.with_suffix(".tmp").replace(log_path)

        def _on_rollout_start(self) -> None:
            # the weights have just been updated on the last rollout: a consistent point to save
            if self.iteration and self.iteration % SB3_CHECKPOINT_EVERY == 0:
                self.save()

        def _on_training_end(self) -> None:
            self.save()

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                if "episode" in info:
                    self.returns.append(float(info["episode"]["r"]))
                    self.lengths.append(float(info["episode"]["l"]))
            return True

        def _on_rollout_end(self) -> None:
            self.iteration += 1
            frames = self.num_timesteps
            n = len(self.returns)
            log.add(frames, {"episode_return": torch.tensor(self.returns),
                             "episode_length": torch.tensor(self.lengths),
                             "episode_success": torch.tensor([float(r > 0) for r in self.returns])})
            now = time.perf_counter()
            writer.write({"iteration": self.iteration, "frames": frames, "fps": ENVS * STEPS / (now - self.t0),
                          "episode_return": sum(self.returns) / n if n else "",
                          "episode_length": sum(self.lengths) / n if n else "",
                          "success_rate": sum(r > 0 for r in self.returns) / n if n else "", "episodes": n,
                          "time_collect": now - self.t0, "time_update": 0.0})
            self.returns, self.lengths, self.t0 = [], [], now

    model.learn(total_timesteps=frames - model.num_timesteps, callback=Record(), reset_num_timesteps=not resume)
    writer.close()
    config = {"agent": "sb3_recurrent_ppo", "env": "Unlock", "seed": seed, "peer": "sb3-contrib 2.9.2",
              "policy": "MlpLstmPolicy", "n_envs": ENVS, "n_steps": STEPS, "n_epochs": EPOCHS,
              "batch_size": ENVS * STEPS // MINIBATCHES, **SETTINGS}
    write_json(run_dir / "config.json", config)
    write_json(run_dir / "summary.json", {"agent": "sb3_recurrent_ppo", "env": "Unlock", "seed": seed,
                                          "frames": int(model.num_timesteps), "final_window": 20480,
                                          **log.final(int(model.num_timesteps), 20480), "run_dir": str(run_dir)})


def _job(kind: str, seed: int, root: pathlib.Path, threads: int, frames: int = FRAMES) -> int:
    run_dir = root / f"{run_label(kind)}_Unlock_s{seed}"
    summary = run_dir / "summary.json"
    if summary.is_file() and json.loads(summary.read_text())["frames"] >= frames:
        print(f"done already: {run_dir}", flush=True)
        return 0
    if kind == "sb3":
        cmd = [sys.executable, __file__, "one-sb3", str(seed), str(run_dir), str(threads), str(frames)]
    else:
        where = f"resume={run_dir}" if (run_dir / "checkpoint.pt").is_file() else f"run_dir={run_dir}"
        cmd = [sys.executable, "-m", "elsllm_rl.training", *OURS, f"total_frames={frames}", *VARIANTS.get(kind, []),
               f"seed={seed}", f"threads={threads}", where]
    return run_logged(cmd, run_dir, ROOT)


def _at(summary: pathlib.Path, frames: int) -> bool:
    """Whether a run ended at this budget: its last rollout reached ``frames``, and its metrics end
    there too (not a run carried further, nor one being carried further now, whose summary is
    the last budget's)."""
    from elsllm_rl.run import read_metrics

    done = json.loads(summary.read_text())["frames"]
    return frames <= done < frames + ENVS * STEPS and int(read_metrics(summary.parent)["frames"][-1]) == done


def _seeds(by_seed: dict[int, float], fmt: str = ".3f") -> str:
    """``s0 0.960, s1 0.959``: one value a seed, in seed order."""
    return ", ".join(f"s{s} {v:{fmt}}" for s, v in sorted(by_seed.items()))


def _table(intro: str, header: list[str], rows: list[list[str]]) -> list[str]:
    """A paragraph and the markdown table under it, as README lines."""
    return ["", intro, "", "| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |",
            *("| " + " | ".join(row) + " |" for row in rows)]


def report(root: pathlib.Path, out: pathlib.Path, frames: int = FRAMES) -> None:
    from elsllm_rl.analysis import bootstrap_ci, frames_to_return, late_rise, return_auc
    from elsllm_rl.experiments.claims import climb_bound, compare, plateaued
    from elsllm_rl.run import plot_runs, read_metrics

    out.mkdir(parents=True, exist_ok=True)
    for run_dir in sorted(root.glob("*_Unlock_s*")):
        if run_dir.is_dir() and (run_dir / "summary.json").is_file() and _at(run_dir / "summary.json", frames):
            dest = out / run_dir.name
            dest.mkdir(exist_ok=True)
            for name in ("metrics.csv", "summary.json", "config.json"):
                if (run_dir / name).is_file():
                    shutil.copy(run_dir / name, dest / name)
    finals: dict[str, dict[int, float]] = {}
    aucs: dict[str, dict[int, float]] = {}
    reach: dict[str, dict[int, float | None]] = {}
    rises: dict[str, dict[int, float]] = {}
    for path in sorted(out.glob("*/summary.json")):
        s = json.loads(path.read_text())
        if _at(path, frames):
            label = path.parent.name.rsplit("_Unlock_s", 1)[0]
            metrics = read_metrics(path.parent)
            finals.setdefault(label, {})[int(s["seed"])] = s["final_return"]
            aucs.setdefault(label, {})[int(s["seed"])] = return_auc(metrics, frames)
            reach.setdefault(label, {})[int(s["seed"])] = frames_to_return(metrics, 0.9)
            rises.setdefault(label, {})[int(s["seed"])] = late_rise(metrics)
    order = [SB3, OURS_LABEL, *(run_label(v) for v in VARIANTS)]
    labels = [k for k in order if k in finals]
    dirs = [p.parent for p in sorted(out.glob("*/summary.json"))
            if p.parent.name.rsplit("_Unlock_s", 1)[0] in (SB3, OURS_LABEL)]
    plot_runs(dirs, out / "curves.png", title=f"Unlock, symbolic view, {frames // 1000}k frames: LSTM-PPO and "
                                              "SB3-contrib RecurrentPPO at the same settings")
    lines = [
        "# LSTM-PPO beside SB3-contrib's RecurrentPPO (issue 48)",
        "",
        f"Unlock, symbolic view scaled by its true ranges, {ENVS} envs x {STEPS} steps, lr 2.5e-4, "
        f"{EPOCHS} epochs x {MINIBATCHES} minibatches, GAE 0.95, entropy 0.01, {frames:,} frames per run. "
        "Final return: mean over the episodes that ended in a run's last 20,480 frames. "
        "`lstm_ppo+<variant>`: ours with SB3's choice in that respect ("
        + "; ".join(f"{k}: `{' '.join(v)}`" for k, v in VARIANTS.items() if k != "sb3_all")
        + "; sb3_all: all of them, SB3's network: `tests/agents/test_lstm_ppo_sb3.py`).",
        "",
        "| implementation | seeds | final return per seed | mean [95% bootstrap CI] |",
        "| --- | --- | --- | --- |",
    ]
    for label in labels:
        mean, low, high = bootstrap_ci(list(finals[label].values()))
        ci = f"{mean:.3f} [{low:.3f}, {high:.3f}]"
        lines.append(f"| {label} | {len(finals[label])} | {_seeds(finals[label])} | {ci} |")
    lines += _table(
        "How early each learns: the area under the return curve (`analysis.return_auc`, the frame-weighted mean "
        "return over the run: 1 would be solved from the first frame) and the first frame count at which the "
        "trailing 20,480-frame mean return reaches 0.9 (`analysis.frames_to_return`; never: not within the run).",
        ["implementation", "AUC per seed", "mean AUC", "frames to a return of 0.9, per seed"],
        [[label, _seeds(aucs[label]), f"{statistics.mean(aucs[label].values()):.3f}",
          ", ".join(f"s{s} {'never' if v is None else f'{v / 1000:.0f}k'}" for s, v in sorted(reach[label].items()))]
         for label in labels])
    lines += _table(
        "Still rising at the end? Each seed's mean return over the last 20% of its frames minus over the 20% "
        "before (`analysis.late_rise`); a cell has plateaued when their mean is at most the 0.01 margin or within "
        f"twice its standard error of zero and no seed's is above {climb_bound():g} (`claims.plateaued`), and only "
        "then is a final-return verdict drawn.",
        ["implementation", "late rise per seed", "mean", "plateaued"],
        [[label, _seeds(rises[label], "+.3f"), f"{statistics.mean(rises[label].values()):+.3f}",
          "yes" if plateaued(list(rises[label].values())) else "no"] for label in labels])
    pairs = [(OURS_LABEL, SB3)] + [(label, OURS_LABEL) for label in labels if label not in (SB3, OURS_LABEL)]
    pairs = [(a, b) for a, b in pairs if a in finals and b in finals]
    if pairs:
        lines += [
            "",
            "By the project's rule (`experiments.claims.compare`: an exact permutation test of the difference of "
            "means, alpha 0.05, margin 0.01, at least 5 seeds a side), each row the first against the second; "
            "detectable: the difference the test finds 80% of the time at this spread:",
            "",
            "| comparison | final return: verdict (difference, p, detectable) "
            "| AUC: verdict (difference, p, detectable) |",
            "| --- | --- | --- |",
        ]
    for a, b in pairs:
        rising = not (plateaued(list(rises[a].values())) and plateaued(list(rises[b].values())))
        cells = []
        for table, kwargs in ((finals, {"rising": rising}), (aucs, {})):
            c = compare(list(table[a].values()), list(table[b].values()), frames=frames, **kwargs)
            power = f", {c.detectable:.3f}" if c.detectable == c.detectable else ""
            cells.append(f"**{c.verdict}** ({c.difference:+.3f}, p {c.p:.3f}{power})")
        lines.append(f"| {a} vs {b} | {cells[0]} | {cells[1]} |")
    lines += [
        "",
        "![curves](curves.png)",
        "",
        "Commands:",
        "",
        "```",
        ".venv/bin/python bench/recurrent_ppo_side_by_side.py run --seeds 0 1 2 3 4 --jobs 2",
        "# ours with SB3's choices, one respect at a time and all together",
        f".venv/bin/python bench/recurrent_ppo_side_by_side.py run --which {' '.join(VARIANTS)} "
        "--seeds 0 1 2 3 4 --jobs 2",
        *([f"# the same runs carried on to {frames:,} frames",
           f".venv/bin/python bench/recurrent_ppo_side_by_side.py run --frames {frames} --seeds 0 1 2 3 4 --jobs 2"]
          if frames != FRAMES else []),
        ".venv/bin/python bench/recurrent_ppo_side_by_side.py report"
        + (f" --frames {frames}" if frames != FRAMES else ""),
        "```",
    ]
    (out / "README.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def main(argv: list[str]) -> int:
    if argv[:1] == ["one-sb3"]:
        run_sb3(int(argv[1]), pathlib.Path(argv[2]), int(argv[3]), int(argv[4]))
        return 0
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("command", choices=["run", "report"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--which", nargs="+", default=["sb3", "ours"], choices=["sb3", "ours", *VARIANTS],
                        help="SB3's side, ours, or ours with SB3's choice in one respect (VARIANTS) or all")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--threads", type=int, default=None,
                        help="torch threads a run (default: 1 when --jobs > 1, else 2)")
    parser.add_argument("--root", type=pathlib.Path, default=ROOT / "runs" / "lstm_ppo_vs_sb3")
    parser.add_argument("--frames", type=int, default=FRAMES,
                        help="frames a run (default 600,000); more carries finished runs on from their checkpoints")
    parser.add_argument("--out", type=pathlib.Path, default=None,
                        help="where report writes (default docs/results/lstm_ppo_vs_sb3/, <frames/1000>k/ under it "
                             "for another --frames)")
    args = parser.parse_args(argv)
    if args.frames < ENVS * STEPS:
        parser.error(f"--frames must be at least one rollout ({ENVS * STEPS} frames), got {args.frames}")
    if args.command == "report":
        report(args.root, args.out or (OUT if args.frames == FRAMES else OUT / f"{args.frames // 1000}k"), args.frames)
        return 0
    threads = args.threads or (1 if args.jobs > 1 else 2)
    jobs = [(kind, seed) for seed in args.seeds for kind in args.which]
    with concurrent.futures.ThreadPoolExecutor(args.jobs) as pool:
        codes = list(pool.map(lambda j: _job(j[0], j[1], args.root, threads, args.frames), jobs))
    return max(codes, default=0)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
