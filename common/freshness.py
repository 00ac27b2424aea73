"""Freshness of commands: a replayed or delayed command is refused (issue 22).

Every message carries ``stamp``, the sender's clock time when it was made (DESIGN "Bus";
all processes of a stack share one clock, ``common.clock``). A command to the boat
(``vehicle/command``, ``executor/command``) is acted on only when its stamp is within
``max_age_s`` clock seconds of the receiver's clock, before or after it: a recorded command
played back later (or one with ``stamp = 0``) is refused with the reason. This is not
authentication (the router's access control is), only a bound on how old an order may be.
"""

from __future__ import annotations

import math


def stale_command(stamp: float, now: float, max_age_s: float) -> str | None:
    """Why a command stamped ``stamp`` is refused at clock ``now`` (s), or None when it is
    fresh: ``|now - stamp| <= max_age_s``."""
    if not math.isfinite(stamp) or stamp <= 0:
        return f"command refused: its stamp {stamp!r} is not a clock time (a replay?)"
    age = now - stamp
    if age > max_age_s:
        return (
            f"command refused: stamped {age:.1f} s ago, older than {max_age_s:g} s "
            "(a replay or a stalled link?)"
        )
    if age < -max_age_s:
        return (
            f"command refused: stamped {-age:.1f} s in the future, more than {max_age_s:g} s "
            "(the sender's clock is off)"
        )
    return None
