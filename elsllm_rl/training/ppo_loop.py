"""The PPO loop shared by every agent: TorchRL collector, GAE, ClipPPOLoss, minibatch epochs."""
from __future__ import annotations

import logging
import time
from types import SimpleNamespace

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.modules import set_recurrent_mode
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from elsllm_rl.agents import get_agent
from elsllm_rl.device import resolve_device
from elsllm_rl.evaluation.episodes import EpisodeLog, finished_episodes
from elsllm_rl.training.checkpoint import save_checkpoint, set_rng_states
from elsllm_rl.training.collectors import make_collector, worker_failure
from elsllm_rl.training.run_files import (
    MetricsWriter,
    Progress,
    close_loggers,
    extra_loggers,
    log_row,
    mean_or_nan,
    prepare_run_dir,
    start_run_dir,
    write_summary,
)
from elsllm_rl.training.threads import default_threads
from elsllm_rl.training.training_env import make_training_env

__all__ = ["make_ppo_loss", "train_ppo"]

logger = logging.getLogger(__name__)

def _linear(start: float, end: float | None, progress: float) -> float:
    return start if end is None else start + (end - start) * min(max(progress, 0.0), 1.0)


def train_ppo(cfg: dict) -> dict:
    """Trains ``cfg["agent"]`` on ``cfg["env"]`` with PPO; returns the summary.

    Writes into the run directory ``metrics.csv`` (one row per iteration),
    ``checkpoint.pt`` (every ``checkpoint_every`` iterations and at the end),
    ``config.json``, ``summary.json`` (the final-window figures) and ``curves.png``.
    ``cfg["resume"]`` names a run directory to continue from its checkpoint.
    """
    run_dir, state = prepare_run_dir(cfg)

    workers = int(cfg["num_workers"])
    # the main process gets the cores the workers leave (it runs the updates)
    torch.set_num_threads(int(cfg.get("threads") or default_threads(workers)))
    torch.manual_seed(cfg["seed"])
    agent_spec = get_agent(cfg["agent"])
    envs_per_worker = cfg["num_envs"] // workers
    frames_per_batch = cfg["num_envs"] * cfg["rollout_len"]
    start_iteration = 0 if state is None else state["iteration"]
    frames_done = 0 if state is None else state["frames"]
    # a resumed run reseeds its envs, so it does not replay the episodes it already saw
    env_seed = cfg["seed"] * 1000 + start_iteration

    device = resolve_device(cfg["device"])
    env = make_training_env(cfg, envs_per_worker, env_seed)
    net = agent_spec.build(env, SimpleNamespace(**cfg)).to(device)
    if net.memory is not None and (workers > 1 or cfg["collector"] != "local"):
        raise ValueError(
            f"agent={cfg['agent']} trains its memory in the policy and updates once per batch in one process: "
            "use num_workers=1 and collector=local"
        )
    optimizer = torch.optim.AdamW(net.trainable_parameters(), lr=cfg["lr"], weight_decay=cfg["weight_decay"])
    loss_module, trunk = make_ppo_loss(cfg, net)
    loss_module.to(device)  # its coefficient buffers beside the parameters
    advantage = GAE(
        gamma=cfg["gamma"], lmbda=cfg["gae_lambda"], value_network=net.critic, average_gae=False,
        deactivate_vmap=net.recurrent,
    ).to(device)
    episodes = EpisodeLog()
    if state is not None:
        net.operator.load_state_dict(state["policy"])
        if net.memory is not None:
            net.memory.load_state_dict(state["memory"], strict=False)
            net.memory.refresh()
        optimizer.load_state_dict(state["optimizer"])
        episodes.load_state_dict(state["episodes"])
        set_rng_states(state["rng"])
        logger.info("resumed %s at %d frames (iteration %d)", run_dir, frames_done, start_iteration)

    remaining = max(cfg["total_frames"] - frames_done, 0)
    in_process = workers == 1 and cfg["collector"] == "local"
    if not in_process:
        env.close()  # each worker builds its own env batch and frozen LM
    collector = make_collector(cfg, env if in_process else None, net.policy, net.actor, remaining, env_seed, device)
    start_run_dir(run_dir, cfg)
    metrics = MetricsWriter(run_dir / "metrics.csv", start_iteration if state else None)
    extra = extra_loggers(cfg, run_dir)
    minibatch = frames_per_batch // cfg["minibatches"]
    buffer = ReplayBuffer(
        storage=LazyTensorStorage(frames_per_batch, device=device), sampler=SamplerWithoutReplacement(),
        batch_size=minibatch,
    )

    progress = Progress(cfg, frames_done, {"ret": "episode_return", "succ": "success_rate"})
    iteration = start_iteration
    memory_prefix = {}  # the ablations: tokens preceding the batch, for the learner's contexts

    def checkpoint():
        save_checkpoint(
            run_dir,
            {
                "policy": net.operator.state_dict(),
                "memory": net.memory.trainable_state_dict() if net.memory is not None else None,
                "optimizer": optimizer.state_dict(),
                "config": cfg,
                "frames": frames_done,
                "iteration": iteration,
                "episodes": episodes.state_dict(),
            },
        )

    try:
        t_collect = time.perf_counter()
        for data in _batches(collector, remaining, run_dir):
            t_update = time.perf_counter()
            collect_time = t_update - t_collect
            data = data.reshape(-1, data.shape[-1]).to(device)  # (envs, time), on the learner's device
            iteration += 1
            frames_done += data.numel()
            progress_frac = frames_done / cfg["total_frames"]
            lr = _linear(cfg["lr"], 0.0 if cfg["lr_anneal"] else None, progress_frac)
            for group in optimizer.param_groups:
                group["lr"] = lr
            ent = _linear(cfg["ent_coef"], cfg["ent_coef_final"], progress_frac)
            loss_module.entropy_coeff.fill_(ent)

            stats = _update(cfg, net, data, advantage, trunk, loss_module, optimizer, buffer, memory_prefix)
            if not in_process:
                collector.update_policy_weights_()
            update_time = time.perf_counter() - t_update
            done_eps = finished_episodes(data)
            episodes.add(frames_done, done_eps)
            row = {
                "iteration": iteration,
                "frames": frames_done,
                "fps": data.numel() / (collect_time + update_time),
                "episode_return": mean_or_nan(done_eps["episode_return"]),
                "episode_length": mean_or_nan(done_eps["episode_length"]),
                "success_rate": mean_or_nan(done_eps["episode_success"]),
                "episodes": done_eps["episode_return"].numel(),
                "lr": lr,
                "ent_coef": ent,
                "time_collect": collect_time,
                "time_update": update_time,
                **stats,
            }
            metrics.write(row)
            log_row(extra, row, frames_done)
            progress.update(row, data.numel())
            if iteration % cfg["checkpoint_every"] == 0:
                checkpoint()
            t_collect = time.perf_counter()
        checkpoint()
    finally:
        progress.close()
        metrics.close()
        close_loggers(extra)
        collector.shutdown()

    return write_summary(cfg, run_dir, frames_done, episodes)


