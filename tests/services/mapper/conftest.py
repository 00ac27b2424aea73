"""Makes the test-side geometry (``mapper_geometry.py``, beside this file) importable."""

import sys
from pathlib import Path

HERE = str(Path(__file__).resolve().parent)
if HERE not in sys.path:
    sys.path.insert(0, HERE)
