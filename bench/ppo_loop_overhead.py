"""The loop outside the belief: memory-free PPO through this project's TorchRL pipeline
against a minimal plain-PyTorch PPO loop over the same gymnasium envs and the same network.

Setting of issue 12: MiniGrid-DoorKey-5x5, symbolic view, 16 envs, rollout 128, 4 epochs
of 8 minibatches of 256, GAE (0.99, 0.95), clip 0.2, entropy 0.01, AdamW 2.5e-4, gradient
clip 0.5. The plain loop (the ceiling for this pipeline) steps a Python list of the same
gymnasium envs (``make_minigrid`` with the success wrapper), runs the same encoder and heads
(``ObservationEncoder``, ``actor_head``, ``critic_head``) as ``torch.nn`` modules, stores the
rollout in preallocated tensors, and computes GAE and the clipped loss by hand. Both run
``--iterations`` PPO iterations, taking turns twice (the better round kept). Prints a table
and writes it into docs/benchmarks.md.

Usage: .venv/bin/python bench/ppo_loop_overhead.py [--iterations 8] [--no-doc]
"""
from __future__ import annotations

import argparse
import csv
import platform
import tempfile
import time

import numpy as np
import torch
from torch import nn

from _doc import publish

from elsllm_rl.agents.actor_critic import actor_head, critic_head
from elsllm_rl.envs.minigrid import make_minigrid, minigrid_observation_range
from elsllm_rl.modules.encoders import ObservationEncoder
from elsllm_rl.run import load_config
from elsllm_rl.training import train

ENVS, STEPS, EPOCHS, MINIBATCHES = 16, 128, 4, 8
GAMMA, LAMBDA, CLIP, ENT, VF, LR, GRAD = 0.99, 0.95, 0.2, 0.01, 0.5, 2.5e-4, 0.5


def torchrl_loop(iterations: int) -> tuple[float, float]:
    """Seconds per batch (collection, update) of ``recipes/train.py agent=ppo`` at this setting."""
    with tempfile.TemporaryDirectory() as tmp:
        cfg = load_config([
            "agent=ppo", "env=DoorKey-5x5", "env_options={obs_mode: symbolic}", f"num_envs={ENVS}",
            f"rollout_len={STEPS}", f"epochs={EPOCHS}", f"minibatches={MINIBATCHES}", f"lr={LR}",
            f"gae_lambda={LAMBDA}", f"ent_coef={ENT}", "progress=false", "checkpoint_every=1000",
            f"total_frames={ENVS * STEPS * (iterations + 1)}", f"run_dir={tmp}/run",
        ])
        train(cfg)
        with open(f"{tmp}/run/metrics.csv") as f:
            rows = list(csv.DictReader(f))[1:]
    return (sum(float(r["time_collect"]) for r in rows) / len(rows),
            sum(float(r["time_update"]) for r in rows) / len(rows))


class PlainActorCritic(nn.Module):
    def __init__(self, n_actions: int):
        super().__init__()
        low, high = minigrid_observation_range("symbolic")
        self.encoder = ObservationEncoder((7, 7, 3), low, high, features=256)
        self.actor = actor_head(256, n_actions)
        self.critic = critic_head(256)

    def forward(self, obs):
        f = self.encoder(obs)
        return self.actor(f), self.critic(f).squeeze(-1)