def _batches(collector, remaining: int, run_dir):
    """The collector's batches; a Ray worker's death or error becomes one clear error that
    says the run's last checkpoint is intact (a resumed run goes on from it)."""
    if remaining <= 0:
        return
    try:
        yield from collector
    except Exception as err:
        if (failure := worker_failure(err)) is None:
            raise
        raise RuntimeError(f"{failure}; the last checkpoint in {run_dir} is intact: resume={run_dir}") from err


def make_ppo_loss(cfg: dict, net) -> tuple[ClipPPOLoss, TensorDictModuleBase]:
    """``ClipPPOLoss`` over the actor and critic heads, and the shared trunk to run before it.

    The actor and the critic share their trunk (the encoder, with the belief or the LSTM);
    as two separate operators each minibatch would run it forward and backward twice. Run
    once, before the loss, it gives the same gradients (the two losses' gradients add up in
    the trunk either way) for half the trunk's cost.
    """
    operator = net.operator
    loss_module = ClipPPOLoss(
        operator.get_policy_head(),
        operator.get_value_head(),
        clip_epsilon=cfg["clip_eps"],
        entropy_coeff=cfg["ent_coef"],
        critic_coeff=cfg["vf_coef"],
        loss_critic_type="l2",
        # minibatches of whole env sequences (LSTM-PPO, the ablations) hold few episodes
        # each: their advantages are normalised over the whole batch in _update instead
        normalize_advantage=not _sequence_minibatches(net),
    )
    return loss_module, operator.module[0]


