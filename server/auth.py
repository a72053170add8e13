"""Passwords (argon2 via pwdlib) and bearer tokens.

A token is ``dat_`` + 32 random bytes; only its SHA-256 is stored, so a leaked database does not
leak credentials. Browser sessions are the same kind of token, carried in an HttpOnly cookie.
"""

from __future__ import annotations

import asyncio
import hashlib
import os
import secrets
import threading
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from datetime import timedelta

from pwdlib import PasswordHash
from sqlalchemy import select
from sqlalchemy.orm import Session

from server.models import AuthToken, Role, TokenKind, User, utcnow

TOKEN_PREFIX = "dat_"
MIN_PASSWORD_LENGTH = 8
_hasher = PasswordHash.recommended()


def hash_password(password: str) -> str:
    return _hasher.hash(password)


def verify_password(password: str, password_hash: str | None) -> bool:
    if not password_hash:
        return False
    try:
        return _hasher.verify(password, password_hash)
    except Exception:
        return False


def _digest(secret: str) -> str:
    return hashlib.sha256(secret.encode()).hexdigest()


def issue_token(
    db: Session, user: User, kind: TokenKind, *, name: str = "", ttl: timedelta | None = None
) -> tuple[AuthToken, str]:
    """Create a token for ``user``; return the row and the secret (shown once, never stored)."""
    secret = TOKEN_PREFIX + secrets.token_urlsafe(32)
    row = AuthToken(
        user=user,
        kind=kind,
        name=name,
        secret_sha256=_digest(secret),
        expires_at=(utcnow() + ttl) if ttl else None,
    )
    db.add(row)
    db.flush()
    return row, secret


def user_for_token(db: Session, secret: str, kind: TokenKind | None = None) -> User | None:
    if not secret.startswith(TOKEN_PREFIX):
        return None
    row = db.execute(select(AuthToken).where(AuthToken.secret_sha256 == _digest(secret))).scalar_one_or_none()
    if row is None or row.revoked_at is not None or (kind is not None and row.kind != kind):
        return None
    expires = row.expires_at
    if expires is not None and expires <= utcnow():
        return None
    if not row.user.is_active:
        return None
    now = utcnow()
    last = row.last_used_at
    if last is None or now - last > timedelta(minutes=1):  # avoid a write on every request
        row.last_used_at = now
        db.commit()
    return row.user


def revoke_token(db: Session, secret: str) -> None:
    row = db.execute(select(AuthToken).where(AuthToken.secret_sha256 == _digest(secret))).scalar_one_or_none()
    if row is not None and row.revoked_at is None:
        row.revoked_at = utcnow()


def authenticate(db: Session, username: str, password: str) -> User | None:
    user = db.execute(select(User).where(User.username == username)).scalar_one_or_none()
    if user is None:
        verify_password(password, _DUMMY_HASH)  # same work either way: no user enumeration by timing
        return None
    if not user.is_active or not verify_password(password, user.password_hash):
        return None
    return user


_DUMMY_HASH = hash_password("not-a-real-password")


# The most common passwords of published breach corpora (NIST SP 800-63B asks to refuse them),
# the ones of at least MIN_PASSWORD_LENGTH characters; plus the patterns checked in password_problem.
COMMON_PASSWORDS = frozenset(
    """
password password1 password12 password123 password1234 passw0rd p@ssw0rd p@ssword pa55word pa$$word
12345678 123456789 1234567890 0123456789 12341234 11111111 00000000 88888888 87654321 987654321
123123123 12344321 11223344 1q2w3e4r 1q2w3e4r5t 1qaz2wsx qwertyui qwertyuiop qwerty123 qwerty12
qwerty1234 asdfghjk asdfghjkl zxcvbnm1 zxcvbnma iloveyou iloveyou1 sunshine princess football
baseball superman batman123 starwars whatever trustno1 letmein1 letmein123 welcome1 welcome123
computer internet michelle jennifer corvette mercedes ferrari1 charlie1 master123 dragon123
monkey123 abc12345 abcd1234 abcdefgh 1234abcd a1b2c3d4 qazwsxedc q1w2e3r4 q1w2e3r4t5 zaq12wsx
changeme changeme1 default1 secret123 admin123 administrator adminadmin root1234 test1234 testtest
testing1 demo1234 guest123 user1234 login123 hello123 freedom1 shadow12 football1 basketball
chocolate butterfly jordan23 liverpool arsenal1 chelsea1 barcelona manchester pokemon1 naruto123
minecraft fortnite 666666666 7777777 77777777 99999999 12121212 69696969 11112222 13579246
""".split()
)


