"""What the belief knows: the simulator's latent state, feature sets and linear probes of it."""
from __future__ import annotations