def _memory_beliefs(net, data: TensorDictBase, prefix: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
    """The ablations: beliefs of the batch's steps and of their next observations, from the
    stored tokens (with gradients when enabled).

    The next observation of the batch's last step continues its episode, so it is appended
    to the sequence; inside the batch the next belief of a step is the following step's,
    except after an episode end, where the final observation's belief is approximated by
    the last step's (it only matters for the value bootstrap of time-outs).
    """
    tokens = torch.cat([data["token"], data["next", "token"][:, -1:]], 1)
    steps = torch.cat([data["episode_length"][..., 0], data["next", "episode_length"][:, -1:, 0]], 1)
    beliefs = net.memory.sequence_belief(tokens, steps, prefix)
    root = beliefs[:, :-1]
    following = beliefs[:, 1:]
    done = data["next", "done"][..., 0].clone()
    done[:, -1] = False
    nxt = torch.where(done.unsqueeze(-1), root, following)
    return root, nxt


def _sequence_minibatches(net) -> bool:
    """Whether PPO's minibatches are whole env sequences (a recurrent or trained memory)."""
    return bool(net.recurrent or net.memory is not None)


def _normalized(advantage: torch.Tensor) -> torch.Tensor:
    """Advantages scaled to zero mean and unit std over the whole batch.

    With minibatches of whole env sequences, one minibatch may hold the batch's only
    rewarded episode: normalising per minibatch would blow the others' noise up to the
    same scale as that signal.
    """
    return (advantage - advantage.mean()) / advantage.std().clamp_min(1e-8)


def _update(
    cfg, net, data: TensorDictBase, advantage, trunk, loss_module, optimizer, buffer, memory_prefix=None
) -> dict:
    """PPO epochs over one batch; returns the mean losses of the last epoch.

    Each minibatch runs the shared ``trunk`` once, then the loss over the heads (see
    :func:`make_ppo_loss`).
    """
    sums: dict[str, float] = {}
    count = 0
    params = net.trainable_parameters()
    memory = net.memory
    prefix = memory_prefix.get("tokens") if memory is not None else None
    for epoch in range(cfg["epochs"]):
        if memory is not None:
            with torch.no_grad():
                root, nxt = _memory_beliefs(net, data, prefix)
            data.set("belief", root)
            data.set(("next", "belief"), nxt)
        with torch.no_grad(), set_recurrent_mode(net.recurrent):
            advantage(data)
        if _sequence_minibatches(net):
            # whole env sequences per minibatch: the LSTM (or the LM) sees its episodes in order
            data.set("advantage", _normalized(data.get("advantage")))
            perm = torch.randperm(data.shape[0]).chunk(cfg["minibatches"])
            batches = ((data[idx], idx) for idx in perm)
        else:
            buffer.empty()
            buffer.extend(data.reshape(-1))
            batches = ((b, None) for b in buffer)
        last_epoch = epoch == cfg["epochs"] - 1
        for batch, idx in batches:
            if memory is not None:
                batch = batch.clone(False)
                root, _ = _memory_beliefs(net, batch, None if prefix is None else prefix[idx])
                batch.set("belief", root)  # with gradients into the trained memory
            with set_recurrent_mode(net.recurrent):
                out = loss_module(trunk(batch))  # the features, with gradients into the trunk
            loss = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, cfg["max_grad_norm"])
            optimizer.step()
            if last_epoch:
                count += 1
                for key in ("loss_objective", "loss_critic", "loss_entropy", "entropy", "kl_approx", "clip_fraction"):
                    if key in out.keys():
                        sums[key] = sums.get(key, 0.0) + float(out[key].detach().mean())
    if memory is not None:
        memory.refresh()
        keep = memory.window - 1
        seq = data["token"] if prefix is None else torch.cat([prefix, data["token"]], 1)
        memory_prefix["tokens"] = seq[:, -keep:].clone()
    return {k: v / max(count, 1) for k, v in sums.items()}
