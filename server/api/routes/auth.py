"""Login, logout, who am I, and one's own API tokens."""

from __future__ import annotations

from datetime import timedelta

from fastapi import APIRouter, HTTPException, Request, Response, status
from sqlalchemy import select

from server.api.deps import SESSION_COOKIE, CurrentUser, SessionDep, SettingsDep
from server.api.schemas import LoginIn, TokenCreate, TokenIssued, TokenOut, UserOut
from server.auth import authenticate, issue_token, revoke_token
from server.models import AuthToken, TokenKind, utcnow

router = APIRouter(prefix="/api/auth", tags=["auth"])


@router.post("/login", response_model=UserOut)
def login(body: LoginIn, response: Response, db: SessionDep, settings: SettingsDep) -> UserOut:
    user = authenticate(db, body.username, body.password)
    if user is None:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "Wrong username or password")
    ttl = timedelta(hours=settings.session_hours)
    _, secret = issue_token(db, user, TokenKind.session, name="browser", ttl=ttl)
    db.commit()
    response.set_cookie(
        SESSION_COOKIE,
        secret,
        max_age=int(ttl.total_seconds()),
        httponly=True,
        secure=settings.cookie_secure,
        samesite="lax",
        path="/",
    )
    return UserOut.model_validate(user)


@router.post("/logout", status_code=status.HTTP_204_NO_CONTENT)
def logout(request: Request, response: Response, user: CurrentUser, db: SessionDep) -> None:
    cookie = request.cookies.get(SESSION_COOKIE)
    if cookie:
        revoke_token(db, cookie)
        db.commit()
    response.delete_cookie(SESSION_COOKIE, path="/")


@router.get("/me", response_model=UserOut)
def me(user: CurrentUser) -> UserOut:
    return UserOut.model_validate(user)


@router.get("/tokens", response_model=list[TokenOut])
def list_my_tokens(user: CurrentUser, db: SessionDep) -> list[AuthToken]:
    q = select(AuthToken).where(AuthToken.user_id == user.id, AuthToken.kind == TokenKind.api)
    return list(db.execute(q.order_by(AuthToken.id)).scalars())


@router.post("/tokens", response_model=TokenIssued, status_code=status.HTTP_201_CREATED)
def create_my_token(body: TokenCreate, user: CurrentUser, db: SessionDep) -> TokenIssued:
    row, secret = issue_token(db, user, TokenKind.api, name=body.name)
    db.commit()
    return TokenIssued(**TokenOut.model_validate(row).model_dump(), token=secret)


@router.delete("/tokens/{token_id}", status_code=status.HTTP_204_NO_CONTENT)
def revoke_my_token(token_id: int, user: CurrentUser, db: SessionDep) -> None:
    row = db.get(AuthToken, token_id)
    if row is None or row.user_id != user.id or row.kind != TokenKind.api:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"No token {token_id} of yours")
    row.revoked_at = row.revoked_at or utcnow()
    db.commit()
