"""The operator token: who may send commands from the dashboard (issue 20).

A random token (``secrets.token_urlsafe``, 32 bytes of entropy) is created at the webui's
first start in its state directory, written atomically with mode 0600 (the temporary file
is 0600 from the start, so it is never readable by another user), and printed once. It is
sent by the page as the ``X-ASV-Token`` header, never as a cookie, so another site's page
cannot make a field laptop's browser send it. A token file readable by the group or others
is refused (as ssh refuses a private key), so is an empty or malformed one.
"""

from __future__ import annotations

import hmac
import secrets
import stat
from dataclasses import dataclass
from pathlib import Path

from common.fileio import atomic_write_text

TOKEN_FILE = "operator-token"
HEADER = "X-ASV-Token"
MIN_LEN = 16
"""Shortest token accepted from a file (characters)."""


class TokenError(RuntimeError):
    """The token file cannot be used (the message says why and what to do)."""


@dataclass(frozen=True)
class OperatorToken:
    """The token and where it lives; ``created`` is True when this call made it."""

    value: str
    path: Path
    created: bool

    def check(self, given: str | None) -> bool:
        """True when ``given`` is the token (constant-time comparison)."""
        if not given:
            return False
        return hmac.compare_digest(given.encode("utf-8"), self.value.encode("utf-8"))


def load_or_create(path: Path) -> OperatorToken:
    """The token in ``path``, created (mode 0600, atomically) when the file does not exist.

    Raises :class:`TokenError` when the file is readable by group or others, empty, shorter
    than :data:`MIN_LEN` characters or has whitespace inside, or cannot be read or written.
    """
    path = Path(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        value = secrets.token_urlsafe(32)
        try:
            path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
            atomic_write_text(path, value + "\n", mode=0o600)
        except OSError as e:
            raise TokenError(f"cannot create the operator token {path}: {e}") from e
        return OperatorToken(value, path, created=True)
    except OSError as e:
        raise TokenError(f"cannot read the operator token {path}: {e}") from e
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise TokenError(
            f"the operator token {path} is accessible by others (mode "
            f"{stat.S_IMODE(st.st_mode):04o}); run chmod 600 {path}"
        )
    try:
        value = path.read_text(encoding="utf-8").strip()
    except (OSError, UnicodeDecodeError) as e:
        raise TokenError(f"cannot read the operator token {path}: {e}") from e
    if len(value) < MIN_LEN or any(c.isspace() for c in value):
        raise TokenError(
            f"the operator token {path} is malformed (want one word of at least {MIN_LEN} "
            f"characters); delete it to have a new one made"
        )
    return OperatorToken(value, path, created=False)
