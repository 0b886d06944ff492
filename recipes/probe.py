"""What the belief knows: linear probes of the true latent state from each feature set.

    .venv/bin/python recipes/probe.py --env DoorKey-6x6 --env-options "{obs_mode: symbolic}" --out DIR

Collects --envs x --steps steps with a behaviour policy (uniformly random by default, or
--policy RUN_DIR: a trained run of recipes/train.py, its actions sampled), reads the true
latent variables of every step from the simulator (elsllm_rl/evaluation/latents.py: the
agent's absolute position and heading, the key carried, the doors' states, whether and
how long ago the key and the doors were seen; RandomMaze: position and goal direction),
computes each feature set from the recorded tokens (the current token, frame stacks of 4
and 16 tokens, ELSLLM's belief with the embedded MiniLM, the same LM with random weights,
HELM's belief, the token beside ELSLLM's belief, the jl projection scale and, unless
--no-grid, every beta in {0, 1, 10, inf} at every LM layer), and fits linear probes on 60%
of the episodes, with the regularisation chosen on 20% and the score on the other 20%:
ridge R² for continuous targets, multinomial logistic accuracy for discrete ones, each with
a 95% bootstrap interval over test episodes and the chance level.

Writes into --out: probes.csv (every feature x target), table.md (rows: feature sets,
columns: targets), heatmap.png (probe quality against beta x layer, one panel per target)
and probe.json (the settings, the command, the data's size and the timings).

    .venv/bin/python recipes/probe.py summary DIR [DIR ...]

prints one table over several result directories: each feature set's mean normalised
score, (score - chance) / (1 - chance) over the targets that are not (nearly) constant.
"""
from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import pathlib
import shlex
import sys
import time

import torch
import yaml

from elsllm_rl.probes.data import collect_probe_data
from elsllm_rl.probes.features import BELIEF_GRID, default_feature_specs
from elsllm_rl.probes.scores import run_probes

FIELDS = ["feature", "target", "metric", "score", "low", "high", "chance", "regularisation", "test_episodes", "dims",
          "seconds"]


def _cell(row: dict) -> str:
    if math.isnan(row["score"]):
        return "const."
    return f"{row['score']:.2f} [{row['low']:.2f}, {row['high']:.2f}]"


def write_table(rows: list[dict], path: pathlib.Path, header: str) -> str:
    """Markdown: feature sets down, targets across; a chance row first."""
    targets = list(dict.fromkeys(r["target"] for r in rows))
    features = list(dict.fromkeys(r["feature"] for r in rows))
    by = {(r["feature"], r["target"]): r for r in rows}
    metric = {t: next(r["metric"] for r in rows if r["target"] == t) for t in targets}
    lines = [header, "", "| feature set | " + " | ".join(f"{t} ({metric[t]})" for t in targets) + " |",
             "| --- | " + " | ".join("---" for _ in targets) + " |"]
    chance = []
    for t in targets:
        values = [by[(f, t)]["chance"] for f in features if not math.isnan(by[(f, t)]["chance"])]
        chance.append(f"{values[0]:.2f}" if values else "const.")
    lines.append("| *chance* | " + " | ".join(chance) + " |")
    for f in features:
        lines.append(f"| {f} | " + " | ".join(_cell(by[(f, t)]) for t in targets) + " |")
    text = "\n".join(lines) + "\n"
    path.write_text(text)
    return text


