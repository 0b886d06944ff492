"""A part of the paper's grid: the agents, tasks and seeds ``recipes/reproduce.py`` runs.

``--agents``, ``--tasks`` and ``--seeds`` narrow the runs an experiment still has to do to
the cells named, so that one cell can be completed (a fifth seed of ELSLLM on RandomMaze)
without the rest of the plan, and without matching run-directory names by hand. A
selection changes which runs start, never what a run is: each keeps its planned frames,
settings and directory, and the report still reads every run there.
"""
from __future__ import annotations

from dataclasses import dataclass

from elsllm_rl.experiments.specs import EXPERIMENTS, experiments_run
from elsllm_rl.run.run_dir import path_safe

__all__ = ["Selection"]


def _names(text: str | None) -> tuple[str, ...]:
    return tuple(s.strip() for s in (text or "").split(",") if s.strip())


def _seeds(text: str | None) -> tuple[int, ...]:
    seeds: list[int] = []
    for part in _names(text):
        low, _, high = part.partition("-")
        try:
            first, last = int(low), int(high or low)
        except ValueError:
            raise ValueError(f"seeds are whole numbers or ranges such as 3-6, got {part!r}") from None
        if first < 0 or last < first:
            raise ValueError(f"a seed range runs from a seed of 0 or more up, got {part!r}")
        seeds += range(first, last + 1)
    return tuple(sorted(set(seeds)))


@dataclass(frozen=True)
class Selection:
    """The cells of the grid to run; an empty field keeps every value of it.

    Attributes:
        agents: agent names (``elsllm``, ``lstm_ppo``, ...).
        tasks: task names as the experiments spell them (``RandomMaze``,
            ``DoorKey-6x6``, ``procgen:maze``; the run directory's ``procgen-maze`` too).
        seeds: seed numbers.

    Examples:
        >>> sel = Selection.parse(agents="elsllm,lstm_ppo", tasks="RandomMaze", seeds="3-4")
        >>> sel.seeds
        (3, 4)
        >>> sel.keeps("elsllm", "RandomMaze", 4), sel.keeps("ppo", "RandomMaze", 4)
        (True, False)
        >>> str(sel)
        '--agents elsllm,lstm_ppo --tasks RandomMaze --seeds 3,4'
        >>> bool(Selection())
        False
    """

    agents: tuple[str, ...] = ()
    tasks: tuple[str, ...] = ()
    seeds: tuple[int, ...] = ()

    @classmethod
    def parse(cls, agents: str | None = None, tasks: str | None = None, seeds: str | None = None) -> Selection:
        """A selection from comma-separated lists (seeds may hold ranges: ``0,3-6``).

        Raises:
            ValueError: a seed that is not a whole number of 0 or more, or an empty range.
        """
        return cls(_names(agents), tuple(path_safe(t) for t in _names(tasks)), _seeds(seeds))

    def __bool__(self) -> bool:
        return bool(self.agents or self.tasks or self.seeds)

    def __str__(self) -> str:
        parts = [("--agents", ",".join(self.agents)), ("--tasks", ",".join(self.tasks)),
                 ("--seeds", ",".join(map(str, self.seeds)))]
        return " ".join(f"{flag} {value}" for flag, value in parts if value) or "every cell"

    def keeps(self, agent: str, env: str, seed: int) -> bool:
        """Whether the run of ``agent`` on ``env`` with ``seed`` is in the selection."""
        return ((not self.agents or agent in self.agents) and (not self.tasks or path_safe(env) in self.tasks)
                and (not self.seeds or seed in self.seeds))

    def check(self, budget: str, only: list[str]) -> None:
        """Checks every name against the experiments ``only`` names at ``budget``.

        Raises:
            ValueError: an agent or a task that none of those experiments runs, with the
                ones they do.
        """
        names = experiments_run(only)
        agents = sorted({a for n in names for a in EXPERIMENTS[n].agents})
        tasks = sorted({path_safe(e) for n in names for e in EXPERIMENTS[n].envs[budget]})
        for kind, given, known in (("agent", self.agents, agents), ("task", self.tasks, tasks)):
            unknown = [g for g in given if g not in known]
            if unknown:
                raise ValueError(f"no experiment of {', '.join(sorted(names))} at the {budget} budget runs the "
                                 f"{kind}(s) {', '.join(unknown)}; they run: {', '.join(known)}")
