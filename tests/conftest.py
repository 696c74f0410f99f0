import os
import sys
from pathlib import Path

# Tests run on CPU (CI has no GPU); keep XLA from grabbing every core for one small batch.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
