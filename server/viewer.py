"""The 3D review view: one private viser server per open demo page, behind our own auth.

viser runs its own web server and its ``ClientHandle`` carries no URL or cookie, so it cannot tell
which annotator or demo a browser wants. The design (docs/review.md):

- the demo page asks the API for a *viewer session* (``POST /api/demos/{id}/viewer``); the API
  starts a viser server on a loopback port (port 0: the OS picks) holding that demo's scene;
- the page embeds viser's own client from ``/viewer/{session}/`` (served by us); the client opens
  its websocket to the same path, which the API authenticates with the page's session cookie and
  relays to the private viser server. The viser port is never exposed;
- one viser server per page means every client of it is that page: clicking a frustum records the
  frame on the session, which the page polls, and the page's scrubber posts its frame, which
  highlights the frustum and turns the view to it. Several annotators on different (or the same)
  demos each get their own server and never see each other's selection;
- sessions idle for ``IDLE_S`` are stopped; at most ``max_viewers`` run at once per API process,
  and ``max_viewers_per_user`` per annotator (opening one more closes that person's least recently
  used view; an admin opening one when all are taken closes the least recently used of anyone's);
- the viser port listens on loopback, and every request to it, websocket or not, must carry the
  session's own secret (``X-DemoAT-Viewer``), which only the relay knows and adds: another local
  process (or a browser told the port) is refused with 403;
- the relay re-checks the page's session every few seconds and closes the view after a logout.

Scenes are kept light: at most 20 000 points (float16), 96-pixel JPEG thumbnails on the frustums.

An evaluation episode (a robot's closed-loop run, server/evaluations.py) opens the same view with
``open_episode``: the measured tool path, a frustum per control step with the camera's frame, the
safety layer's clipped or refused steps in red; admins only, like the episodes themselves.
"""

from __future__ import annotations

import contextlib
import hmac
import io
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from core.geometry import quat_wxyz_from_matrix
from server.storage import BlobNotFound, BlobStore, derived_key
from server.timeline import Timeline, load_points, load_timeline

IDLE_S = 600.0
THUMB_PX = 96
# The view's colours. No frame is ever drawn in the selection's magenta: the time scale runs blue →
# green → yellow and flagged frames are red, so the frame on the page's scrubber stands out.
TIME_STOPS = ((40, 60, 200), (30, 170, 120), (240, 220, 40))  # first frame → last frame
FLAGGED = (230, 40, 40)
SELECTED = (230, 0, 230)
SELECTED_GROWTH = 1.6  # the selected frustum is drawn this much larger, with thicker lines


SECRET_HEADER = "X-DemoAT-Viewer"


class ViewerBusy(RuntimeError):
    pass


# viser has no hook for authenticating its clients: while a server is constructed, its websocket
# server is created with a process_request that first demands the session's secret.
_serve_lock = threading.Lock()


@contextlib.contextmanager
def _guarded_serve(secret: str):
    import http

    import websockets.asyncio.server as ws_server
    from websockets.datastructures import Headers
    from websockets.http11 import Response

    real = ws_server.serve

    def serve(*args, process_request=None, **kwargs):
        def check(connection, request):
            given = request.headers.get(SECRET_HEADER, "")
            if not hmac.compare_digest(given.encode(), secret.encode()):
                return Response(http.HTTPStatus.FORBIDDEN, "Forbidden", Headers({"Content-Length": "9"}), b"Forbidden")
            return process_request(connection, request) if process_request is not None else None

        return real(*args, process_request=check, **kwargs)

    with _serve_lock:
        ws_server.serve = serve
        try:
            yield
        finally:
            ws_server.serve = real


def time_colour(t: float) -> tuple[int, int, int]:
    """Blue (start) through green to yellow (end): the trajectory's time colour scale."""
    stops = np.array(TIME_STOPS, float)
    x = min(max(t, 0.0), 1.0) * (len(stops) - 1)
    k = min(int(x), len(stops) - 2)
    return tuple(int(v) for v in stops[k] + (stops[k + 1] - stops[k]) * (x - k))


def legend() -> dict:
    """The view's colours, for the page's legend: the time scale's stops (evenly spaced, first frame
    to last), flagged frames and the selected frame."""
    return {"time": [list(c) for c in TIME_STOPS], "flagged": list(FLAGGED), "selected": list(SELECTED)}


LEGEND_MD = (
    "**Colours** · frustums and path by time: blue (first frame) → green → yellow (last) · "
    "red: flagged · magenta: the page's frame"
)


def _thumbnail(store: BlobStore, demo_id: int, name: str) -> np.ndarray | None:
    import cv2

    try:
        raw = store.read_bytes(derived_key(demo_id, "frames", "small", name))
    except BlobNotFound:
        return None
    img = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_COLOR)
    return cv2.resize(img, (THUMB_PX, THUMB_PX), interpolation=cv2.INTER_AREA)[..., ::-1].copy()


