"""Our DTQN beside the reference code itself (kevslinger/DTQN@9f8d72b) on one MiniGrid task:
the same env and observation, the same protocol, the same steps (issue 45, item 4).

    git clone https://github.com/kevslinger/DTQN /tmp/DTQN && git -C /tmp/DTQN checkout 9f8d72b
    .venv/bin/pip install -e ".[peer]"      # joblib: the reference's agents import it
    .venv/bin/python bench/dtqn_reference_side_by_side.py run --seeds 0 --steps 100000 --jobs 2
    .venv/bin/python bench/dtqn_reference_side_by_side.py report

The reference side is the reference's own ``run.py`` (``get_args`` and ``run_experiment``,
unchanged) with a thin adapter under it, nothing of ours in its learning:

- ``gym``: the reference imports gym 0.18; a shim module maps what it uses (``gym.make``,
  ``gym.Env``, ``gym.Wrapper``, ``gym.spaces``, ``gym.error``, ``gym.wrappers.time_limit``) onto gymnasium,
  and ``gym.make`` of a MiniGrid id builds ``elsllm_rl.envs.make_minigrid(id, "symbolic")``
  behind the old API: ``reset()`` returns the observation, ``step`` returns
  ``(obs, reward, done, info)`` with ``info["TimeLimit.truncated"]`` at the step limit,
  ``seed(seed)`` seeds the next reset. The observation is our DTQN's: the 7x7x3 symbolic
  view, flattened to 147 integers (``MultiDiscrete``), which the reference embeds per feature
  (``--obs-embed 8``) as ours does.
- ``wandb``: a stub module (``--disable-wandb``: the reference logs its CSV).
- ``torch.load``: its checkpoints hold Python objects, which torch >= 2.6 refuses by
  default: ``TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD=1``.
- ``--prefill N`` replaces the 50,000 random steps ``run_experiment`` hard-codes (for a
  smoke run only; the default is the reference's 50,000).

Everything else is the reference's defaults: context 50, 2 layers, 8 heads, d_model 128,
batch 32, buffer 500k, lr 3e-4, target update every 10k steps, one gradient step per env
step, epsilon ``LinearAnneal(1.0, 0.1, num_steps // 10)``, 10 greedy evaluation episodes every
5,000 steps. Ours runs ``recipes/train.py agent=dtqn`` at its defaults (the reference
protocol, ``docs/training.md``) with one env stepping one frame at a time, the same prefill
inside ``total_frames`` and ``num_steps`` after it, so that both take one update per frame
after the same prefill and anneal epsilon over the same steps.

Both write a run directory under ``--root`` in our layout (``metrics.csv`` with
``frames``, ``eval_return``, ``eval_episode_length``, ``eval_success_rate`` at each greedy
evaluation; frames count the prefill on both sides). ``report`` copies them under
``docs/results/dtqn_vs_reference/``, plots the greedy evaluation curves and writes its
README with the last evaluations. A run resumes: ours from its checkpoint, the reference
from its own (``--hours`` ends it with a checkpoint before that many hours, its
``--time-limit``).
"""
from __future__ import annotations

import argparse
import concurrent.futures
import csv
import json
import os
import pathlib
import subprocess
import sys
import types

from _jobs import run_logged

ROOT = pathlib.Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "results" / "dtqn_vs_reference"
COMMIT = "9f8d72b"
ENV = "DoorKey-5x5"
PREFILL = 50_000  # run.py run_experiment: prepopulate(agent, 50_000, envs)


def _gym_shim(make_env):
    """A ``gym`` module on gymnasium, with ``make`` building our env behind the old API."""
    import gymnasium

    gym = types.ModuleType("gym")
    gym.__getattr__ = lambda name: getattr(gymnasium, name)  # gym.Env, gym.Wrapper, gym.spaces, ...
    gym.make = make_env
    wrappers = types.ModuleType("gym.wrappers")
    time_limit = types.ModuleType("gym.wrappers.time_limit")
    time_limit.TimeLimit = gymnasium.wrappers.TimeLimit
    wrappers.time_limit = time_limit
    gym.wrappers = wrappers
    return {"gym": gym, "gym.spaces": gymnasium.spaces, "gym.error": gymnasium.error, "gym.wrappers": wrappers,
            "gym.wrappers.time_limit": time_limit}


class OldApiMiniGrid:
    """A MiniGrid task's symbolic view behind gym 0.18's API, as the reference steps it.

    Args:
        gym_id: the gymnasium id.
    """

    def __init__(self, gym_id: str):
        import gymnasium
        import numpy as np

        from elsllm_rl.envs.minigrid import make_minigrid, minigrid_observation_range

        self.env = make_minigrid(gym_id, "symbolic")
        _, high = minigrid_observation_range("symbolic")
        self.observation_space = gymnasium.spaces.MultiDiscrete(np.tile(high.astype(np.int64) + 1, 49))
        self.action_space = self.env.action_space
        self._max_episode_steps = int(self.env.unwrapped.max_steps)
        self._seed = None

    def seed(self, seed=None):
        self._seed = seed
        return [seed]

    def reset(self):
        obs, _ = self.env.reset(seed=self._seed)
        self._seed = None
        return obs.reshape(-1).astype("int64")

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(int(action))
        info = dict(info, is_success=bool(info.get("success", False)))
        if truncated and not terminated:
            info["TimeLimit.truncated"] = True
        return obs.reshape(-1).astype("int64"), float(reward), bool(terminated or truncated), info


