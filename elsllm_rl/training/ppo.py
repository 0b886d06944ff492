"""The PPO loop shared by every PPO agent: TorchRL collector, GAE, ClipPPOLoss, minibatch epochs."""
from __future__ import annotations

import logging
import time
from types import SimpleNamespace

import torch
from tensordict import TensorDictBase
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.modules import set_recurrent_mode
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from elsllm_rl.agents import get_agent, make_agent_env
from elsllm_rl.agents.actor_critic import ActorCritic
from elsllm_rl.device import resolve_device
from elsllm_rl.run import EpisodeLog, RunDir, finished_episodes
from elsllm_rl.run.checkpoint import set_rng_states
from elsllm_rl.run.metrics import mean_or_nan
from elsllm_rl.training.collectors import make_collector, worker_failure
from elsllm_rl.training.threads import default_threads

__all__ = ["make_ppo_loss", "span_minibatches", "train_ppo"]

logger = logging.getLogger(__name__)

def _linear(start: float, end: float | None, progress: float) -> float:
    return start if end is None else start + (end - start) * min(max(progress, 0.0), 1.0)


def train_ppo(cfg: dict) -> dict:
    """Trains ``cfg["agent"]`` on ``cfg["env"]`` with PPO; returns the summary.

    Writes the run's files (:class:`~elsllm_rl.run.RunDir`): ``metrics.csv`` (one row per
    iteration), ``checkpoint.pt`` (every ``checkpoint_every`` iterations and at the end),
    ``config.json``, ``summary.json`` (the final-window figures) and ``curves.png``.
    ``cfg["resume"]`` names a run directory to continue from its checkpoint. The agent's
    own learning (a belief trained in the policy) enters through its
    :class:`~elsllm_rl.agents.PPOHooks`.
    """
    run = RunDir.of(cfg)
    state = run.prepare(cfg)

    workers = int(cfg["num_workers"])
    # the main process gets the cores the workers leave (it runs the updates)
    torch.set_num_threads(int(cfg.get("threads") or default_threads(workers)))
    torch.manual_seed(cfg["seed"])
    agent = get_agent(cfg["agent"])
    envs_per_worker = cfg["num_envs"] // workers
    frames_per_batch = cfg["num_envs"] * cfg["rollout_len"]
    start_iteration = 0 if state is None else state["iteration"]
    frames_done = 0 if state is None else state["frames"]
    # a resumed run reseeds its envs, so it does not replay the episodes it already saw
    env_seed = cfg["seed"] * 1000 + start_iteration

    device = resolve_device(cfg["device"])
    env = make_agent_env(cfg, envs_per_worker, env_seed)
    net = agent.build(env, SimpleNamespace(**cfg)).to(device)
    optimizer = torch.optim.AdamW(net.trainable_parameters(), lr=cfg["lr"], weight_decay=cfg["weight_decay"],
                                  eps=cfg["adam_eps"])
    loss_module = make_ppo_loss(cfg, net)
    loss_module.to(device)  # its coefficient buffers beside the parameters
    advantage = GAE(
        gamma=cfg["gamma"], lmbda=cfg["gae_lambda"], value_network=net.critic, average_gae=False,
        deactivate_vmap=net.recurrent,
    ).to(device)
    episodes = EpisodeLog()
    if state is not None:
        net.load_state_dict(state)
        optimizer.load_state_dict(state["optimizer"])
        episodes.load_state_dict(state["episodes"])
        set_rng_states(state["rng"])
        logger.info("resumed %s at %d frames (iteration %d)", run.path, frames_done, start_iteration)

    remaining = max(cfg["total_frames"] - frames_done, 0)
    in_process = workers == 1 and cfg["collector"] == "local"
    if not in_process:
        env.close()  # each worker builds its own env batch and frozen LM
    collector = make_collector(cfg, env if in_process else None, net.policy, net.collect_module, remaining, env_seed,
                               device)
    run.start(cfg)
    recorder = run.recorder(cfg, frames_done, start_iteration if state else None,
                            {"ret": "episode_return", "succ": "success_rate"})
    minibatch = frames_per_batch // cfg["minibatches"]
    buffer = ReplayBuffer(
        storage=LazyTensorStorage(frames_per_batch, device=device), sampler=SamplerWithoutReplacement(),
        batch_size=minibatch,
    )
    iteration = start_iteration

    def checkpoint():
        run.save_checkpoint({**net.state_dict(), "optimizer": optimizer.state_dict(), "config": cfg,
                             "frames": frames_done, "iteration": iteration, "episodes": episodes.state_dict()})

    try:
        t_collect = time.perf_counter()
        for data in _batches(collector, remaining, run.path):
            t_update = time.perf_counter()
            collect_time = t_update - t_collect
            data = data.reshape(-1, data.shape[-1]).to(device)  # (envs, time), on the learner's device
            if net.critic_in_collection:
                # the collector ran the whole operator (a critic with its own LSTM) and recorded
                # V(s_t); GAE recomputes it, and stacks root and next entries that must match
                data = data.exclude("state_value")
            iteration += 1
            frames_done += data.numel()
            progress_frac = frames_done / cfg["total_frames"]
            lr = _linear(cfg["lr"], 0.0 if cfg["lr_anneal"] else None, progress_frac)
            for group in optimizer.param_groups:
                group["lr"] = lr
            ent = _linear(cfg["ent_coef"], cfg["ent_coef_final"], progress_frac)
            loss_module.entropy_coeff.fill_(ent)

            stats = _update(cfg, net, data, advantage, loss_module, optimizer, buffer)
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
            recorder.write(row, data.numel())
            if iteration % cfg["checkpoint_every"] == 0:
                checkpoint()
            t_collect = time.perf_counter()
        checkpoint()
    finally:
        recorder.close()
        collector.shutdown()

    return run.finish(cfg, frames_done, episodes)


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


