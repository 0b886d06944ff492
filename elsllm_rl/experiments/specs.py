"""The paper's experiments as data: which agents on which tasks, with how many frames and
seeds at each budget, and the paper's own numbers they are set against."""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

__all__ = [
    "BUDGETS",
    "CONTROLS",
    "DERIVED",
    "EPOCH",
    "EXPERIMENTS",
    "LONG_TASKS",
    "MINIGRID",
    "OPT_IN",
    "PAPER_CLAIMS",
    "PAPER_TABLE1",
    "PAPER_TABLE2",
    "PROCGEN",
    "RANDOM_EPISODES",
    "RANDOM_SEED",
    "SMOKE",
    "SPLIT_AGENTS",
    "SPLIT_TASKS",
    "TABLE2_AGENTS",
    "Experiment",
    "by_task",
    "experiments_run",
    "seeds_for",
]

MINIGRID = ["DoorKey-5x5", "DoorKey-6x6", "Dynamic-Obstacles-Random-6x6", "FourRooms", "KeyCorridorS3R1",
            "RedBlueDoors-6x6", "Unlock"]
LONG_TASKS = {"FourRooms", "RedBlueDoors-6x6", "Unlock"}  # 2,000 PPO epochs in Figure 6, the others 1,000
PROCGEN = ["procgen:maze", "procgen:miner", "procgen:caveflyer", "procgen:dodgeball"]
EPOCH = 16 * 128  # frames of one PPO iteration ("epoch") at the paper's 16 envs x 128 steps
BUDGETS = ("smoke", "cpu", "paper")
#: the tiny, fast configuration of the smoke budget
SMOKE = ["lm=tiny", "window=16", "num_envs=2", "rollout_len=16", "minibatches=2", "epochs=1", "features=16",
         "dtqn_prefill=32", "dtqn_context=8", "dtqn_buffer=2048", "dtqn_batch=4", "dtqn_target_update_frames=64",
         "dtqn_updates_per_step=0.0625"]

#: the tasks where seeds split between solving and failing at the cpu budget, and the agents
#: whose cells there take 10 seeds (issue 46; the pre-training controls take ELSLLM's, issue 47)
SPLIT_TASKS = frozenset({"DoorKey-6x6", "KeyCorridorS3R1", "RedBlueDoors-6x6", "FourRooms"})
SPLIT_AGENTS = frozenset({"ppo", "lstm_ppo", "helm", "elsllm", "elsllm_random_lm", "elsllm_zero_belief"})
SPLIT_SEEDS = 10

#: frames per run: one number for every task, or a number per task
Frames = int | Mapping[str, int]


def by_task(envs: list[str], long: int, other: int) -> dict[str, int]:
    """``long`` frames on the long tasks (:data:`LONG_TASKS`), ``other`` on the rest.

    Examples:
        >>> by_task(["Unlock", "DoorKey-5x5"], long=600, other=300)
        {'Unlock': 600, 'DoorKey-5x5': 300}
    """
    return {env: long if env in LONG_TASKS else other for env in envs}


@dataclass
class Experiment:
    """A block of runs: ``envs x agents x seeds`` at the budget's frames.

    Attributes:
        name: the experiment's name (``--only``).
        title: the figure's title.
        envs: budget -> tasks.
        agents: the agents compared.
        frames: budget -> frames per run (one number, or one per task).
        overrides: train overrides of every run (``env_options={obs_mode: symbolic}``).
        scale: budget -> agent -> frame scale (DTQN's half budget on the CPU).
        threshold: the return of the results table's "frames to return" column.
        seeds: budget -> seeds of a cell (:func:`seeds_for`): at least
            :data:`~elsllm_rl.experiments.claims.MIN_SEEDS`, and enough for the exact test to
            reach Holm's strictest level over the claim's family
            (:func:`~elsllm_rl.experiments.claims.seeds_for_family`); 10 on the split tasks.
        family: the comparisons of the experiment's claim (Holm's family): each of the
            experiment's tasks times the agents ELSLLM is set against.
        split: the tasks whose cells of :data:`SPLIT_AGENTS` take :data:`SPLIT_SEEDS` seeds.
    """

    name: str
    title: str
    envs: dict[str, list[str]]
    agents: list[str]
    frames: dict[str, Frames]
    overrides: list[str] = field(default_factory=list)
    scale: dict[str, dict[str, float]] = field(default_factory=dict)
    threshold: float = 0.8
    seeds: dict[str, int] = field(default_factory=lambda: {"smoke": 1, "cpu": 5, "paper": 5})
    family: int | None = None
    split: frozenset[str] = frozenset()

    def family_size(self, budget: str) -> int:
        """The comparisons of the claim at ``budget``: ``family`` where given, else every task
        times every agent but ELSLLM."""
        return self.family or len(self.envs[budget]) * len([a for a in self.agents if a != "elsllm"])

    def frames_for(self, env: str, budget: str, agent: str | None = None) -> int:
        value = self.frames[budget]
        frames = int(value if isinstance(value, int) else value[env])
        return int(frames * self.scale.get(budget, {}).get(agent, 1.0))


