"""A run's Zenoh credentials on disk: one random password per identity (``access.grants``).

``<dir>/users.txt`` is the router's dictionary (``user:password`` per line), and
``<dir>/<user>.json`` the login of one process (``{"user": ..., "password": ...}``), which the
launcher hands to that process (``--credentials``) and a process started by hand reads the
same way. The directory is 0700 and every file 0600: only the run's owner can read them.
"""

from __future__ import annotations

import json
import secrets
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from usar_swarm.base import atomic

DIR_NAME = "credentials"  # in the run folder
USERS_FILE = "users.txt"


class CredentialsError(ValueError):
    """A credentials file that is missing or malformed; the message names file and key."""


@dataclass(frozen=True)
class Login:
    """One identity's user name and password (``transport/auth/usrpwd``)."""

    user: str
    password: str


def login_path(cred_dir: Path, user: str) -> Path:
    return cred_dir / f"{user}.json"


def users_path(cred_dir: Path) -> Path:
    return cred_dir / USERS_FILE


def write_credentials(cred_dir: Path, users: Iterable[str]) -> dict[str, Login]:
    """Fresh random passwords for ``users``: the router's dictionary and one login file each
    (files of an earlier run in ``cred_dir`` are replaced)."""
    cred_dir.mkdir(parents=True, exist_ok=True)
    cred_dir.chmod(0o700)
    logins = {u: Login(user=u, password=secrets.token_urlsafe(24)) for u in users}
    for login in logins.values():
        text = json.dumps({"user": login.user, "password": login.password}) + "\n"
        atomic.write_text(login_path(cred_dir, login.user), text, mode=0o600)
    lines = "".join(f"{lg.user}:{lg.password}\n" for lg in logins.values())
    atomic.write_text(users_path(cred_dir), lines, mode=0o600)
    return logins


def read_login(path: Path) -> Login:
    """The login in ``path``; ``CredentialsError`` naming the file and key if it is unusable."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise CredentialsError(f"{path}: cannot read credentials: {exc.strerror}") from exc
    except ValueError as exc:
        raise CredentialsError(f"{path}: not a JSON credentials file: {exc}") from exc
    if not isinstance(data, dict):
        raise CredentialsError(f"{path}: expected a map with user and password")
    for key in ("user", "password"):
        if not isinstance(data.get(key), str) or not data[key]:
            raise CredentialsError(f"{path}: {key}: missing or not a non-empty string")
    return Login(user=data["user"], password=data["password"])


def require_users_file(cred_dir: Path) -> Path:
    path = users_path(cred_dir)
    if not path.is_file():
        raise CredentialsError(f"{path}: no user dictionary (write_credentials makes one)")
    return path