_SEQUENCES = ("01234567890123456789", "abcdefghijklmnopqrstuvwxyz", "qwertyuiopasdfghjklzxcvbnm")


def password_problem(password: str, username: str = "") -> str | None:
    """Why a new password is too easy to guess, or None when it is acceptable."""
    if len(password) < MIN_PASSWORD_LENGTH:
        return f"The password must be at least {MIN_PASSWORD_LENGTH} characters"
    low = password.lower()
    if low in COMMON_PASSWORDS:
        return "This password is one of the most common ones; choose another"
    if len(set(low)) <= 2:
        return "The password repeats one or two characters; choose another"
    if any(low in seq or low in seq[::-1] for seq in _SEQUENCES):
        return "The password is a simple sequence; choose another"
    if username and len(username) >= 3 and username.lower() in low and len(low) - len(username) < 4:
        return "The password must not be your user name"
    return None


class WeakPassword(ValueError):
    pass


def create_user(db: Session, username: str, role: Role, password: str | None = None) -> User:
    if password is not None and (problem := password_problem(password, username)):
        raise WeakPassword(problem)
    user = User(username=username, role=role, password_hash=hash_password(password) if password else None)
    db.add(user)
    db.flush()
    return user


def revoke_all_tokens(db: Session, user: User) -> int:
    """Every session and API token of ``user`` (after a password reset: whoever had them is out)."""
    now = utcnow()
    n = 0
    for row in user.tokens:
        if row.revoked_at is None:
            row.revoked_at = now
            n += 1
    return n


# Hashing runs on threads of its own, at most half the cores: a login flood queues here, not in
# the pool that serves every other request (and never on the event loop).
_hash_pool = ThreadPoolExecutor(max_workers=max(1, min(4, (os.cpu_count() or 2) // 2)), thread_name_prefix="hash")


async def verify_password_async(password: str, password_hash: str | None) -> bool:
    loop = asyncio.get_running_loop()
    return await loop.run_in_executor(_hash_pool, verify_password, password, password_hash or _DUMMY_HASH)


class LoginThrottle:
    """Failed logins per account and per address within a window; past the limit, each further try
    waits twice as long as the one before (up to the window), answered 429 with Retry-After.

    In memory, per API process (the embedded setup runs one): enough to turn 50 guesses in 15 s into
    a handful, without a shared store.
    """

    def __init__(self) -> None:
        self._failures: dict[str, deque[float]] = {}
        self._lock = threading.Lock()

    def _recent(self, key: str, now: float, window: float) -> deque[float]:
        q = self._failures.setdefault(key, deque())
        while q and now - q[0] > window:
            q.popleft()
        return q

    def retry_after(self, keys: list[tuple[str, int]], window: float, now: float | None = None) -> float:
        """Seconds to wait before another try is heard (0: go ahead). ``keys``: (key, limit) pairs."""
        now = time.monotonic() if now is None else now
        wait = 0.0
        with self._lock:
            for key, limit in keys:
                q = self._recent(key, now, window)
                if len(q) >= limit:
                    backoff = min(window, 2.0 ** (len(q) - limit + 1))
                    wait = max(wait, q[-1] + backoff - now)
            if len(self._failures) > 100_000:  # bounded memory under a spray of names
                self._failures = {k: v for k, v in self._failures.items() if v and now - v[-1] <= window}
        return max(0.0, wait)

    def failed(self, keys: list[str], now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        with self._lock:
            for key in keys:
                self._failures.setdefault(key, deque()).append(now)

    def succeeded(self, key: str) -> None:
        with self._lock:
            self._failures.pop(key, None)

    def clear(self) -> None:
        with self._lock:
            self._failures.clear()


login_throttle = LoginThrottle()