_RGB_TASKS = ["DoorKey-5x5", "Unlock", "RedBlueDoors-6x6"]
#: tasks whose curves still rose at the end of their cpu-budget runs (issue 46), extended toward
#: the paper's budget until they plateau: FourRooms (no agent above 40% success at 600k frames)
#: to the paper's 4.1M (half of it until 2026-12-25, when PPO's six seeds still rose at 2,048,000,
#: mean late rise +0.037 against twice its standard error 0.027); and, doubled, the five where
#: a cell a verdict needs kept a seed that found the task late (a rise above 0.2, which no
#: number of added seeds undoes) or crept up on every seed at 300k / 600k
#: (docs/results/README.md, "More seeds at today's frames")
EXTENDED = {"FourRooms": 2000 * EPOCH, **{env: 600_000 for env in ("DoorKey-6x6", "Dynamic-Obstacles-Random-6x6",
                                                                     "KeyCorridorS3R1")},
            **{env: 1_200_000 for env in ("RedBlueDoors-6x6", "Unlock")}}
#: Figure 6's frames at the cpu budget (and those of the experiments set against its cells)
CPU_FRAMES = {**by_task(MINIGRID, 600_000, 300_000), **EXTENDED}
EXPERIMENTS = {
    "fig5": Experiment(
        "fig5", "Figure 5: RandomMaze", {"smoke": ["RandomMaze"], "cpu": ["RandomMaze"], "paper": ["RandomMaze"]},
        # cpu: doubled from 300k on 2026-12-23 (issue 46, item 4): ELSLLM's five seeds still rose
        # there (mean late rise +0.018), toward the paper's 2M
        ["ppo", "lstm_ppo", "elsllm"], {"smoke": 256, "cpu": 600_000, "paper": 2_000_000},
    ),
    "fig6": Experiment(
        "fig6", "Figure 6 and Table 1: seven MiniGrid tasks, symbolic view",
        {"smoke": ["Unlock"], "cpu": MINIGRID, "paper": MINIGRID},
        ["ppo", "lstm_ppo", "dtqn", "helm", "elsllm"],
        {"smoke": 640, "cpu": CPU_FRAMES,
         "paper": by_task(MINIGRID, 2000 * EPOCH, 1000 * EPOCH)},
        ["env_options={obs_mode: symbolic}"],
        # (smoke: 640 frames, so that an Unlock episode (288 steps at most) ends in each of the 2 envs)
        # DTQN's update (32 slices x 50 steps through its transformer) makes it ~8x slower a
        # frame than ELSLLM here: half the frames at the cpu budget, said in every table
        scale={"cpu": {"dtqn": 0.5}},
        # 7 x 4 = 28 comparisons: 5 against 5 (smallest p 2/252) cannot reach 0.05 / 28; 7 can
        seeds={"smoke": 1, "cpu": 7, "paper": 7}, split=SPLIT_TASKS,
    ),
    # not in the paper's list: its own observation (the RGB partial view, 56x56) on three of
    # Figure 6's tasks, where the perceptual encoder is weaker (issue 14); opt in with --only
    "fig6rgb": Experiment(
        "fig6rgb", "Figure 6 on the RGB partial view (three tasks)",
        {"smoke": ["Unlock"], "cpu": _RGB_TASKS, "paper": _RGB_TASKS},
        ["ppo", "helm", "elsllm"],
        {"smoke": 640, "cpu": by_task(_RGB_TASKS, 600_000, 300_000),
         "paper": by_task(_RGB_TASKS, 2000 * EPOCH, 1000 * EPOCH)},
        ["env_options={obs_mode: rgb}"],
    ),
    # not in the paper: what pre-training buys (issue 47). The two controls at ELSLLM's tuned
    # settings on Figure 6's tasks, frames and seeds; the report sets fig6's ELSLLM cells
    # against them (ELSLLM is not run twice). Opt in with --only
    "pretraining": Experiment(
        "pretraining", "What pre-training buys: ELSLLM against a random-weight LM and a zero belief",
        {"smoke": ["Unlock"], "cpu": MINIGRID, "paper": MINIGRID},
        ["elsllm_random_lm", "elsllm_zero_belief"],
        {"smoke": 640, "cpu": CPU_FRAMES,
         "paper": by_task(MINIGRID, 2000 * EPOCH, 1000 * EPOCH)},
        ["env_options={obs_mode: symbolic}"],
        # the seeds of ELSLLM's Figure 6 cells, which they are set against (7 tasks x 2 controls:
        # 14 comparisons, within what 7 seeds can call)
        seeds={"smoke": 1, "cpu": 7, "paper": 7}, family=14, split=SPLIT_TASKS,
    ),
    "pretrainingrgb": Experiment(
        "pretrainingrgb", "What pre-training buys on the RGB partial view (three tasks)",
        {"smoke": ["Unlock"], "cpu": _RGB_TASKS, "paper": _RGB_TASKS},
        ["elsllm_random_lm", "elsllm_zero_belief"],
        {"smoke": 640, "cpu": by_task(_RGB_TASKS, 600_000, 300_000),
         "paper": by_task(_RGB_TASKS, 2000 * EPOCH, 1000 * EPOCH)},
        ["env_options={obs_mode: rgb}"],
        family=6,  # 3 tasks x 2 controls
    ),
    "fig7": Experiment(
        "fig7", "Figure 7: Procgen (memory mode)", {"smoke": ["procgen:maze"], "cpu": PROCGEN, "paper": PROCGEN},
        ["ppo", "lstm_ppo", "helm", "elsllm"], {"smoke": 256, "cpu": 50_000, "paper": 25_000_000},
        # MiniGrid's 0.8 would be a twelfth of a level here: each of the four games pays 10 for
        # completing one, so 5 is completing it about half the time
        threshold=5.0,
        # at 0.2% of the paper's frames its verdict is inconclusive by budget alone (issue 46):
        # 3 seeds at the cpu budget; the paper's budget needs 6 for its 12 comparisons
        seeds={"smoke": 1, "cpu": 3, "paper": 6},
    ),
    "fig8": Experiment(
        "fig8", "Figure 8: the ablations on Unlock", {"smoke": ["Unlock"], "cpu": ["Unlock"], "paper": ["Unlock"]},
        ["elsllm", "elsllm_train_input", "elsllm_train_llm"], {"smoke": 640, "cpu": 400_000, "paper": 2000 * EPOCH},
        ["env_options={obs_mode: symbolic}"],
    ),
}
DERIVED = {"table1": "fig6", "table2": "fig6"}  # tables read the runs of a figure
#: opt-in experiments beyond the paper's claims, and the experiment whose ELSLLM cells each
#: is set against (``None``: its own)
OPT_IN = {"fig6rgb": None, "pretraining": "fig6", "pretrainingrgb": "fig6rgb"}
CONTROLS = ("elsllm_random_lm", "elsllm_zero_belief")  # the pre-training controls (issue 47)
PAPER_CLAIMS = ("fig5", "fig6", "table1", "fig7", "fig8", "table2")  # REPORT.md has a verdict for each, run or not
#: the paper's Table 1: DTQN's final return, mean and std over its seeds
PAPER_TABLE1 = {"DoorKey-5x5": (0.94, 0.0), "DoorKey-6x6": (0.31, 0.29), "Dynamic-Obstacles-Random-6x6": (0.94, 0.0),
                "FourRooms": (0.09, 0.02), "KeyCorridorS3R1": (0.0, 0.0), "RedBlueDoors-6x6": (0.0, 0.0),
                "Unlock": (0.64, 0.3)}