def make_ppo_loss(cfg: dict, net: ActorCritic) -> ClipPPOLoss:
    """``ClipPPOLoss`` over the actor and critic heads; ``net.trunk`` runs before it.

    The actor and the critic share their trunk (the encoder, with the belief or the LSTM);
    as two separate operators each minibatch would run it forward and backward twice. Run
    once, before the loss, it gives the same gradients (the two losses' gradients add up in
    the trunk either way) for half the trunk's cost.
    """
    operator = net.operator
    return ClipPPOLoss(
        operator.get_policy_head(),
        operator.get_value_head(),
        clip_epsilon=cfg["clip_eps"],
        entropy_coeff=cfg["ent_coef"],
        critic_coeff=cfg["vf_coef"],
        loss_critic_type="l2",
        normalize_advantage=advantage_norm(cfg, net) == "minibatch",
    )


def advantage_norm(cfg: dict, net: ActorCritic) -> str:
    """Where advantages are normalised: ``"batch"``, ``"minibatch"`` or ``"none"``.

    ``advantage_norm: auto`` picks per minibatch, except where minibatches are whole env
    sequences (LSTM-PPO, the ablations): those hold few episodes each, so the whole batch
    (see :func:`_normalized`).

    Examples:
        >>> from elsllm_rl.agents.actor_critic import ActorCritic
        >>> lstm = ActorCritic(None, None, None, None, recurrent=True)
        >>> advantage_norm({"advantage_norm": "auto"}, lstm), advantage_norm({"advantage_norm": "minibatch"}, lstm)
        ('batch', 'minibatch')
    """
    mode = cfg["advantage_norm"]
    if mode == "auto":
        return "batch" if net.sequence_minibatches else "minibatch"
    return mode


def _normalized(advantage: torch.Tensor) -> torch.Tensor:
    """Advantages scaled to zero mean and unit std over the whole batch.

    With minibatches of whole env sequences, one minibatch may hold the batch's only
    rewarded episode: normalising per minibatch would blow the others' noise up to the
    same scale as that signal.
    """
    return (advantage - advantage.mean()) / advantage.std().clamp_min(1e-8)