def run_reference(reference: pathlib.Path, seed: int, run_dir: pathlib.Path, steps: int, prefill: int,
                  hours: float | None, threads: int) -> None:
    """The reference's run.py on our env, through the adapter; its results as our metrics.csv."""
    import importlib.util

    if importlib.util.find_spec("joblib") is None:
        raise SystemExit("the reference's agents import joblib: .venv/bin/pip install -e '.[peer]'")
    head = subprocess.run(["git", "-C", str(reference), "rev-parse", "HEAD"], capture_output=True, text=True)
    if head.returncode or not head.stdout.startswith(COMMIT):
        raise SystemExit(f"{reference} is not a checkout of kevslinger/DTQN at {COMMIT} (see this script's docstring)")
    os.environ["TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD"] = "1"
    import torch

    torch.set_num_threads(threads)
    from elsllm_rl.envs.minigrid import MINIGRID_TASKS

    gym_id = MINIGRID_TASKS[ENV]
    sys.modules.update(_gym_shim(lambda i: OldApiMiniGrid(i)))
    sys.modules["wandb"] = types.SimpleNamespace(run=None)
    sys.path.insert(0, str(reference))
    run_dir.mkdir(parents=True, exist_ok=True)
    os.chdir(run_dir)
    import run as ref  # the reference's run.py

    if prefill != PREFILL:
        prepopulate = ref.prepopulate
        ref.prepopulate = lambda agent, _steps, envs: prepopulate(agent, prefill, envs)
    sys.argv = ["run.py", "--envs", gym_id, "--num-steps", str(steps), "--disable-wandb", "--device", "cpu",
                "--seed", str(seed), "--project-name", "reference", "--verbose"]
    if hours:
        sys.argv += ["--time-limit", str(hours)]
    import time

    start = time.time()
    ref.run_experiment(ref.get_args())
    finished = not hours or time.time() - start < hours * 3600  # else its --time-limit stopped it
    results = next((run_dir / "policies" / "reference" / gym_id).glob("*_results.csv"))
    with open(results) as f:
        rows = list(csv.DictReader(f))
    from elsllm_rl.run.checkpoint import write_json
    from elsllm_rl.run.metrics import MetricsWriter

    (run_dir / "metrics.csv").unlink(missing_ok=True)
    writer = MetricsWriter(run_dir / "metrics.csv", None)
    for i, row in enumerate(rows):
        writer.write({"iteration": i, "frames": prefill + int(row["Step"]), "hours": float(row["Hours"]),
                      "eval_return": float(row[f"{gym_id}/Return"]),
                      "eval_episode_length": float(row[f"{gym_id}/EpisodeLength"]),
                      "eval_success_rate": float(row[f"{gym_id}/SuccessRate"])})
    writer.close()
    done = int(torch.load(next(results.parent.glob("*_mini_checkpoint.pt")), weights_only=False)["step"])
    config = {"agent": "reference_dtqn", "env": ENV, "seed": seed, "reference": f"kevslinger/DTQN@{COMMIT}",
              "argv": sys.argv[1:], "prefill": prefill, "num_steps": steps}
    write_json(run_dir / "config.json", config)
    if finished:  # its gradient steps start once the buffer holds a batch of episodes: done <= steps
        write_json(run_dir / "summary.json", {"agent": "reference_dtqn", "env": ENV, "seed": seed,
                                              "frames": prefill + steps, "gradient_steps": done})


def _job(kind: str, seed: int, args, threads: int) -> int:
    name = f"reference_dtqn_{ENV}_s{seed}" if kind == "reference" else f"dtqn_{ENV}_s{seed}"
    run_dir = args.root / name
    summary = run_dir / "summary.json"
    if summary.is_file() and json.loads(summary.read_text())["frames"] >= args.prefill + args.steps:
        print(f"done already: {run_dir}", flush=True)
        return 0
    if kind == "reference":
        cmd = [sys.executable, __file__, "one-reference", str(args.reference), str(seed), str(run_dir),
               str(args.steps), str(args.prefill), str(args.hours or 0), str(threads)]
    else:
        where = f"resume={run_dir}" if (run_dir / "checkpoint.pt").is_file() else f"run_dir={run_dir}"
        cmd = [sys.executable, "-m", "elsllm_rl.training", "agent=dtqn", f"env={ENV}",
               "env_options={obs_mode: symbolic}", "num_envs=1", "rollout_len=1", "checkpoint_every=5000",
               f"total_frames={args.prefill + args.steps}", f"dtqn_prefill={args.prefill}", f"seed={seed}",
               f"threads={threads}", "progress=false", where]
    return run_logged(cmd, run_dir, ROOT)


