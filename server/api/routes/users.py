"""User management, for admins: accounts, roles, password resets, and their credentials."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, status
from pydantic import BaseModel
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from server.api.deps import AdminUser, SessionDep
from server.api.schemas import Page, TokenCreate, TokenIssued, TokenOut, UserCreate, UserOut, UserUpdate
from server.auth import WeakPassword, create_user, hash_password, issue_token, password_problem, revoke_all_tokens
from server.models import AuthToken, Role, TokenKind, User, utcnow

router = APIRouter(prefix="/api/users", tags=["users"])


def _user_or_404(db: Session, user_id: int) -> User:
    user = db.get(User, user_id)
    if user is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"No user {user_id}")
    return user


class UserListed(UserOut):
    api_tokens: int = 0  # unrevoked, unexpired API tokens
    sessions: int = 0  # unrevoked, unexpired browser sessions


class TokensRevoked(BaseModel):
    revoked: int


def _live_credentials(db: Session, user_ids: list[int]) -> dict[tuple[int, TokenKind], int]:
    now = utcnow()
    live = (AuthToken.revoked_at.is_(None)) & (AuthToken.expires_at.is_(None) | (AuthToken.expires_at > now))
    q = (
        select(AuthToken.user_id, AuthToken.kind, func.count(AuthToken.id))
        .where(AuthToken.user_id.in_(user_ids), live)
        .group_by(AuthToken.user_id, AuthToken.kind)
    )
    return {(uid, kind): n for uid, kind, n in db.execute(q)}


@router.get("", response_model=Page[UserListed])
def list_users(admin: AdminUser, db: SessionDep, limit: int = 100, offset: int = 0) -> dict:
    limit = max(1, min(limit, 500))
    offset = max(0, offset)
    total = db.scalar(select(func.count(User.id)))
    rows = list(db.execute(select(User).order_by(User.id).limit(limit).offset(offset)).scalars())
    live = _live_credentials(db, [u.id for u in rows])
    items = [
        UserListed(
            **UserOut.model_validate(u).model_dump(),
            api_tokens=live.get((u.id, TokenKind.api), 0),
            sessions=live.get((u.id, TokenKind.session), 0),
        )
        for u in rows
    ]
    return {"items": items, "total": total, "limit": limit, "offset": offset}


@router.post("", response_model=UserOut, status_code=status.HTTP_201_CREATED)
def add_user(body: UserCreate, admin: AdminUser, db: SessionDep) -> User:
    if db.execute(select(User.id).where(User.username == body.username)).first():
        raise HTTPException(status.HTTP_409_CONFLICT, f"User {body.username!r} already exists")
    try:
        user = create_user(db, body.username, body.role, body.password)
    except WeakPassword as e:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(e)) from e
    db.commit()
    return user


@router.get("/{user_id}", response_model=UserOut)
def get_user(user_id: int, admin: AdminUser, db: SessionDep) -> User:
    return _user_or_404(db, user_id)


@router.patch("/{user_id}", response_model=UserOut)
def update_user(user_id: int, body: UserUpdate, admin: AdminUser, db: SessionDep) -> User:
    user = _user_or_404(db, user_id)
    demoting_self = user.id == admin.id and (
        (body.role is not None and body.role != Role.admin) or body.is_active is False
    )
    if demoting_self:
        raise HTTPException(status.HTTP_409_CONFLICT, "You cannot remove your own admin access")
    if body.role is not None:
        user.role = body.role
    if body.is_active is not None:
        user.is_active = body.is_active
    if body.password is not None:
        if problem := password_problem(body.password, user.username):
            raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, problem)
        user.password_hash = hash_password(body.password)
        # a reset means someone else may know the old one: their sessions and tokens end here
        revoke_all_tokens(db, user)
    db.commit()
    return user


@router.post("/{user_id}/tokens", response_model=TokenIssued, status_code=status.HTTP_201_CREATED)
def issue_user_token(user_id: int, body: TokenCreate, admin: AdminUser, db: SessionDep) -> TokenIssued:
    user = _user_or_404(db, user_id)
    row, secret = issue_token(db, user, TokenKind.api, name=body.name)
    db.commit()
    return TokenIssued(**TokenOut.model_validate(row).model_dump(), token=secret)


@router.get("/{user_id}/tokens", response_model=list[TokenOut])
def list_user_tokens(user_id: int, admin: AdminUser, db: SessionDep) -> list[AuthToken]:
    """The user's API tokens, revoked ones included (sessions are counted in the user list)."""
    user = _user_or_404(db, user_id)
    q = select(AuthToken).where(AuthToken.user_id == user.id, AuthToken.kind == TokenKind.api)
    return list(db.execute(q.order_by(AuthToken.id)).scalars())


@router.delete("/{user_id}/tokens/{token_id}", response_model=TokenOut)
def revoke_user_token(user_id: int, token_id: int, admin: AdminUser, db: SessionDep) -> AuthToken:
    user = _user_or_404(db, user_id)
    row = db.get(AuthToken, token_id)
    if row is None or row.user_id != user.id or row.kind != TokenKind.api:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"User {user.username!r} has no API token {token_id}")
    if row.revoked_at is not None:
        raise HTTPException(status.HTTP_409_CONFLICT, f"Token {token_id} of {user.username!r} is already revoked")
    row.revoked_at = utcnow()
    db.commit()
    return row


@router.delete("/{user_id}/tokens", response_model=TokensRevoked)
def revoke_user_tokens(user_id: int, admin: AdminUser, db: SessionDep) -> TokensRevoked:
    """End every session and API token of the user: they log in again, scripts need a new token."""
    user = _user_or_404(db, user_id)
    if user.id == admin.id:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            "That would end the session you are using; log out instead, and revoke your API tokens one by one",
        )
    n = revoke_all_tokens(db, user)
    db.commit()
    return TokensRevoked(revoked=n)
