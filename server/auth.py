"""Passwords (argon2 via pwdlib) and bearer tokens.

A token is ``dat_`` + 32 random bytes; only its SHA-256 is stored, so a leaked database does not
leak credentials. Browser sessions are the same kind of token, carried in an HttpOnly cookie.
"""

from __future__ import annotations

import hashlib
import secrets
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


def create_user(db: Session, username: str, role: Role, password: str | None = None) -> User:
    if password is not None and len(password) < MIN_PASSWORD_LENGTH:
        raise ValueError(f"password must be at least {MIN_PASSWORD_LENGTH} characters")
    user = User(username=username, role=role, password_hash=hash_password(password) if password else None)
    db.add(user)
    db.flush()
    return user
