"""Makes the synthetic pings (``sonar_synthetic.py``, beside this file) importable, and puts
the repository root first on ``sys.path`` (as ``python -m pytest`` does) so that a bare
``pytest`` run never takes ``tests/services`` (no ``__init__.py``) for the ``services``
package."""

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
for p in (str(HERE), str(HERE.parents[2])):
    if p not in sys.path:
        sys.path.insert(0, p)
