"""Golden runs: every agent on a small fixed-seed config, recorded to show that a refactor
changes no number.

    .venv/bin/python scripts/golden_runs.py record golden.json     # before the change
    .venv/bin/python scripts/golden_runs.py check golden.json      # after it: exit 1 on any difference

Each agent trains a few iterations (tiny LM, 2 envs, symbolic Dynamic-Obstacles-Random-6x6,
whose episodes end within a batch, one thread; one run stopped and resumed) and
the record keeps its ``metrics.csv`` without the time columns (``fps``, ``time_collect``,
``time_update``) and a SHA-256 of every tensor of its final checkpoint's parameters and
optimiser state (sorted, so that a renamed module path does not count as a change). Float
results depend on the machine's BLAS: compare records made on the same machine.
"""
from __future__ import annotations

import argparse
import csv
import hashlib
import json
import pathlib
import sys
import tempfile

import torch

#: the columns of metrics.csv that measure time, not learning
TIME_COLUMNS = ("fps", "time_collect", "time_update")
SMALL = ["env=Dynamic-Obstacles-Random-6x6", "env_options={obs_mode: symbolic}", "lm=tiny", "window=16", "num_envs=2",
         "rollout_len=32", "minibatches=2", "epochs=2", "features=16", "total_frames=192", "threads=1",
         "progress=false", "checkpoint_every=1", "seed=3"]
DTQN = ["dtqn_prefill=32", "dtqn_context=8", "dtqn_buffer=2048", "dtqn_batch=4", "dtqn_target_update_frames=32",
        "dtqn_updates_per_step=0.125", "dtqn_dim=16", "dtqn_heads=2"]
RESUME = "<resume>"
#: (name, agent, extra overrides): every agent once, and the resolution paths of the config
CASES = [
    ("ppo", "ppo", []),
    ("ppo_tuned", "ppo", ["settings=tuned"]),
    ("lstm_ppo", "lstm_ppo", []),
    ("helm", "helm", []),
    ("elsllm", "elsllm", []),
    ("elsllm_lr_anneal", "elsllm", ["lr_anneal=true", "ent_coef_final=0.0"]),
    ("elsllm_train_input", "elsllm_train_input", []),
    ("elsllm_train_llm", "elsllm_train_llm", []),
    ("dtqn", "dtqn", DTQN),
    ("elsllm_resumed", "elsllm", [RESUME]),
    ("lstm_ppo_resumed", "lstm_ppo", [RESUME]),
    ("dtqn_resumed", "dtqn", [*DTQN, RESUME]),
]


def _tensors(obj, out: list[str]) -> None:
    if isinstance(obj, torch.Tensor):
        t = obj.detach().cpu().contiguous()
        out.append(f"{tuple(t.shape)}:{t.dtype}:{hashlib.sha256(t.numpy().tobytes()).hexdigest()[:16]}")
    elif isinstance(obj, dict):
        for v in obj.values():
            _tensors(v, out)
    elif isinstance(obj, (list, tuple)):
        for v in obj:
            _tensors(v, out)


def _train(overrides: list[str], run_dir: pathlib.Path | None) -> None:
    try:  # the layout after the redesign, then the one before it
        from elsllm_rl.run import load_config
    except ImportError:
        from elsllm_rl.training import load_config
    from elsllm_rl.training import train

    train(load_config([*overrides, *([f"run_dir={run_dir}"] if run_dir else [])]))


def record_one(agent: str, extra: list[str], root: pathlib.Path) -> dict:
    run_dir = root / agent
    if RESUME in extra:  # two iterations, then resumed from the checkpoint to the budget
        extra = [e for e in extra if e != RESUME]
        _train([f"agent={agent}", *SMALL, *extra, "total_frames=128"], run_dir)
        _train([f"agent={agent}", *SMALL, *extra, f"resume={run_dir}"], None)
    else:
        _train([f"agent={agent}", *SMALL, *extra], run_dir)
    with open(run_dir / "metrics.csv") as f:
        rows = [{k: v for k, v in r.items() if k not in TIME_COLUMNS} for r in csv.DictReader(f)]
    state = torch.load(run_dir / "checkpoint.pt", weights_only=False, map_location="cpu")
    hashes: list[str] = []
    for key in ("policy", "memory", "trained_belief", "loss", "optimizer"):
        _tensors(state.get(key), hashes)
    return {"metrics": rows, "tensors": sorted(hashes), "frames": state["frames"]}


def record() -> dict:
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, agent, extra in CASES:
            out[name] = record_one(agent, extra, pathlib.Path(tmp) / name)
            print(f"{name}: {len(out[name]['metrics'])} rows, {len(out[name]['tensors'])} tensors", flush=True)
    return out


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("command", choices=["record", "check"])
    parser.add_argument("path", type=pathlib.Path)
    args = parser.parse_args(argv)
    now = record()
    if args.command == "record":
        args.path.write_text(json.dumps(now, indent=1) + "\n")
        print(f"wrote {args.path}")
        return 0
    before = json.loads(args.path.read_text())
    bad = [name for name in before if before[name] != now.get(name)]
    for name in before:
        same = name not in bad
        print(f"{name:<22} {'identical' if same else 'DIFFERS'}")
        if not same:
            b, n = before[name], now.get(name, {})
            for i, (rb, rn) in enumerate(zip(b["metrics"], n.get("metrics", []))):
                diff = {k: (rb[k], rn.get(k)) for k in rb if rb[k] != rn.get(k)}
                if diff:
                    print(f"  first differing metrics row {i}: {diff}")
                    break
            if b["tensors"] != n.get("tensors"):
                print("  final tensors differ")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