@dataclass
class ViewerSession:
    id: str
    demo_id: int | None
    user_id: int
    server: object  # viser.ViserServer
    frustums: dict[int, object]
    colours: dict[int, tuple[int, int, int]]
    points: int
    secret: str = ""  # the relay sends it to the viser port (SECRET_HEADER); nobody else knows it
    selected: int | None = None
    selected_size: tuple[float, float] = (0.0, 0.0)  # the selected frustum's own scale and thickness
    selected_by: str = ""  # "viewer" when a frustum was clicked, "page" when the scrubber moved
    seq: int = 0  # bumps on every selection, so the page sees a click on the same frustum
    last_seen: float = field(default_factory=time.monotonic)
    lock: threading.Lock = field(default_factory=threading.Lock)
    episode_id: int | None = None  # an evaluation episode's view (then demo_id is None)
    role: str = "annotator"  # the least role that may use the view (an episode's: admin)

    @property
    def port(self) -> int:
        return self.server.get_port()

    def clients(self) -> int:
        return len(self.server.get_clients())

    def select(self, frame: int, source: str) -> None:
        """Highlight one frame's frustum (clicked in the view, or chosen on the page's scrubber)."""
        with self.lock:
            if self.selected is not None and self.selected in self.frustums:
                old = self.frustums[self.selected]
                old.color = self.colours[self.selected]
                old.scale, old.thickness = self.selected_size
            self.selected, self.selected_by = frame, source
            self.seq += 1
            if frame in self.frustums:
                new = self.frustums[frame]
                self.selected_size = (new.scale, new.thickness)
                new.color = SELECTED
                new.scale, new.thickness = new.scale * SELECTED_GROWTH, new.thickness * 2
        self.last_seen = time.monotonic()

    def state(self) -> dict:
        return {
            "id": self.id,
            "demo_id": self.demo_id,
            "frustums": len(self.frustums),
            "points": self.points,
            "clients": self.clients(),
            "selected": self.selected,
            "selected_by": self.selected_by,
            "seq": self.seq,
            "legend": legend(),
        }

    def stop(self) -> None:
        try:
            with contextlib.redirect_stdout(io.StringIO()):
                self.server.stop()
        except Exception:  # noqa: BLE001 - stopping a server that already died is fine
            pass