def write_heatmap(rows: list[dict], path: pathlib.Path, title: str, num_layers: int = 6) -> bool:
    """Probe score against beta x layer, one panel per target (needs the grid's features)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    betas, layers = BELIEF_GRID["beta"], tuple(range(1, num_layers + 1))
    by = {(r["feature"], r["target"]): r for r in rows}

    def name(beta, layer):
        return "ELSLLM h_t" if beta == 1.0 and layer == layers[-1] else f"h_t beta={beta:g} layer={layer}"

    targets = [t for t in dict.fromkeys(r["target"] for r in rows)
               if all((name(b, ly), t) in by for b in betas for ly in layers)
               and not math.isnan(by[(name(1.0, layers[-1]), t)]["score"])]
    if not targets:
        return False
    cols = min(4, len(targets))
    nrows = math.ceil(len(targets) / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(3.4 * cols, 2.9 * nrows), squeeze=False)
    for ax, t in zip(axes.flat, targets, strict=False):
        grid = torch.tensor([[by[(name(b, ly), t)]["score"] for ly in layers] for b in betas])
        chance = by[(name(1.0, layers[-1]), t)]["chance"]
        token = by.get(("token (memory-free)", t), {}).get("score", float("nan"))
        im = ax.imshow(grid.numpy(), cmap="viridis", aspect="auto")
        for i in range(len(betas)):
            for j in range(len(layers)):
                ax.text(j, i, f"{grid[i, j]:.2f}", ha="center", va="center", fontsize=7,
                        color="white" if grid[i, j] < grid.mean() else "black")
        ax.set_xticks(range(len(layers)), [str(x) for x in layers])
        ax.set_yticks(range(len(betas)), [f"{b:g}" for b in betas])
        ax.set_xlabel("LM layer")
        ax.set_ylabel("beta")
        metric = by[(name(1.0, layers[-1]), t)]["metric"]
        ax.set_title(f"{t} ({metric})\nchance {chance:.2f}, token {token:.2f}", fontsize=8)
        fig.colorbar(im, ax=ax, fraction=0.046)
    for ax in list(axes.flat)[len(targets):]:
        ax.axis("off")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


#: feature sets of the cross-task summary
SUMMARY_FEATURES = ("token (memory-free)", "frame stack k=4", "frame stack k=16", "ELSLLM h_t",
                    "ELSLLM h_t, random LM weights", "HELM h_t", "token + ELSLLM h_t", "ELSLLM h_t, jl scale")


def summarize(dirs: list[pathlib.Path]) -> str:
    """One table over tasks: each feature set's mean normalised probe score.

    A target's normalised score is ``(score - chance) / (1 - chance)``: 0 at chance, 1 for
    a perfect probe (R²'s chance is about 0, so it is about R² itself). Targets that are
    constant, or whose chance is at least 0.98 (nearly constant in the data), are left out.
    """
    lines = ["| feature set | " + " | ".join(d.name for d in dirs) + " |",
             "| --- | " + " | ".join("---" for _ in dirs) + " |"]
    per_dir = []
    for d in dirs:
        with (d / "probes.csv").open() as f:
            rows = [r for r in csv.DictReader(f)]
        scores: dict[str, list[float]] = {}
        for r in rows:
            score, chance = float(r["score"]), float(r["chance"])
            if math.isnan(score) or math.isnan(chance) or chance >= 0.98:
                continue
            scores.setdefault(r["feature"], []).append((score - chance) / (1 - chance))
        per_dir.append({k: sum(v) / len(v) for k, v in scores.items()})
    for feature in SUMMARY_FEATURES:
        lines.append(f"| {feature} | " + " | ".join(
            f"{m[feature]:.2f}" if feature in m else "—" for m in per_dir) + " |")
    best = []
    for m in per_dir:
        grid = {k: v for k, v in m.items() if k.startswith("h_t beta=") or k == "ELSLLM h_t"}
        top = max(grid, key=grid.get) if grid else None
        best.append(f"{top.replace('ELSLLM h_t', 'h_t beta=1 last layer')} ({grid[top]:.2f})" if top else "—")
    lines.append("| best h_t of the beta x layer grid | " + " | ".join(best) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    if argv and argv[0] == "summary":
        dirs = [pathlib.Path(d) for d in argv[1:]]
        if not dirs:
            print("usage: probe.py summary RESULT_DIR [RESULT_DIR ...]", file=sys.stderr)
            return 2
        print(summarize(dirs), end="")
        return 0
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="DoorKey-6x6")
    parser.add_argument("--env-options", default="{obs_mode: symbolic}",
                        help='make_env options, YAML: "{obs_mode: symbolic}"')
    parser.add_argument("--envs", type=int, default=64, help="envs stepped together")
    parser.add_argument("--steps", type=int, default=320, help="steps per env")
    parser.add_argument("--policy", default="random", help="random (default) or a run directory of recipes/train.py")
    parser.add_argument("--lm", default="minilm", help="the belief's LM (minilm; tiny for tests)")
    parser.add_argument("--no-grid", action="store_true", help="skip the beta x layer grid (and the heatmap)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the envs, the random policy and the splits")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    parser.add_argument("--out", type=pathlib.Path, required=True, help="output directory")
    parser.add_argument("--debug", action="store_true", help="tracebacks instead of one-line errors")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s: %(message)s")
    if args.threads:
        torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    try:
        options = yaml.safe_load(args.env_options) or {}
        if not isinstance(options, dict):
            raise ValueError(
                f'--env-options must be a mapping such as "{{obs_mode: symbolic}}", got {args.env_options!r}'
            )
        for key in ("envs", "steps"):
            if getattr(args, key) < 1:
                raise ValueError(f"--{key} must be positive, got {getattr(args, key)}")
        policy = None if args.policy == "random" else pathlib.Path(args.policy)
        print(
            f"probe: {args.env} {options}, {args.envs} envs x {args.steps} steps, behaviour {args.policy}", flush=True
        )
        data = collect_probe_data(
            args.env, num_envs=args.envs, steps=args.steps, seed=args.seed, env_options=options, policy=policy
        )
    except (ValueError, FileNotFoundError, ImportError, yaml.YAMLError) as err:
        if args.debug:
            raise
        print(f"probe.py: error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2
    collect_s = time.perf_counter() - t0
    lengths = torch.bincount(data.episode.reshape(-1)).float()
    print(
        f"collected {data.tokens.shape[0] * data.tokens.shape[1]:,} steps, {data.num_episodes} episodes "
        f"(mean length {lengths.mean():.1f}) in {collect_s:.0f} s; targets: " + ", ".join(t.name for t in data.targets),
        flush=True,
    )

    layers = 6
    if args.lm != "minilm":
        from elsllm_rl.modules.lm.loading import load_hf_model

        layers = load_hf_model(args.lm).config.num_hidden_layers
    specs = default_feature_specs(args.lm, grid=not args.no_grid, num_layers=layers)
    done = [0]

    def report(spec, block):
        done[0] += 1
        print(
            f"[{done[0]}/{len(specs)}] {spec.name} ({block[0]['dims']} dims, {block[0]['seconds']:.0f} s): "
            + ", ".join(f"{r['target']} {r['score']:.2f}" for r in block),
            flush=True,
        )

    rows = run_probes(data, specs, seed=args.seed, on_feature=report)
    args.out.mkdir(parents=True, exist_ok=True)
    with (args.out / "probes.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=FIELDS)
        writer.writeheader()
        for r in rows:
            writer.writerow({k: (f"{v:.4f}" if isinstance(v, float) else v) for k, v in r.items()})
    command = "recipes/probe.py " + " ".join(shlex.quote(a) for a in argv)
    frames = data.tokens.shape[0] * data.tokens.shape[1]
    header = (
        f"Probes on {args.env} {options}: {frames:,} steps ({data.num_episodes} episodes, {args.envs} envs x "
        f"{args.steps} steps), behaviour policy {args.policy}, seed {args.seed}. Test scores on 20% of the "
        "episodes with 95% bootstrap intervals over them; R² for continuous targets (ridge), accuracy for "
        f"discrete ones (logistic); const.: one class in the training episodes.\n\n`{command}`"
    )
    table = write_table(rows, args.out / "table.md", header)
    has_map = not args.no_grid and write_heatmap(
        rows,
        args.out / "heatmap.png",
        f"{args.env}: probe score of h_t (MiniLM) by beta and layer, "
        f"{frames:,} steps, behaviour {pathlib.Path(args.policy).name}",
        num_layers=layers,
    )
    total_s = time.perf_counter() - t0
    (args.out / "probe.json").write_text(
        json.dumps(
            {
                "command": command,
                "env": args.env,
                "env_options": options,
                "envs": args.envs,
                "steps": args.steps,
                "frames": frames,
                "episodes": data.num_episodes,
                "mean_episode_length": float(lengths.mean()),
                "policy": args.policy,
                "lm": args.lm,
                "seed": args.seed,
                "threads": torch.get_num_threads(),
                "targets": [{"name": t.name, "kind": t.kind, "classes": t.classes} for t in data.targets],
                "collect_seconds": collect_s,
                "total_seconds": total_s,
            },
            indent=2,
        )
        + "\n"
    )
    print()
    print(table)
    print(
        f"wrote {args.out}/probes.csv, table.md{', heatmap.png' if has_map else ''}, probe.json "
        f"in {total_s / 60:.1f} min"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
