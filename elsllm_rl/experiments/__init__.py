"""The experiments: the paper's as data (specs), their plan and dry run, the one job pool,
studies and the tuning sweep, the verdict rules (claims) and REPORT.md."""
from __future__ import annotations

from elsllm_rl.experiments.jobs import Job, run_jobs
from elsllm_rl.experiments.specs import EXPERIMENTS, Experiment

__all__ = ["EXPERIMENTS", "Experiment", "Job", "run_jobs"]
