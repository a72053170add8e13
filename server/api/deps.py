"""Injected dependencies: the database session and the current user, with role checks."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, HTTPException, Request, status
from sqlalchemy.orm import Session

from server.auth import user_for_token
from server.db import get_sessionmaker
from server.models import ROLE_RANK, Role, TokenKind, User
from server.settings import Settings, get_settings

SESSION_COOKIE = "demoat_session"
# Cookie-authenticated requests that change state must carry this header. Browsers do not let
# another site set custom headers without a CORS preflight (which we never grant): CSRF defence.
CSRF_HEADER = "X-DemoAT-CSRF"
SAFE_METHODS = {"GET", "HEAD", "OPTIONS"}


def get_db() -> Iterator[Session]:
    db = get_sessionmaker()()
    try:
        yield db
    finally:
        db.close()


SessionDep = Annotated[Session, Depends(get_db)]
SettingsDep = Annotated[Settings, Depends(get_settings)]


def _unauthorized(detail: str) -> HTTPException:
    return HTTPException(status.HTTP_401_UNAUTHORIZED, detail, headers={"WWW-Authenticate": "Bearer"})


def get_current_user(request: Request, db: SessionDep) -> User:
    header = request.headers.get("authorization", "")
    if header:
        scheme, _, secret = header.partition(" ")
        if scheme.lower() != "bearer" or not secret:
            raise _unauthorized("Authorization header must be 'Bearer <token>'")
        user = user_for_token(db, secret.strip(), TokenKind.api)
        if user is None:
            raise _unauthorized("The API token is invalid, expired or revoked")
        return user
    cookie = request.cookies.get(SESSION_COOKIE)
    if cookie:
        user = user_for_token(db, cookie, TokenKind.session)
        if user is None:
            raise _unauthorized("Your session has expired; log in again")
        if request.method not in SAFE_METHODS and not request.headers.get(CSRF_HEADER):
            raise HTTPException(status.HTTP_403_FORBIDDEN, f"Missing {CSRF_HEADER} header")
        return user
    raise _unauthorized("Log in or send an API token (Authorization: Bearer ...)")


CurrentUser = Annotated[User, Depends(get_current_user)]


def cookie_user(cookie: str | None) -> User | None:
    """The user of a session cookie, detached from its database session, for routes outside the
    dependency system (guarded pages, the 3D view's websocket)."""
    if not cookie:
        return None
    with get_sessionmaker()() as db:
        user = user_for_token(db, cookie, TokenKind.session)
        if user is not None:
            db.expunge(user)
        return user


def require_role(role: Role):
    def check(user: CurrentUser) -> User:
        if ROLE_RANK[user.role] < ROLE_RANK[role]:
            raise HTTPException(status.HTTP_403_FORBIDDEN, f"This needs the {role.value} role")
        return user

    return check


AnnotatorUser = Annotated[User, Depends(require_role(Role.annotator))]
AdminUser = Annotated[User, Depends(require_role(Role.admin))]
