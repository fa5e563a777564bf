"""Test-suite configuration: strict float64 JAX, set once here (never at import time)."""

import os
from pathlib import Path

# Before JAX initialises its backend: four CPU devices, as the CLI makes on a 2-core machine, so
# that four chains run in parallel (pmap) as they do for a user; vectorized over fewer devices
# the same fit compiled 2-3 times slower (36 s against 17 s for the seed cohort's model)
os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=4")
os.environ.setdefault("MPLBACKEND", "Agg")
# The CLI's persistent compilation cache stays off: tests compile afresh and write nothing to ~
os.environ.setdefault("ROWBAYES_COMPILE_CACHE", "off")

import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")

DATA_DIR = Path(__file__).parent / "data"


@pytest.fixture
def data_dir() -> Path:
    """Small real and synthetic data files shipped with the tests."""
    return DATA_DIR


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_code():
    """Drop JAX's compiled executables after each test module. One process compiles thousands
    of XLA kernels over the suite, and each keeps memory mappings of its JIT code; without
    this the suite ran into the kernel's map limit (vm.max_map_count = 65530: LLVM "Cannot
    allocate memory", then "Failed to materialize symbols") on a 2-core CI machine."""
    yield
    jax.clear_caches()


# Files that take minutes on 2 cores (longest first, measured in CI runs), so that pytest-xdist's
# two workers (whole files each, `--dist loadfile`) finish together instead of one of them
# running a long last file alone: the alphabetical order put test_study.py and the seat-race
# files last.
_LONG_FILES = (  # by their time in a full run (2026-12-18, fourth session), longest first
    "test_infer.py",
    "test_demo_wheel.py",
    "test_notebooks.py",
    "test_sim.py",
    "test_boats.py",
    "test_calibration.py",
    "test_design_sbc.py",
    "test_reliability.py",
    "test_readme.py",
    "test_seatrace.py",
    "test_infer_config.py",
    "test_study.py",
    "test_seatrace_joint.py",
    "test_pipeline.py",
    "test_nuts.py",
    "test_figures.py",
    "test_design.py",
    "test_report.py",
    "test_features.py",
    "test_seatrace_plan.py",
    "test_posterior.py",
    "test_lineup.py",
    "test_cli.py",
    "test_data.py",
    "test_segment.py",
)


def pytest_collection_modifyitems(config, items):
    """The long files first; a stable sort keeps every file's tests together and in order."""
    rank = {name: i for i, name in enumerate(_LONG_FILES)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))
