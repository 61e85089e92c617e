"""Shared test settings: a headless matplotlib and one hypothesis profile for the suite."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")
# the trained-network cache of the suite lives in the temp folder, not in the user's ~/.cache
# (shared by the xdist workers: its writes are atomic)
import tempfile  # noqa: E402

os.environ.setdefault("FITSMC_CACHE_DIR", os.path.join(tempfile.gettempdir(), f"fitsmc-test-cache-{os.getuid()}"))

from hypothesis import settings  # noqa: E402

# derandomized (reproducible in CI) and no deadline (the first call of a kernel JIT-compiles)
settings.register_profile("fitsmc", derandomize=True, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "fitsmc"))

# the suite's own runs compile in one process (tests/test_jit_parallel.py sets the mode it tests):
# a compile child per cold run would compete with the other xdist worker for the two cores
os.environ.setdefault("FITSMC_JIT_PARALLEL", "0")
