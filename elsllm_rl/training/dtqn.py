"""DTQN's loop: epsilon-greedy collection, a replay buffer of trajectory slices, Q-learning.

It trains the agents whose ``loop`` is ``"dqn"`` (DTQN): the agent brings its acting
policy, its epsilon schedule and its loss (:class:`~elsllm_rl.agents.dtqn.DTQNAgent`).
"""
from __future__ import annotations

import logging
import math
import time
from types import SimpleNamespace

import torch
from torchrl.collectors import Collector
from torchrl.objectives import HardUpdate

from elsllm_rl.agents import get_agent, make_agent_env
from elsllm_rl.device import collector_devices, resolve_device
from elsllm_rl.run import EpisodeLog, RunDir, finished_episodes, run_episodes
from elsllm_rl.run.checkpoint import set_rng_states
from elsllm_rl.run.metrics import mean_or_nan
from elsllm_rl.training.slice_replay import load_replay, make_slice_buffer, replay_state, sample_slices
from elsllm_rl.training.threads import default_threads

__all__ = ["exploration_frames", "planned_updates", "target_update_interval", "train_dtqn"]

logger = logging.getLogger(__name__)

#: what the replay buffer keeps of each step (the CatFrames context is rebuilt from slices)
_STORED = ("observation", "action", "episode_step", ("collector", "traj_ids"),
           ("next", "observation"), ("next", "reward"), ("next", "terminated"), ("next", "done"))


def planned_updates(cfg: dict) -> int:
    """Gradient updates a DTQN run of ``cfg`` makes: one per ``1 / dtqn_updates_per_step``
    frames after the random prefill.

    Examples:
        >>> planned_updates({"total_frames": 100_000, "dtqn_prefill": 10_000, "dtqn_updates_per_step": 0.0625})
        5625
    """
    return int(max(cfg["total_frames"] - cfg["dtqn_prefill"], 0) * cfg["dtqn_updates_per_step"])


def target_update_interval(cfg: dict) -> int:
    """Gradient updates between target-network copies: ``dtqn_target_update_frames`` env
    frames (DTQN's paper counts 10k env steps) at ``dtqn_updates_per_step`` updates a frame.

    Examples:
        >>> target_update_interval({"dtqn_target_update_frames": 10_000, "dtqn_updates_per_step": 0.0625})
        625
        >>> target_update_interval({"dtqn_target_update_frames": 10_000, "dtqn_updates_per_step": 1.0})
        10000
    """
    return max(1, round(cfg["dtqn_target_update_frames"] * cfg["dtqn_updates_per_step"]))


def exploration_frames(frames_before: int, frames_after: int, prefill: int) -> int:
    """Frames of ``(frames_before, frames_after]`` past the random prefill: the steps that
    advance epsilon's schedule (the prefill's actions are random whatever epsilon is).

    Examples:
        >>> exploration_frames(0, 512, 1000), exploration_frames(768, 1280, 1000), exploration_frames(2000, 2512, 1000)
        (0, 280, 512)
    """
    return max(frames_after - max(frames_before, prefill), 0)


#: the greedy evaluation env's seed offset: levels apart from every training env's
EVAL_SEED = 2_000_000


class Evaluation:
    """DTQN's evaluation (kevslinger/DTQN@9f8d72b ``run.py``, ``evaluate``): ``dtqn_eval_episodes``
    greedy episodes (``get_action(epsilon=0.0)``) on an env of their own, called every
    ``dtqn_eval_every`` frames by the loop. Its env is seeded ``EVAL_SEED + seed`` and built
    again on resume, so a resumed run's later evaluations play other levels than an
    uninterrupted run's would.

    Args:
        cfg: the run's config.
        policy: the acting policy (greedy under ``ExplorationType.DETERMINISTIC``).
        device: the policy's device (the env stays on the CPU).
    """

    def __init__(self, cfg: dict, policy, device: torch.device):
        self.env = make_agent_env(cfg, 1, EVAL_SEED + int(cfg["seed"]))
        self.episodes = int(cfg["dtqn_eval_episodes"])
        self.policy = policy if device.type == "cpu" else (lambda td: policy(td.to(device)).to("cpu"))

    def __call__(self) -> dict[str, torch.Tensor]:
        """Return, length and success of each greedy episode."""
        return run_episodes(self.env, self.policy, self.episodes, greedy=True)


