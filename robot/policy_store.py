"""Where an episode's policy comes from: a local path, or an http(s) URL with its sha256, cached.

A policy source is a small dict (the HTTP API's ``policy`` field)::

    {"kind": "checkpoint", "path": "/models/push-v3"}                       # policy.runtime
    {"kind": "checkpoint", "url": "https://…/push-v3.tar.gz", "sha256": "…"}  # fetched, checked, cached
    {"kind": "replay", "path": "/demos/push_000011"}                         # oracle: a demo's actions
    {"kind": "constant", "action": [0, 0, 1, 1, 0, 0, 0, 1, 0, 0], "step_m": 0.01}
    {"kind": "ensemble", "members": [{"path": "/models/push-v3"}, {"url": "…", "sha256": "…"}]}
                                                    # policy.ensemble: the members' mean action
    {"kind": "checkpoint", "path": "/models/push-v3", "test_crops": 5}   # the mean over 5 crops

``test_crops`` (checkpoints and ensembles; ``core.action.TEST_CROPS``, 1 by default): each step's
action is the mean of the policy's actions for that many crops of the frame (policy.runtime).

A URL's download must match its sha256 before anything is unpacked; archives (``.tar``, ``.tar.gz``,
``.tgz``, ``.zip``) unpack into ``cache/<sha256>/``, where the next request for that hash finds
them without downloading again.

Example::

    policy = resolve_policy({"kind": "replay", "url": url, "sha256": digest}, cache, rate_hz=10)
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tarfile
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from core.action import MAX_ENSEMBLE_MEMBERS, TEST_CROPS
from core.staging import publish, staging_folder
from robot.policies import ConstantPolicy, Policy, ReplayPolicy, load_checkpoint, load_ensemble

KINDS = ("checkpoint", "replay", "constant", "ensemble")


class PolicySourceError(ValueError):
    """The policy could not be had: bad source, download failed, hash mismatch, load failed."""


@dataclass
class Resolved:
    policy: Policy
    info: dict[str, Any]  # what the episode's summary records about the policy


def sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _unpack(archive: Path, dest: Path, name: str) -> Path:
    with staging_folder(dest) as tmp:
        lower = name.lower()
        if lower.endswith((".tar", ".tar.gz", ".tgz")):
            with tarfile.open(archive) as t:
                t.extractall(tmp, filter="data")  # the data filter refuses absolute paths and links out
        elif lower.endswith(".zip"):
            with zipfile.ZipFile(archive) as z:
                for member in z.namelist():
                    if member.startswith("/") or ".." in Path(member).parts:
                        raise PolicySourceError(f"unsafe path {member!r} in the archive")
                z.extractall(tmp)
        else:
            shutil.copy2(archive, tmp / name)
        publish(tmp, dest)  # or another episode unpacked the same hash first: the same bytes
    return _policy_folder(dest)


def _policy_folder(dest: Path) -> Path:
    """The unpacked policy: ``dest``, or the one folder in it (an archive of one folder)."""
    entries = list(dest.iterdir())
    return dest / entries[0].name if len(entries) == 1 and entries[0].is_dir() else dest


MAX_DOWNLOAD_BYTES = 4 << 30  # a policy is tens of megabytes; anything near this is not one


def fetch(url: str, sha256: str, cache: Path, timeout_s: float = 60.0, max_bytes: int = MAX_DOWNLOAD_BYTES) -> Path:
    """The unpacked download of ``url`` (checked against ``sha256``), from the cache when there."""
    import httpx

    sha256 = sha256.lower()
    if len(sha256) != 64 or any(ch not in "0123456789abcdef" for ch in sha256):
        raise PolicySourceError("sha256 must be 64 hex digits")
    dest = cache / sha256
    if dest.is_dir():
        return _policy_folder(dest)
    cache.mkdir(parents=True, exist_ok=True)
    name = Path(httpx.URL(url).path).name or "policy"
    fd, download_name = tempfile.mkstemp(prefix=f".{sha256}.", suffix=f".download-{name}", dir=cache)
    os.close(fd)  # each fetch downloads into a file of its own
    download = Path(download_name)
    try:
        with httpx.stream("GET", url, timeout=timeout_s, follow_redirects=True) as r:
            if r.status_code != 200:
                raise PolicySourceError(f"downloading {url} answered HTTP {r.status_code}")
            size = 0
            with download.open("wb") as f:
                for chunk in r.iter_bytes():
                    size += len(chunk)
                    if size > max_bytes:
                        raise PolicySourceError(f"{url} is larger than {max_bytes} bytes: not a policy")
                    f.write(chunk)
    except httpx.HTTPError as e:
        download.unlink(missing_ok=True)
        raise PolicySourceError(f"downloading {url} failed: {e}") from e
    except PolicySourceError:
        download.unlink(missing_ok=True)
        raise
    got = sha256_of(download)
    if got != sha256:
        download.unlink(missing_ok=True)
        raise PolicySourceError(f"{url} has sha256 {got}, not the expected {sha256}")
    try:
        return _unpack(download, dest, name)
    finally:
        download.unlink(missing_ok=True)


def local_path(source: dict, cache: Path) -> Path:
    """The folder a ``path`` or ``url`` (+ ``sha256``) source names on this computer (fetched when a URL)."""
    if source.get("url"):
        if not str(source["url"]).startswith(("http://", "https://")):
            raise PolicySourceError("a policy URL must be http(s)")
        if not source.get("sha256"):
            raise PolicySourceError("a policy URL needs its expected sha256")
        path = fetch(str(source["url"]), str(source["sha256"]), cache)
    elif source.get("path"):
        path = Path(source["path"]).expanduser()
    else:
        raise PolicySourceError("a policy source needs 'path' or 'url'")
    if not path.exists():
        raise PolicySourceError(f"policy path {str(path)!r} does not exist on the robot's computer")
    return path


def _test_crops(source: dict) -> int:
    crops = source.get("test_crops")
    if crops is None:
        return 1
    if isinstance(crops, bool) or crops not in TEST_CROPS:
        raise PolicySourceError(f"test_crops must be one of {TEST_CROPS}, not {crops!r}")
    return int(crops)


def _ensemble(source: dict, cache: Path, task: str | None, threads: int | None) -> Resolved:
    members = source.get("members")
    if not isinstance(members, list) or not members:
        raise PolicySourceError("an ensemble policy needs 'members': a list of checkpoint sources (path or url)")
    if len(members) > MAX_ENSEMBLE_MEMBERS:  # before anything is downloaded
        raise PolicySourceError(f"an ensemble has at most {MAX_ENSEMBLE_MEMBERS} members, not {len(members)}")
    for m in members:
        if not isinstance(m, dict) or (m.get("kind") or "checkpoint") != "checkpoint":
            raise PolicySourceError("an ensemble's members are checkpoints: {'path': …} or {'url': …, 'sha256': …}")
    crops = _test_crops(source)
    paths = [local_path(m, cache) for m in members]
    info = {
        "kind": "ensemble",
        "members": [{k: v for k, v in m.items() if k in ("path", "url", "sha256") and v is not None} for m in members],
        "resolved_paths": [str(p) for p in paths],
        "test_crops": crops,
    }
    try:
        return Resolved(load_ensemble(paths, task=task, threads=threads, test_crops=crops), info)
    except (OSError, KeyError, ValueError) as e:
        raise PolicySourceError(f"could not load the ensemble policy: {e}") from e


def resolve_policy(
    source: dict, cache: Path, rate_hz: float, task: str | None = None, threads: int | None = None
) -> Resolved:
    """Load the policy a source names (see the module doc)."""
    kind = source.get("kind", "checkpoint")
    if kind not in KINDS:
        raise PolicySourceError(f"policy kind must be one of {KINDS}, not {kind!r}")
    info = {k: v for k, v in source.items() if k in ("kind", "path", "url", "sha256")}
    if kind == "ensemble":
        return _ensemble(source, cache, task, threads)
    if kind == "constant":
        if "action" not in source:
            raise PolicySourceError("a constant policy needs 'action' (10 numbers)")
        try:
            p = ConstantPolicy(
                source["action"],
                task=source.get("task"),
                step_m=float(source.get("step_m", 0.01)),
                action_layout=source.get("action_layout"),
            )
        except ValueError as e:
            raise PolicySourceError(str(e)) from e
        return Resolved(p, info)
    crops = _test_crops(source) if kind == "checkpoint" else 1
    path = local_path(source, cache)
    info["resolved_path"] = str(path)
    try:
        if kind == "replay":
            return Resolved(ReplayPolicy.from_episode(path, rate_hz), info)
        info["test_crops"] = crops
        return Resolved(load_checkpoint(path, task=task, threads=threads, test_crops=crops), info)
    except (OSError, KeyError, ValueError) as e:
        raise PolicySourceError(f"could not load the {kind} policy at {path}: {e}") from e