TABLE2_AGENTS = ["ppo", "lstm_ppo", "helm", "elsllm"]
#: the paper's Table 2: the critic's value MSE on Unlock
PAPER_TABLE2 = {"ppo": 0.0207, "lstm_ppo": 0.1686, "helm": 0.0098, "elsllm": 0.0004}
#: episodes of the uniform-random policy per Procgen task (16 envs, 6 each at the cpu budget)
RANDOM_EPISODES = {"smoke": 2, "cpu": 96, "paper": 96}
RANDOM_SEED = 1_000_000  # evaluation's seed: levels apart from every training seed's


def experiments_run(only: list[str]) -> list[str]:
    """The experiments whose runs ``only`` reads, sorted: a table stands for its figure.

    Examples:
        >>> experiments_run(["table1", "fig6", "fig5"])
        ['fig5', 'fig6']
    """
    return sorted({DERIVED.get(n, n) for n in only})


def seeds_for(budget: str, experiment: str, env: str, agent: str) -> list[int]:
    """The seeds of a cell: the experiment's count at ``budget``, :data:`SPLIT_SEEDS` for
    the agents of :data:`SPLIT_AGENTS` on the experiment's split tasks (Figure 6's
    :data:`SPLIT_TASKS`: seeds split between solving and failing there, issue 46).

    Examples:
        >>> len(seeds_for("cpu", "fig6", "Unlock", "ppo")), len(seeds_for("cpu", "fig6", "FourRooms", "ppo"))
        (7, 10)
        >>> len(seeds_for("cpu", "fig8", "Unlock", "elsllm")), seeds_for("smoke", "fig6", "FourRooms", "ppo")
        (5, [0])
    """
    count = EXPERIMENTS[experiment].seeds[budget]
    if budget != "smoke" and env in EXPERIMENTS[experiment].split and agent in SPLIT_AGENTS:
        count = max(count, SPLIT_SEEDS)
    return list(range(count))


def task_seeds(budget: str, experiment: str, env: str) -> int:
    """The most seeds any of the experiment's agents has on ``env`` (:func:`seeds_for`).

    Examples:
        >>> task_seeds("cpu", "fig6", "FourRooms"), task_seeds("cpu", "fig6", "Unlock")
        (10, 7)
    """
    return max(len(seeds_for(budget, experiment, env, a)) for a in EXPERIMENTS[experiment].agents)
