"""``make test-stress``: run a command (the test suite) beside a CPU burner on every core.

    python tests/stress.py [--burners N] -- COMMAND ...

Starts N busy-looping processes (default: one per core, the same priority as the
command), runs COMMAND, stops the burners, prints the wall time and exits with
COMMAND's exit code. The burners die with this process (PR_SET_PDEATHSIG), so an
interrupted run leaves none behind. A suite that passes here gives the same verdict on a
busy machine: its waits are on events, and its closed loops run at time scales the
machine keeps up with.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common.supervisor import die_with_parent  # noqa: E402

BURN = "while True:\n    pass\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--burners", type=int, default=os.cpu_count() or 2)
    ap.add_argument("command", nargs=argparse.REMAINDER)
    args = ap.parse_args(argv)
    cmd = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not cmd:
        ap.error("give the command to run after --")
    burners = [
        subprocess.Popen([sys.executable, "-c", BURN], preexec_fn=die_with_parent)
        for _ in range(args.burners)
    ]
    print(f"stress: {len(burners)} CPU burners on {os.cpu_count()} cores", file=sys.stderr)
    t0 = time.monotonic()
    try:
        rc = subprocess.call(cmd)
    finally:
        for b in burners:
            b.kill()
        for b in burners:
            b.wait()
    print(f"stress: exit {rc} after {time.monotonic() - t0:.0f} s wall", file=sys.stderr)
    return rc


if __name__ == "__main__":
    sys.exit(main())