def build_scene(
    server,
    timeline: Timeline,
    store: BlobStore,
    demo_id: int | None,
    on_pick,
    thumbnail: Callable[[str], np.ndarray | None] | None = None,
    points: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[dict, dict, int]:
    """Frustums with thumbnails, the trajectory coloured by time, the sparse points, flagged steps
    in red. Returns frustum handles and their colours by frame index, and the point count.
    ``thumbnail`` (a frame's name → RGB image) and ``points`` (xyz, rgb) replace the demo's own."""
    frames = [f for f in timeline.frames if f["registered"]]
    scene = server.scene
    scene.set_up_direction("-y")  # OpenCV camera frames: y points down
    server.gui.configure_theme(show_logo=False, show_share_button=False, control_width="small")
    # viser's panel shows its server controls (the raw ws:// address, Save Canvas, Dev Settings) when
    # it holds no GUI of ours, and narrow views (under 576 px: a phone, the page's side column) open
    # it as a bottom sheet that ignores minimize(). One line of ours takes their place; they and the
    # scene tree stay behind the panel's settings icon.
    server.gui.add_markdown(LEGEND_MD)
    server.gui.main_panel.minimize()  # the page has its own controls and legend
    if frames:
        # look at the trajectory from behind and above its first camera
        c = np.array([f["c"] for f in frames])
        first_R = np.array(frames[0]["R"])
        server.initial_camera.look_at = c.mean(0)
        extent = _extent(frames)
        server.initial_camera.position = c.mean(0) - first_R[:, 2] * 1.2 * extent - first_R[:, 1] * 0.6 * extent
    xyz, rgb = load_points(store, demo_id) if points is None else points
    if thumbnail is None:

        def thumbnail(name: str) -> np.ndarray | None:
            return _thumbnail(store, demo_id, name)

    if len(xyz):
        scene.add_point_cloud("/points", xyz, rgb, point_size=0.004 * _extent(frames), precision="float16")
    centres = np.array([f["c"] for f in frames]) if frames else np.zeros((0, 3))
    n = len(timeline.frames)
    if len(centres) >= 2:
        seg = np.stack([centres[:-1], centres[1:]], axis=1)
        cols = np.array([[time_colour(frames[k]["i"] / max(1, n - 1))] * 2 for k in range(len(frames) - 1)], np.uint8)
        scene.add_line_segments("/trajectory", seg, cols, thickness=0.002 * _extent(frames))
    w, h = timeline.size or (1, 1)
    params = timeline.camera.get("params") or []
    fy = (
        params[1]
        if timeline.camera.get("model") in ("PINHOLE", "OPENCV") and len(params) > 1
        else (params[0] if params else max(w, h))
    )
    cam_h = timeline.camera.get("height") or h or 1
    fov = float(2 * np.arctan2(cam_h / 2, fy))
    aspect = (w / h) if w and h else 4 / 3
    handles, colours = {}, {}
    size = 0.05 * _extent(frames)
    for f in frames:
        k = f["i"]
        colour = FLAGGED if f["flags"] else time_colour(k / max(1, n - 1))
        handle = scene.add_camera_frustum(
            f"/frames/{k:05d}",
            fov=fov,
            aspect=aspect,
            scale=size,
            thickness=0.06 * size,
            color=colour,
            image=thumbnail(f["name"]),
            format="jpeg",
            jpeg_quality=70,
            wxyz=quat_wxyz_from_matrix(np.array(f["R"])),
            position=np.array(f["c"]),
        )
        handle.on_click(lambda _event, k=k: on_pick(k))
        handles[k], colours[k] = handle, colour
    return handles, colours, len(xyz)


def _extent(frames: list[dict]) -> float:
    if len(frames) < 2:
        return 1.0
    c = np.array([f["c"] for f in frames])
    return float(max(np.linalg.norm(c.max(0) - c.min(0)), 1e-3))


class ViewerRegistry:
    """The viewer sessions of this API process."""

    def __init__(self) -> None:
        self._sessions: dict[str, ViewerSession] = {}
        self._lock = threading.Lock()

    def open(
        self, store: BlobStore, demo_id: int, user_id: int, flags: list[dict] | None = None, is_admin: bool = False
    ) -> ViewerSession:
        """A demo's view (its timeline read first: a demo not reconstructed closes nobody's view)."""
        timeline = load_timeline(store, demo_id, flags)
        return self._start(
            user_id, is_admin, lambda server, pick: build_scene(server, timeline, store, demo_id, pick), demo_id
        )

    def open_episode(
        self, store: BlobStore, episode_id: int, timeline: Timeline, thumbnails: dict[str, np.ndarray], user_id: int
    ) -> ViewerSession:
        """An evaluation episode's view for an admin: ``timeline`` and ``thumbnails`` (by frame name)
        from ``server.evaluations.episode_timeline``; no sparse points."""
        empty = (np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint8))

        def build(server, pick):
            return build_scene(server, timeline, store, None, pick, thumbnail=thumbnails.get, points=empty)

        return self._start(user_id, True, build, None, episode_id=episode_id, role="admin")

    def _start(
        self, user_id: int, is_admin: bool, build, demo_id: int | None, episode_id: int | None = None, role="annotator"
    ) -> ViewerSession:
        """Admit one more view (closing the least recently used where the limits say), start its
        private viser server and ``build(server, on_pick)`` its scene."""
        import viser

        from server.settings import get_settings

        settings = get_settings()
        self.reap()
        evict: list[ViewerSession] = []
        with self._lock:
            mine = sorted((s for s in self._sessions.values() if s.user_id == user_id), key=lambda s: s.last_seen)
            while len(mine) >= max(1, settings.max_viewers_per_user):
                evict.append(self._sessions.pop(mine.pop(0).id))  # one's own least recently used view
            if len(self._sessions) >= settings.max_viewers:
                if not is_admin:
                    for s in evict:
                        self._sessions[s.id] = s
                    raise ViewerBusy(
                        f"{settings.max_viewers} 3D views are open already; close one or try again shortly"
                    )
                oldest = min(self._sessions.values(), key=lambda s: s.last_seen)
                evict.append(self._sessions.pop(oldest.id))  # admins are never locked out
        for s in evict:
            s.stop()
        secret = secrets.token_urlsafe(32)
        with contextlib.redirect_stdout(io.StringIO()), _guarded_serve(secret):  # viser prints a banner anyway
            server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        sid = secrets.token_urlsafe(16)
        holder: dict[str, ViewerSession] = {}
        try:
            frustums, colours, points = build(server, lambda k: holder["s"].select(k, "viewer"))
        except Exception:
            server.stop()
            raise
        session = ViewerSession(
            sid, demo_id, user_id, server, frustums, colours, points, secret=secret, episode_id=episode_id, role=role
        )
        holder["s"] = session
        with self._lock:
            self._sessions[sid] = session
        return session

    def get(self, sid: str) -> ViewerSession | None:
        s = self._sessions.get(sid)
        if s is not None:
            s.last_seen = time.monotonic()
        return s

    def close(self, sid: str) -> None:
        with self._lock:
            s = self._sessions.pop(sid, None)
        if s is not None:
            s.stop()

    def reap(self, idle_s: float = IDLE_S) -> None:
        now = time.monotonic()
        with self._lock:
            stale = [sid for sid, s in self._sessions.items() if now - s.last_seen > idle_s and s.clients() == 0]
            gone = [self._sessions.pop(sid) for sid in stale]
        for s in gone:
            s.stop()

    def close_all(self) -> None:
        for sid in list(self._sessions):
            self.close(sid)


registry = ViewerRegistry()
