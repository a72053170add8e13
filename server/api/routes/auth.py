"""Login, logout, who am I, and one's own API tokens."""

from __future__ import annotations

from datetime import timedelta

from fastapi import APIRouter, HTTPException, Request, Response, status
from sqlalchemy import select
from starlette.concurrency import run_in_threadpool

from server.api.deps import SESSION_COOKIE, CurrentUser, SessionDep, SettingsDep
from server.api.schemas import LoginIn, TokenCreate, TokenIssued, TokenOut, UserOut
from server.auth import issue_token, login_throttle, revoke_token, verify_password_async
from server.models import AuthToken, TokenKind, User, utcnow

router = APIRouter(prefix="/api/auth", tags=["auth"])


def _find_user(db, username: str) -> User | None:
    user = db.execute(select(User).where(User.username == username)).scalar_one_or_none()
    db.commit()  # hand the connection back while the password is hashed
    return user


def _start_session(db, user: User, ttl: timedelta) -> str:
    _, secret = issue_token(db, user, TokenKind.session, name="browser", ttl=ttl)
    db.commit()
    return secret


@router.post("/login", response_model=UserOut, responses={429: {"description": "Too many failed logins"}})
async def login(body: LoginIn, request: Request, response: Response, db: SessionDep, settings: SettingsDep) -> UserOut:
    """Password login; failures are throttled per account and per address (429 with Retry-After).

    Hashing runs on threads of its own and the database on the thread pool: a flood of logins
    never holds the event loop or the other requests.
    """
    account = f"user:{body.username.lower()}"
    address = f"addr:{request.client.host if request.client else '?'}"
    keys = [(account, settings.login_max_failures_per_account), (address, settings.login_max_failures_per_address)]
    wait = login_throttle.retry_after(keys, settings.login_window_s)
    if wait > 0:
        raise HTTPException(
            status.HTTP_429_TOO_MANY_REQUESTS,
            f"Too many failed logins; try again in {int(wait) + 1} s",
            headers={"Retry-After": str(int(wait) + 1)},
        )
    user = await run_in_threadpool(_find_user, db, body.username)
    ok = await verify_password_async(body.password, user.password_hash if user is not None else None)
    if user is None or not user.is_active or not ok:
        login_throttle.failed([account, address])
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "Wrong username or password")
    login_throttle.succeeded(account)
    ttl = timedelta(hours=settings.session_hours)
    secret = await run_in_threadpool(_start_session, db, user, ttl)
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
