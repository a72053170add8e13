"""User management, for admins."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, status
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from server.api.deps import AdminUser, SessionDep
from server.api.schemas import Page, TokenCreate, TokenIssued, TokenOut, UserCreate, UserOut, UserUpdate
from server.auth import WeakPassword, create_user, hash_password, issue_token, password_problem, revoke_all_tokens
from server.models import Role, TokenKind, User

router = APIRouter(prefix="/api/users", tags=["users"])


def _user_or_404(db: Session, user_id: int) -> User:
    user = db.get(User, user_id)
    if user is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"No user {user_id}")
    return user


@router.get("", response_model=Page[UserOut])
def list_users(admin: AdminUser, db: SessionDep, limit: int = 100, offset: int = 0) -> dict:
    limit = max(1, min(limit, 500))
    offset = max(0, offset)
    total = db.scalar(select(func.count(User.id)))
    rows = db.execute(select(User).order_by(User.id).limit(limit).offset(offset)).scalars()
    return {"items": list(rows), "total": total, "limit": limit, "offset": offset}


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
