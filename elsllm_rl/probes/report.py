"""A probe study of one env, written to a folder: probes.csv, table.md, heatmap.png and
probe.json; and the summary table over several such folders."""
from __future__ import annotations

import csv
import json
import logging
import math
import pathlib
import time
from collections.abc import Callable

import torch

from elsllm_rl.probes.data import collect_probe_data
from elsllm_rl.probes.features import BELIEF_GRID, default_feature_specs
from elsllm_rl.probes.scores import run_probes

__all__ = ["FIELDS", "SUMMARY_FEATURES", "probe_study", "summarize", "write_heatmap", "write_table"]

logger = logging.getLogger(__name__)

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


def summarize(dirs: list[pathlib.Path], features: tuple[str, ...] = SUMMARY_FEATURES, grid: bool = True) -> str:
    """One table over tasks: each feature set's mean normalised probe score.

    A target's normalised score is ``(score - chance) / (1 - chance)``: 0 at chance, 1 for
    a perfect probe (R²'s chance is about 0, so it is about R² itself). Targets that are
    constant, or whose chance is at least 0.98 (nearly constant in the data), are left out.

    Args:
        dirs: one probe study's output folder per task (its ``probes.csv``).
        features: the feature sets (rows), in order.
        grid: add the row of the best h_t of the beta x layer grid.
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
    for feature in features:
        lines.append(f"| {feature} | " + " | ".join(
            f"{m[feature]:.2f}" if feature in m else "—" for m in per_dir) + " |")
    if not grid:
        return "\n".join(lines) + "\n"
    best = []
    for m in per_dir:
        grid = {k: v for k, v in m.items() if k.startswith("h_t beta=") or k == "ELSLLM h_t"}
        top = max(grid, key=grid.get) if grid else None
        best.append(f"{top.replace('ELSLLM h_t', 'h_t beta=1 last layer')} ({grid[top]:.2f})" if top else "—")
    lines.append("| best h_t of the beta x layer grid | " + " | ".join(best) + " |")
    return "\n".join(lines) + "\n"


def probe_study(env: str, out: pathlib.Path, env_options: dict | None = None, envs: int = 64, steps: int = 320,
                policy: str = "random", lm: str = "minilm", grid: bool = True, seed: int = 0, command: str = "",
                on_feature: Callable | None = None) -> dict:
    """Records ``envs x steps`` steps of ``env`` under a behaviour policy (uniformly random,
    or a run directory's trained policy, its actions sampled), scores linear probes of the
    true latent state from every feature set, and writes ``out``: ``probes.csv`` (every
    feature x target), ``table.md``, ``heatmap.png`` (probe quality against beta x layer,
    with ``grid``) and ``probe.json`` (the settings, ``command``, the data's size, timings).

    Args:
        on_feature: called with each feature set's spec and rows as it is scored (progress).

    Returns:
        ``probe.json``'s content, with ``table`` (the markdown) and ``heatmap`` (whether drawn).

    Raises:
        ValueError: non-positive ``envs`` or ``steps``, an env without a latent reader, a
            policy trained on another env.
    """
    env_options = dict(env_options or {})
    for key, value in (("envs", envs), ("steps", steps)):
        if value < 1:
            raise ValueError(f"--{key} must be positive, got {value}")
    t0 = time.perf_counter()
    data = collect_probe_data(env, num_envs=envs, steps=steps, seed=seed, env_options=env_options,
                              policy=None if policy == "random" else pathlib.Path(policy))
    collect_s = time.perf_counter() - t0
    lengths = torch.bincount(data.episode.reshape(-1)).float()
    frames = data.tokens.shape[0] * data.tokens.shape[1]
    logger.info("collected %s steps, %d episodes (mean length %.1f) in %.0f s; targets: %s", f"{frames:,}",
                data.num_episodes, lengths.mean(), collect_s, ", ".join(t.name for t in data.targets))
    layers = 6
    if lm != "minilm":
        from elsllm_rl.modules.lm.loading import load_hf_model

        layers = load_hf_model(lm).config.num_hidden_layers
    specs = default_feature_specs(lm, grid=grid, num_layers=layers)
    rows = run_probes(data, specs, seed=seed, on_feature=on_feature)
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with (out / "probes.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=FIELDS)
        writer.writeheader()
        for r in rows:
            writer.writerow({k: (f"{v:.4f}" if isinstance(v, float) else v) for k, v in r.items()})
    header = (
        f"Probes on {env} {env_options}: {frames:,} steps ({data.num_episodes} episodes, {envs} envs x "
        f"{steps} steps), behaviour policy {policy}, seed {seed}. Test scores on 20% of the "
        "episodes with 95% bootstrap intervals over them; R² for continuous targets (ridge), accuracy for "
        f"discrete ones (logistic); const.: one class in the training episodes.\n\n`{command}`"
    )
    table = write_table(rows, out / "table.md", header)
    has_map = grid and write_heatmap(
        rows, out / "heatmap.png",
        f"{env}: probe score of h_t (MiniLM) by beta and layer, {frames:,} steps, "
        f"behaviour {pathlib.Path(policy).name}",
        num_layers=layers,
    )
    info = {
        "command": command, "env": env, "env_options": env_options, "envs": envs, "steps": steps, "frames": frames,
        "episodes": data.num_episodes, "mean_episode_length": float(lengths.mean()), "policy": policy, "lm": lm,
        "seed": seed, "threads": torch.get_num_threads(),
        "targets": [{"name": t.name, "kind": t.kind, "classes": t.classes} for t in data.targets],
        "collect_seconds": collect_s, "total_seconds": time.perf_counter() - t0,
    }
    (out / "probe.json").write_text(json.dumps(info, indent=2) + "\n")
    return {**info, "table": table, "heatmap": has_map}
