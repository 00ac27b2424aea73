"""Who may do what on the bus: Zenoh user/password credentials and the router's access
control, derived from the services' declared ports (issue 22).

With ``[stack] auth = true`` every process of a stack authenticates to the router with its
own user (the service's name) and password (Zenoh's ``transport/auth/usrpwd``), and the
router filters every message it receives (Zenoh's ``access_control``, default deny,
ingress): a service may publish only its declared ``outputs`` (its own ``health/<name>``
among them), subscribe to its ``inputs``, answer the queryables it ``serves`` and query
those it ``calls`` (``common.service`` ports; so only the executor and the webui may query
``vehicle/command``, only the webui ``executor/command``). What the router forwards to a
session (egress) is not filtered: a subscriber gets what it was allowed to subscribe to.
The ``operator`` user (``asv status``, ``asv topic echo|list|hz`` on an authenticated
stack) may only subscribe. A client with no or wrong credentials is refused at connection.

:func:`ensure_credentials` writes one ``<user>.password`` per user (random, 0600, kept
once made) and the router's ``dictionary.txt`` (``user:password`` lines, 0600) into the
stack's credentials folder; :func:`access_control` builds the router's rules;
:func:`read_password` refuses a password file others may read.

Source: Zenoh 1.x manual, "Access Control" and "User-Password authentication".
"""

from __future__ import annotations

import os
import secrets
import stat
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from common.config import ConfigError
from common.fileio import atomic_write_text

OPERATOR = "operator"
"""The read-only user of the command-line tools on an authenticated stack."""
DICTIONARY = "dictionary.txt"

# declared port kind -> the Zenoh message kinds a session sends for it (ingress at the router)
_KINDS = {
    "outputs": ["put", "delete"],
    "inputs": ["declare_subscriber"],
    "serves": ["declare_queryable", "reply"],
    "calls": ["query"],
}
_EGRESS = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
]


def password_path(folder: str | Path, user: str) -> Path:
    return Path(folder) / f"{user}.password"


def read_password(path: str | Path) -> str:
    """The password in ``path`` (one line); ConfigError when the file is missing, empty, or
    readable by its group or others (a secret: ``chmod 600``)."""
    p = Path(path)
    try:
        st = p.stat()
        text = p.read_text().strip()
    except OSError as e:
        raise ConfigError(f"password file {p}: {e.strerror or e}") from e
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise ConfigError(
            f"password file {p} is readable by others (mode {stat.S_IMODE(st.st_mode):o}); "
            "chmod 600 it"
        )
    if not text or ":" in text or "\n" in text:
        raise ConfigError(f"password file {p}: one line without ':' expected")
    return text


def ensure_credentials(folder: str | Path, users: Iterable[str]) -> dict[str, Path]:
    """A password file per user in ``folder`` (made 0700; a new random password for a user
    without one, an existing one kept) and the router's dictionary of them all; returns
    user → password file."""
    d = Path(folder)
    d.mkdir(parents=True, exist_ok=True)
    os.chmod(d, 0o700)
    files: dict[str, Path] = {}
    for user in sorted(set(users)):
        if not user or any(c in user for c in ":\n "):
            raise ConfigError(f"user name {user!r} may not be empty or hold ':' or spaces")
        p = password_path(d, user)
        if not p.exists():
            atomic_write_text(p, secrets.token_urlsafe(24) + "\n", mode=0o600)
        files[user] = p
    lines = [f"{u}:{read_password(p)}" for u, p in files.items()]
    atomic_write_text(d / DICTIONARY, "\n".join(lines) + "\n", mode=0o600)
    return files


Ports = Mapping[str, Iterable[str]]
"""A process's declared ports: kind ("outputs", "inputs", "serves", "calls") → keys."""


def access_control(vehicle: str, ports: Mapping[str, Ports]) -> dict[str, Any]:
    """Zenoh's ``access_control`` config for ``vehicle``: for each user (a process; its
    declared ports ``{"outputs": [keys], "inputs": ..., "serves": ..., "calls": ...}``, keys
    under ``asv/<vehicle>/``) the ingress it may send, plus :data:`OPERATOR` (subscribe
    only); egress allowed to every user; everything else denied."""
    rules: list[dict[str, Any]] = [
        {
            "id": "egress",
            "permission": "allow",
            "flows": ["egress"],
            "messages": _EGRESS,
            "key_exprs": ["**"],
        },
        {
            "id": f"{OPERATOR}-in",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": ["declare_subscriber"],
            "key_exprs": [f"asv/{vehicle}/**"],
        },
    ]
    subjects = [{"id": OPERATOR, "usernames": [OPERATOR]}]
    policies = [{"rules": ["egress", f"{OPERATOR}-in"], "subjects": [OPERATOR]}]
    for user, p in sorted(ports.items()):
        ids = ["egress"]
        for kind, messages in _KINDS.items():
            keys = sorted({f"asv/{vehicle}/{k}" for k in p.get(kind, ())})
            if keys:
                rid = f"{user}-{kind}"
                rules.append(
                    {
                        "id": rid,
                        "permission": "allow",
                        "flows": ["ingress"],
                        "messages": messages,
                        "key_exprs": keys,
                    }
                )
                ids.append(rid)
        subjects.append({"id": user, "usernames": [user]})
        policies.append({"rules": ids, "subjects": [user]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }
