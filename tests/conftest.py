"""Test-suite configuration: strict float64 JAX, set once here (never at import time)."""

import os
from pathlib import Path

# Before JAX initialises its backend: two CPU devices so parallel-chain code paths run.
os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
os.environ.setdefault("MPLBACKEND", "Agg")

import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")

DATA_DIR = Path(__file__).parent / "data"


@pytest.fixture
def data_dir() -> Path:
    """Small real and synthetic data files shipped with the tests."""
    return DATA_DIR
