"""``python -m elsllm_rl.training key=value ...``: train one run (see :mod:`elsllm_rl.training.cli`)."""
from __future__ import annotations

import sys

from elsllm_rl.training.cli import main

sys.exit(main(sys.argv[1:], prog="python -m elsllm_rl.training"))
