"""Bearer tokens and roles.

A token is ``secrets.token_urlsafe(32)`` (32 random bytes), shown once when created and stored
only as its SHA-256; a request's token is hashed and compared with :func:`hmac.compare_digest`.
Roles: ``viewer`` reads; ``scheduler`` admits, releases, resizes and reads; ``admin`` may do
everything (the grid's scenario too). The token's text is never logged: it is read from the
``Authorization`` header only, and no message here carries it.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from sqlalchemy import select
from sqlalchemy.orm import Session

from .db import TokenRow, utc_now

__all__ = [
    "ROLES",
    "TOKEN_CACHE_S",
    "Actor",
    "TokenCache",
    "create_token",
    "hash_token",
    "may",
    "verify_token",
]

#: The roles, each with what it may do.
ROLES: dict[str, frozenset[str]] = {
    "viewer": frozenset({"read"}),
    "scheduler": frozenset({"read", "schedule"}),
    "admin": frozenset({"read", "schedule", "admin"}),
}

#: Random bytes in a token.
TOKEN_BYTES = 32

#: How long a process trusts a token it found in the database without reading it again [s]:
#: a token row deleted from the database is still accepted for at most this long by a process
#: that checked it just before. Tokens not found are never kept (a new token works at once).
TOKEN_CACHE_S = 10.0

#: Tokens a process keeps at most (beyond it the oldest are forgotten first).
TOKEN_CACHE_SIZE = 1024


@dataclass(frozen=True)
class Actor:
    """Who asked: the token's name and role."""

    name: str
    role: str


def hash_token(token: str) -> str:
    """The SHA-256 hex digest of a token's text."""
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def may(role: str, right: str) -> bool:
    """Whether ``role`` has ``right`` (``read``, ``schedule`` or ``admin``)."""
    return right in ROLES.get(role, frozenset())


def create_token(session: Session, role: str, name: str | None = None) -> str:
    """Store a new token of ``role`` (its hash only) and return its text, the one time it is
    known.

    Raises
    ------
    ValueError
        For a role not in :data:`ROLES`.
    """
    if role not in ROLES:
        msg = f"unknown role {role!r}; expected one of {', '.join(ROLES)}"
        raise ValueError(msg)
    token = secrets.token_urlsafe(TOKEN_BYTES)
    row = TokenRow(name=name or role, role=role, sha256=hash_token(token), created_at=utc_now())
    session.add(row)
    session.flush()
    return token


def verify_token(session: Session, token: str) -> Actor | None:
    """The actor of a token, or None for a token not issued here."""
    digest = hash_token(token)
    row = session.execute(select(TokenRow).where(TokenRow.sha256 == digest)).scalar()
    if row is None or not hmac.compare_digest(row.sha256, digest):
        return None
    return Actor(row.name, row.role)


class TokenCache:
    """A process's tokens found recently (by their SHA-256, never their text), each trusted
    for ``ttl_s`` seconds after it was read from the database.

    Parameters
    ----------
    lookup : callable
        ``lookup(token) -> Actor | None``: the database's answer (:func:`verify_token` in a
        read session).
    ttl_s : float
        How long a token found is trusted without reading it again [s].
    clock : callable
        A monotonic clock [s] (:func:`time.monotonic`).
    """

    def __init__(
        self,
        lookup: Callable[[str], Actor | None],
        ttl_s: float = TOKEN_CACHE_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.lookup = lookup
        self.ttl_s = ttl_s
        self.clock = clock
        self._kept: dict[str, tuple[float, Actor]] = {}
        self._lock = threading.Lock()

    def kept(self, token: str) -> Actor | None:
        """The actor of ``token`` if it was read from the database less than ``ttl_s`` ago,
        else None (nothing is read)."""
        with self._lock:
            kept = self._kept.get(hash_token(token))
        if kept is not None and self.clock() < kept[0]:
            return kept[1]
        return None

    def actor(self, token: str) -> Actor | None:
        """The actor of ``token``, from what was kept if read less than ``ttl_s`` ago, else
        from the database (and kept if found)."""
        kept = self.kept(token)
        if kept is not None:
            return kept
        digest = hash_token(token)
        now = self.clock()
        actor = self.lookup(token)
        with self._lock:
            if actor is None:
                self._kept.pop(digest, None)
            else:
                self._kept[digest] = (now + self.ttl_s, actor)
                while len(self._kept) > TOKEN_CACHE_SIZE:
                    self._kept.pop(next(iter(self._kept)))
        return actor
