"""Shared test settings: hypothesis profiles and dtype helpers."""

import os

import torch
from hypothesis import HealthCheck, settings

# "ci" is the default: enough examples to find edge cases, no per-example deadline (the first
# call of a torch kernel is slow). "thorough" for local deep runs: HYPOTHESIS_PROFILE=thorough.
settings.register_profile(
    "ci",
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,
)
settings.register_profile(
    "thorough", max_examples=1000, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

torch.set_num_threads(max(1, min(2, torch.get_num_threads())))
