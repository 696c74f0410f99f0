import os
import shutil
import sys
import tempfile
from pathlib import Path

# Tests run on CPU (CI has no GPU); keep XLA from grabbing every core for one small batch.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
# Command-line tests in subprocesses share one compile cache for the session, never the user's.
_CACHE = None
if "SWINGJAX_COMPILE_CACHE" not in os.environ:
    _CACHE = tempfile.mkdtemp(prefix="swingjax-test-cache-")
    os.environ["SWINGJAX_COMPILE_CACHE"] = _CACHE
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def pytest_sessionfinish(session, exitstatus):
    if _CACHE is not None:
        shutil.rmtree(_CACHE, ignore_errors=True)