def _evaluation_rows(src: pathlib.Path, dest: pathlib.Path) -> None:
    """Copies the rows of ``src`` that hold a greedy evaluation (ours has one row a frame)."""
    with open(src, newline="") as f:
        reader = csv.DictReader(f)
        rows = [r for r in reader if r.get("eval_return")]
        fields = reader.fieldnames
    with open(dest, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)


def report(root: pathlib.Path, out: pathlib.Path) -> None:
    import shutil

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from elsllm_rl.run import read_metrics

    out.mkdir(parents=True, exist_ok=True)
    for run_dir in sorted(root.glob(f"*dtqn_{ENV}_s*")):
        if run_dir.is_dir() and (run_dir / "metrics.csv").is_file():
            dest = out / run_dir.name
            dest.mkdir(exist_ok=True)
            for name in ("summary.json", "config.json"):
                if (run_dir / name).is_file():
                    shutil.copy(run_dir / name, dest / name)
            _evaluation_rows(run_dir / "metrics.csv", dest / "metrics.csv")
    lines = [
        f"# Our DTQN beside the reference code (kevslinger/DTQN@{COMMIT}), {ENV} (issue 45)",
        "",
        "Greedy evaluation (10 episodes every 5,000 steps, epsilon 0) on the 7x7 symbolic view; frames count the "
        "random prefill on both sides. `done` marks a run that reached its planned steps.",
        "",
        "| implementation | seed | frames | done | last 5 evaluations: mean return | success | best evaluation |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    fig, ax = plt.subplots(figsize=(7, 3.6))
    for run_dir in sorted(p.parent for p in out.glob("*/metrics.csv")):
        m = read_metrics(run_dir)
        if "eval_return" not in m:
            continue
        keep = m["eval_return"] == m["eval_return"]
        frames, ret, success = m["frames"][keep], m["eval_return"][keep], m["eval_success_rate"][keep]
        if not len(frames):
            continue
        config = json.loads((run_dir / "config.json").read_text()) if (run_dir / "config.json").is_file() else {}
        agent = "reference DTQN" if run_dir.name.startswith("reference") else "ours"
        done = (run_dir / "summary.json").is_file()
        lines.append(f"| {agent} | {config.get('seed', '?')} | {int(frames[-1]):,} | {'yes' if done else 'no'} | "
                     f"{ret[-5:].mean():.3f} | {success[-5:].mean():.2f} | {ret.max():.3f} |")
        ax.plot(frames, ret, label=f"{agent} s{config.get('seed', '?')}")
    ax.set_xlabel("env frames (prefill included)")
    ax.set_ylabel("greedy evaluation return")
    ax.set_title(f"DTQN on {ENV}: ours and the reference code")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "curves.png", dpi=110)
    lines += ["", "![curves](curves.png)", "", "Commands:", "", "```",
              ".venv/bin/python bench/dtqn_reference_side_by_side.py run --seeds 0 --steps 100000 --jobs 2",
              ".venv/bin/python bench/dtqn_reference_side_by_side.py report", "```"]
    (out / "README.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def main(argv: list[str]) -> int:
    if argv[:1] == ["one-reference"]:
        reference, seed, run_dir, steps, prefill, hours, threads = argv[1:8]
        run_reference(pathlib.Path(reference), int(seed), pathlib.Path(run_dir), int(steps), int(prefill),
                      float(hours) or None, int(threads))
        return 0
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("command", choices=["run", "report"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--which", nargs="+", default=["reference", "ours"], choices=["reference", "ours"])
    parser.add_argument("--steps", type=int, default=100_000, help="training steps after the prefill")
    parser.add_argument("--prefill", type=int, default=PREFILL, help="random steps first (the reference: 50,000)")
    parser.add_argument("--hours", type=float, default=None, help="the reference stops with a checkpoint by then")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--reference", type=pathlib.Path, default=pathlib.Path("/tmp/DTQN"))
    parser.add_argument("--root", type=pathlib.Path, default=ROOT / "runs" / "dtqn_vs_reference")
    parser.add_argument("--out", type=pathlib.Path, default=OUT)
    args = parser.parse_args(argv)
    if args.command == "report":
        report(args.root, args.out)
        return 0
    args.root = args.root.resolve()
    args.reference = args.reference.resolve()
    threads = 1 if args.jobs > 1 else 2
    jobs = [(kind, seed) for seed in args.seeds for kind in args.which]
    with concurrent.futures.ThreadPoolExecutor(args.jobs) as pool:
        codes = list(pool.map(lambda j: _job(j[0], j[1], args, threads), jobs))
    return max(codes, default=0)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