def train_dtqn(cfg: dict) -> dict:
    """Trains ``cfg["agent"]`` (DTQN) on ``cfg["env"]``; writes the same run files as the PPO agents.

    Defaults follow DTQN's paper and code (``dtqn_*`` keys of train.yaml): context 50,
    2 layers, 8 heads, d_model 128, Adam 3e-4, 32 slices a batch, a 500k-step buffer, a
    hard target update every 10k env frames, epsilon 1.0 -> 0.1 over the first 10% of the
    frames that follow the 50k random steps, one update per environment step, gradient clip 1.0.
    Targets are Double Q-learning's (``dtqn_double_q=true``): with the plain
    ``max_a Q_target`` the sparse-reward MiniGrid runs of ``docs/results`` overestimated
    every value and never learned.
    The replay buffer is checkpointed with the run (its filled steps, about 100 MB at 300k
    MiniGrid steps), so a resumed run samples from everything it had collected; a checkpoint
    written before the buffer was kept resumes with an empty one, refilled without a second
    random prefill.
    """
    run = RunDir.of(cfg)
    state = run.prepare(cfg)
    torch.set_num_threads(int(cfg.get("threads") or default_threads()))
    torch.manual_seed(cfg["seed"])
    interval = target_update_interval(cfg)
    if (updates := planned_updates(cfg)) < interval:
        logger.warning(
            "dtqn_target_update_frames=%d is %d updates (at dtqn_updates_per_step=%g), but this run makes only %d "
            "after its prefill: the target network is never refreshed",
            cfg["dtqn_target_update_frames"], interval, cfg["dtqn_updates_per_step"], updates,
        )

    start_iteration = 0 if state is None else state["iteration"]
    frames_done = 0 if state is None else state["frames"]
    env = make_agent_env(cfg, cfg["num_envs"], cfg["seed"] * 1000 + start_iteration)
    device = resolve_device(cfg["device"])
    agent = get_agent(cfg["agent"]).build(env, SimpleNamespace(**cfg))
    loss_module = agent.loss
    target_updater = HardUpdate(loss_module, value_network_update_interval=interval)
    params = agent.trainable_parameters()
    optimizer = torch.optim.Adam(params, lr=cfg["dtqn_lr"])
    episodes, evaluations = EpisodeLog(), EpisodeLog()
    if state is not None:
        agent.load_state_dict(state)
        optimizer.load_state_dict(state["optimizer"])
        episodes.load_state_dict(state["episodes"])
        if "evaluations" in state:
            evaluations.load_state_dict(state["evaluations"])
        set_rng_states(state["rng"])
    buffer = make_slice_buffer(cfg["dtqn_buffer"], cfg["dtqn_context"], cfg["dtqn_batch"])
    traj_offset = 0  # added to the collector's trajectory ids, which restart at 0 on resume
    if state is not None:
        if "replay" in state:
            traj_offset = load_replay(buffer, state["replay"])
        else:
            logger.warning("this checkpoint predates the kept replay buffer: the run resumes with an empty one")

    agent.set_exploration(exploration_frames(0, frames_done, cfg["dtqn_prefill"]))
    frames_per_batch = cfg["num_envs"] * cfg["rollout_len"]
    if frames_per_batch * cfg["checkpoint_every"] < 1000:
        logger.warning(
            "checkpoint_every=%d iterations of %d frames writes the replay buffer every %d frames: set "
            "checkpoint_every higher (every 5000 frames is checkpoint_every=%d)", cfg["checkpoint_every"],
            frames_per_batch, frames_per_batch * cfg["checkpoint_every"], -(-5000 // frames_per_batch),
        )
    remaining = max(cfg["total_frames"] - frames_done, 0)
    prefill = max(cfg["dtqn_prefill"] - frames_done, 0)
    collector = Collector(
        env, agent.policy, frames_per_batch=frames_per_batch, total_frames=remaining or frames_per_batch,
        init_random_frames=prefill, auto_register_policy_transforms=False, **collector_devices(device),
    )
    run.start(cfg)
    recorder = run.recorder(cfg, frames_done, start_iteration if state else None,
                            {"ret": "episode_return", "eps": "epsilon"})
    iteration = start_iteration
    updates_done = 0 if state is None else state.get("updates", 0)

    eval_every = int(cfg.get("dtqn_eval_every") or 0)
    evaluate = Evaluation(cfg, agent.policy, device) if eval_every else None

    def checkpoint():
        run.save_checkpoint({
            **agent.state_dict(), "optimizer": optimizer.state_dict(), "config": cfg,
            "frames": frames_done, "iteration": iteration, "episodes": episodes.state_dict(), "updates": updates_done,
            "replay": replay_state(buffer), "evaluations": evaluations.state_dict(),
        })

    try:
        t_collect = time.perf_counter()
        for data in (collector if remaining > 0 else []):
            t_update = time.perf_counter()
            collect_time = t_update - t_collect
            iteration += 1
            frames_done += data.numel()
            flat = data.reshape(-1)
            flat.set("episode_step", flat.get("episode_length").reshape(-1))  # the slice sampler's step key
            flat.set(("collector", "traj_ids"), flat.get(("collector", "traj_ids")) + traj_offset)
            buffer.extend(flat.select(*_STORED))
            # the frames of this batch acted at the epsilon set before it; the next batch acts at this one
            agent.set_exploration(exploration_frames(0, frames_done, cfg["dtqn_prefill"]))
            losses, q_means = [], []
            if frames_done >= cfg["dtqn_prefill"]:
                for _ in range(int(data.numel() * cfg["dtqn_updates_per_step"])):
                    out = loss_module(sample_slices(buffer).to(device))
                    optimizer.zero_grad(set_to_none=True)
                    out["loss"].backward()
                    torch.nn.utils.clip_grad_norm_(params, cfg["dtqn_grad_clip"])
                    optimizer.step()
                    target_updater.step()
                    updates_done += 1
                    losses.append(float(out["loss"].detach()))
                    q_means.append(float(out["q_mean"]))
            collector.update_policy_weights_()
            update_time = time.perf_counter() - t_update
            done_eps = finished_episodes(data)
            episodes.add(frames_done, done_eps)
            greedy = {}
            if evaluate is not None and frames_done // eval_every > (frames_done - data.numel()) // eval_every:
                played = evaluate()
                evaluations.add(frames_done, played)
                greedy = {"eval_return": mean_or_nan(played["episode_return"]),
                          "eval_episode_length": mean_or_nan(played["episode_length"]),
                          "eval_success_rate": mean_or_nan(played["episode_success"])}
            row = {
                "iteration": iteration,
                "frames": frames_done,
                "fps": data.numel() / (collect_time + update_time),
                "episode_return": mean_or_nan(done_eps["episode_return"]),
                "episode_length": mean_or_nan(done_eps["episode_length"]),
                "success_rate": mean_or_nan(done_eps["episode_success"]),
                "episodes": done_eps["episode_return"].numel(),
                "loss_objective": sum(losses) / len(losses) if losses else math.nan,
                "q_mean": sum(q_means) / len(q_means) if q_means else math.nan,
                "lr": cfg["dtqn_lr"],
                "epsilon": float(agent.exploration.eps),
                "time_collect": collect_time,
                "time_update": update_time,
                **greedy,
            }
            recorder.write(row, data.numel())
            if iteration % cfg["checkpoint_every"] == 0:
                checkpoint()
            t_collect = time.perf_counter()
        checkpoint()
    finally:
        recorder.close()
        collector.shutdown()
    # the greedy evaluations of the last final_window frames (final_eval_return: what Table 1 reads)
    final = evaluations.final(frames_done, cfg["final_window"]) if eval_every else {}
    extra = {f"final_eval_{k.removeprefix('final_')}": v for k, v in final.items()}
    return run.finish(cfg, frames_done, episodes, extra)