def span_minibatches(data: TensorDictBase, minibatches: int) -> list[TensorDictBase]:
    """SB3-contrib RecurrentPPO's minibatches: contiguous spans of the env-major batch.

    The ``(envs, time)`` batch is flattened env after env, rolled by a random offset and cut
    into ``minibatches`` contiguous spans (SB3's ``RecurrentRolloutBuffer.get``: envs in a fixed
    order, a span holding the tail of one env's sequence and the head of the next). Each span
    is returned as one ``(1, span)`` row whose ``is_init`` is also set where an env's sequence
    begins, so the LSTM's recurrent pass splits there and starts each piece from the stored
    state at its first step, as SB3 starts each padded sequence from its stored state. The
    rows are copies: ``data``'s own ``is_init`` is left as it is.

    Args:
        data: the batch, shape ``(envs, time)``, with ``is_init`` of shape ``(envs, time, 1)``.
        minibatches: how many spans (the batch's size must divide by it).

    Returns:
        ``minibatches`` tensordicts of shape ``(1, envs * time // minibatches)``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> data = TensorDict({"step": torch.arange(8).view(2, 4, 1),
        ...                    "is_init": torch.zeros(2, 4, 1, dtype=torch.bool)}, [2, 4])
        >>> spans = span_minibatches(data, 2)
        >>> [tuple(s.shape) for s in spans]
        [(1, 4), (1, 4)]
        >>> sorted(torch.cat([s["step"].flatten() for s in spans]).tolist())
        [0, 1, 2, 3, 4, 5, 6, 7]
    """
    envs, steps = data.shape
    total = envs * steps
    if total % minibatches:
        raise ValueError(f"minibatch_cut=spans: the batch's {total} steps do not divide into {minibatches} "
                         "minibatches")
    flat = data.reshape(-1)
    order = torch.arange(total).roll(-int(torch.randint(total, ())))
    spans = []
    for index in order.chunk(minibatches):
        span = flat[index]
        span.set("is_init", span.get("is_init") | (index % steps == 0).view(-1, 1))
        spans.append(span.unsqueeze(0))
    return spans


def _minibatches(cfg, net: ActorCritic, data: TensorDictBase, buffer):
    """One epoch's ``(minibatch, env rows)`` pairs: single steps drawn without replacement, or,
    where the agent needs sequences, whole env sequences (rows ``index``) or SB3's spans
    (:func:`span_minibatches`; no rows: ``None``)."""
    if not net.sequence_minibatches:
        buffer.empty()
        buffer.extend(data.reshape(-1))
        return ((b, None) for b in buffer)
    if cfg["minibatch_cut"] == "spans":
        return ((span, None) for span in span_minibatches(data, cfg["minibatches"]))
    # whole env sequences per minibatch: the LSTM (or the LM) sees its episodes in order
    return ((data[idx], idx) for idx in torch.randperm(data.shape[0]).chunk(cfg["minibatches"]))


def _update(cfg, net: ActorCritic, data: TensorDictBase, advantage, loss_module, optimizer, buffer) -> dict:
    """PPO epochs over one batch; returns the mean losses of the last epoch.

    Each minibatch runs the shared ``net.trunk`` once, then the loss over the heads (see
    :func:`make_ppo_loss`); the agent's hooks run before each epoch's GAE, before each
    minibatch's loss and after the epochs. GAE runs before every epoch with the current
    critic, or before the first alone (``gae_per_epoch: false``); advantages are normalised
    where :func:`advantage_norm` says.
    """
    sums: dict[str, float] = {}
    count = 0
    params = net.trainable_parameters()
    hooks = net.hooks
    over_batch = advantage_norm(cfg, net) == "batch"
    for epoch in range(cfg["epochs"]):
        hooks.before_epoch(data)
        if epoch == 0 or cfg["gae_per_epoch"]:
            with torch.no_grad(), set_recurrent_mode(net.recurrent):
                advantage(data)
            if over_batch:
                data.set("advantage", _normalized(data.get("advantage")))
        last_epoch = epoch == cfg["epochs"] - 1
        for batch, idx in _minibatches(cfg, net, data, buffer):
            batch = hooks.before_minibatch(batch, idx)
            with set_recurrent_mode(net.recurrent):
                out = loss_module(net.trunk(batch))  # the features, with gradients into the trunk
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
    hooks.after_update(data)
    return {k: v / max(count, 1) for k, v in sums.items()}