def plain_loop(iterations: int, seed: int = 0) -> tuple[float, float]:
    """Seconds per batch (collection, update) of the plain-PyTorch PPO loop."""
    torch.manual_seed(seed)
    envs = [make_minigrid("MiniGrid-DoorKey-5x5-v0", "symbolic") for _ in range(ENVS)]
    obs = np.stack([e.reset(seed=seed + i)[0] for i, e in enumerate(envs)])
    net = PlainActorCritic(int(envs[0].action_space.n))
    opt = torch.optim.AdamW(net.parameters(), lr=LR, weight_decay=0.0)
    b_obs = torch.zeros(STEPS, ENVS, 7, 7, 3, dtype=torch.uint8)
    b_act = torch.zeros(STEPS, ENVS, dtype=torch.long)
    b_logp, b_val, b_rew, b_done = (torch.zeros(STEPS, ENVS) for _ in range(4))
    collect, update = [], []
    for _ in range(iterations + 1):
        t0 = time.perf_counter()
        with torch.no_grad():
            for t in range(STEPS):
                o = torch.from_numpy(obs)
                logits, value = net(o)
                dist = torch.distributions.Categorical(logits=logits)
                a = dist.sample()
                b_obs[t], b_act[t], b_logp[t], b_val[t] = o, a, dist.log_prob(a), value
                for i, (env, ai) in enumerate(zip(envs, a.tolist(), strict=True)):
                    o_i, r, term, trunc, _ = env.step(ai)
                    if term or trunc:
                        o_i, _ = env.reset()
                    obs[i] = o_i
                    b_rew[t, i], b_done[t, i] = r, float(term or trunc)
            _, last_value = net(torch.from_numpy(obs))
            adv = torch.zeros(STEPS, ENVS)
            gae = torch.zeros(ENVS)
            for t in reversed(range(STEPS)):
                nxt = last_value if t == STEPS - 1 else b_val[t + 1]
                nonterminal = 1.0 - b_done[t]
                delta = b_rew[t] + GAMMA * nxt * nonterminal - b_val[t]
                gae = delta + GAMMA * LAMBDA * nonterminal * gae
                adv[t] = gae
            ret = adv + b_val
        t1 = time.perf_counter()
        flat = [x.reshape(STEPS * ENVS, *x.shape[2:]) for x in (b_obs, b_act, b_logp, adv, ret)]
        for _ in range(EPOCHS):
            for idx in torch.randperm(STEPS * ENVS).chunk(MINIBATCHES):
                o, a, old_logp, ad, rt = (x[idx] for x in flat)
                ad = (ad - ad.mean()) / ad.std().clamp_min(1e-8)
                logits, value = net(o)
                dist = torch.distributions.Categorical(logits=logits)
                ratio = (dist.log_prob(a) - old_logp).exp()
                policy_loss = -torch.min(ratio * ad, ratio.clamp(1 - CLIP, 1 + CLIP) * ad).mean()
                loss = policy_loss + VF * (value - rt).pow(2).mean() - ENT * dist.entropy().mean()
                opt.zero_grad(set_to_none=True)
                loss.backward()
                nn.utils.clip_grad_norm_(net.parameters(), GRAD)
                opt.step()
        t2 = time.perf_counter()
        collect.append(t1 - t0)
        update.append(t2 - t1)
    return sum(collect[1:]) / iterations, sum(update[1:]) / iterations


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--iterations", type=int, default=8)
    parser.add_argument("--no-doc", action="store_true")
    args = parser.parse_args()
    best = {}
    for _ in range(2):
        for name, loop in (("TorchRL pipeline (recipes/train.py agent=ppo)", torchrl_loop),
                           ("plain PyTorch loop", plain_loop)):
            c, u = loop(args.iterations)
            if name not in best or c + u < sum(best[name]):
                best[name] = (c, u)
            print(f"{name}: collect {c:.3f} s + update {u:.3f} s per batch", flush=True)
    frames = ENVS * STEPS
    plain = best["plain PyTorch loop"]
    lines = [
        "## The loop outside the belief (`bench/ppo_loop_overhead.py`)",
        "",
        f"Machine: {platform.machine()}, {torch.get_num_threads()} torch threads, torch {torch.__version__}. "
        f"Memory-free PPO on DoorKey-5x5 symbolic, {ENVS} envs, rollout {STEPS}, {EPOCHS} epochs x {MINIBATCHES} "
        f"minibatches, the same network, {args.iterations} iterations per round after one warm-up, two rounds "
        "taking turns, the better kept. The plain loop steps a Python list of the same gymnasium envs and "
        "computes GAE and the clipped loss by hand: the ceiling for this pipeline.",
        "",
        "| loop | collect s / batch | update s / batch | fps | collect / plain's | update / plain's | fps / plain's |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, (c, u) in best.items():
        lines.append(
            f"| {name} | {c:.3f} | {u:.3f} | {frames / (c + u):.0f} | {c / plain[0]:.2f} | {u / plain[1]:.2f} | "
            f"{(plain[0] + plain[1]) / (c + u):.2f} |"
        )
    publish("ppo_loop_overhead", "\n".join(lines), write=not args.no_doc)


if __name__ == "__main__":
    main()
