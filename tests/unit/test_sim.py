"""The simulated world: ground truth that agrees with the renderer, the action convention
through the closed-loop environment, determinism, aberrations and the recorder's CLI."""

import json
import subprocess
import sys

import av
import numpy as np
import pytest

from core.geometry import relative_motion, rotation_angle
from core.trajectory import read_tum
from core.video import frames
from sim.env import Action, GrabberEnv
from sim.objects import KINDS
from sim.record import ABERRATIONS, EpisodeConfig, record_episode
from sim.scene import ROOMS, TABLE_TOP, TARGET_RADIUS
from tests.helpers import ROOT, tcp_path

SEED = 11


@pytest.fixture(scope="module")
def push_episode(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "push"
    result = record_episode(EpisodeConfig(task="push", seed=SEED, width=320, height=240), out)
    return out, result, json.loads((out / "meta.json").read_text()), read_tum(out / "groundtruth.txt")


def test_episode_files(push_episode):
    out, result, meta, gt = push_episode
    assert result.success and meta["success"] is True and meta["aberrant"] is None
    assert len(gt) == len(meta["frames"]) == result.frames > 60
    with av.open(str(out / "video.mp4")) as c:
        s = c.streams.video[0]
        assert s.codec_context.name == "h264" and (s.codec_context.width, s.codec_context.height) == (320, 240)
        stamps = [float(f.pts * f.time_base) for f in c.decode(s)]
    assert np.allclose(stamps, gt.stamps, atol=1e-6)
    assert np.allclose(gt.stamps, [f["stamp"] for f in meta["frames"]])
    line = (out / "groundtruth.txt").read_text().splitlines()[0].split()
    assert len(line) == 8
    K = meta["intrinsics"]
    assert K["cx"] == pytest.approx(159.5) and K["fx"] == pytest.approx(K["fy"])
    assert {f["gripper"] for f in meta["frames"]} == {0, 1}  # pushing with the jaws shut
    mask = (out / "tool_mask.png").read_bytes()
    assert mask.startswith(b"\x89PNG")


def _poly_centroid(p):
    x, y = p[:, 0], p[:, 1]
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cross = x * y1 - x1 * y
    area = cross.sum() / 2
    return np.array([((x + x1) * cross).sum(), ((y + y1) * cross).sum()]) / (6 * area), abs(area)


def test_ground_truth_projects_onto_rendered_pixels(push_episode):
    """The target disc's outline, projected with the recorded pose and intrinsics, encloses the
    same pixels the renderer draws (centroids within a quarter pixel)."""
    _out, _r, meta, gt = push_episode
    K = meta["intrinsics"]
    env = GrabberEnv("push", width=meta["width"], height=meta["height"])
    env.reset(SEED, start=(gt.R[0], gt.c[0]))
    w = env.world
    target_geom = w.model.geom("target").id
    centre = np.array([*meta["target"], TABLE_TOP + 0.0008])
    th = np.linspace(0, 2 * np.pi, 1500, endpoint=False)
    rim = centre + TARGET_RADIUS * np.stack([np.cos(th), np.sin(th), 0 * th], axis=1)
    checked = 0
    for t in range(0, len(gt), 5):
        w.set_tool_pose(gt.R[t], gt.c[t])
        X = (rim - gt.c[t]) @ gt.R[t]  # world -> camera with the recorded pose
        if (X[:, 2] <= 0).any():
            continue
        uv = np.stack([K["fx"] * X[:, 0] / X[:, 2] + K["cx"], K["fy"] * X[:, 1] / X[:, 2] + K["cy"]], axis=1)
        if uv.min() < 2 or uv[:, 0].max() > meta["width"] - 3 or uv[:, 1].max() > meta["height"] - 3:
            continue
        expected, area = _poly_centroid(uv)
        vv, uu = np.nonzero(w.render_segmentation() == target_geom)
        if area < 300 or len(uu) < 0.99 * area:  # partly hidden behind the object or the tool
            continue
        assert np.abs(np.array([uu.mean(), vv.mean()]) - expected).max() < 0.25, t
        checked += 1
    env.close()
    assert checked >= 3


def test_fingertips_match_the_rendered_fingers(push_episode):
    _out, _r, meta, gt = push_episode
    env = GrabberEnv("push", width=meta["width"], height=meta["height"])
    env.reset(SEED, start=(gt.R[0], gt.c[0]))
    w = env.world
    finger_bodies = [w.model.body("finger_left").id, w.model.body("finger_right").id]
    seen = {"visible": 0, "occluded": 0}
    for t in range(0, len(gt), 7):
        rec = meta["frames"][t]
        w.set_tool_pose(gt.R[t], gt.c[t])
        w.set_finger_travel(rec["finger_travel_m"])
        tips = w.fingertips()
        seg = w.render_segmentation()
        for body, tip, recorded in zip(finger_bodies, tips, rec["fingertips"], strict=True):
            assert abs(tip["u"] - recorded["u"]) < 0.01 and abs(tip["v"] - recorded["v"]) < 0.01
            assert tip["visibility"] == recorded["visibility"]
            if recorded["visibility"] == "out_of_frame":
                continue
            u, v = int(round(recorded["u"])), int(round(recorded["v"]))
            hit = seg[v, u]
            on_finger = hit >= 0 and w.model.geom_bodyid[hit] == body
            assert on_finger == (recorded["visibility"] == "visible"), (t, recorded)
            seen[recorded["visibility"]] += 1
    env.close()
    assert seen["visible"] > 5
    # the tips move apart when the jaws open: pixel spread follows the opening
    spread = [abs(f["fingertips"][1]["u"] - f["fingertips"][0]["u"]) for f in meta["frames"]]
    opening = [f["opening_m"] for f in meta["frames"]]
    assert np.corrcoef(spread, opening)[0, 1] > 0.99


def test_actions_from_ground_truth_replay_the_trajectory(push_episode):
    _out, result, meta, gt = push_episode
    env = GrabberEnv("push", width=160, height=120)
    env.reset(SEED, start=(gt.R[0], gt.c[0]))
    worst_pos, worst_rot = 0.0, 0.0
    for t in range(len(gt) - 1):
        dx, dR = relative_motion(gt.R[t], gt.c[t], gt.R[t + 1], gt.c[t + 1])
        obs, info = env.step(Action(dx=dx, dR=dR, gripper=meta["frames"][t + 1]["gripper"]))
        assert info["frames"] == 1  # no period: one video frame per step, as recorded
        Rc, cc = env.commanded_pose()
        assert np.allclose(cc, gt.c[t + 1], atol=1e-9) and np.allclose(Rc, gt.R[t + 1], atol=1e-9)
        R, c = obs.tool_pose  # the tool follows the command through a stiff weld
        worst_pos = max(worst_pos, float(np.linalg.norm(c - gt.c[t + 1])))
        worst_rot = max(worst_rot, np.degrees(rotation_angle(R.T @ gt.R[t + 1])))
    assert worst_pos < 0.006 and worst_rot < 1.0
    assert info["success"] == result.success
    env.close()


def test_same_seed_same_ground_truth(push_episode, tmp_path):
    out, _r, _m, _g = push_episode
    again = tmp_path / "again"
    record_episode(EpisodeConfig(task="push", seed=SEED, width=320, height=240), again)
    assert (again / "groundtruth.txt").read_bytes() == (out / "groundtruth.txt").read_bytes()
    assert (again / "meta.json").read_bytes() == (out / "meta.json").read_bytes()


def _video(path):
    with av.open(str(path)) as c:
        return [(float(f.pts * f.time_base), f.to_ndarray(format="rgb24").astype(float)) for f in c.decode(video=0)]


def _sharpness(img):
    g = img.mean(axis=2)
    return float(np.mean(np.abs(np.diff(g, axis=0))) + np.mean(np.abs(np.diff(g, axis=1))))


@pytest.mark.parametrize("aberration", ABERRATIONS)
def test_aberrant_episodes_carry_their_fault(aberration, tmp_path):
    cfg = EpisodeConfig(task="push", seed=SEED, width=160, height=120, aberrant=aberration)
    r = record_episode(cfg, tmp_path / aberration)
    meta = json.loads((tmp_path / aberration / "meta.json").read_text())
    assert meta["aberrant"] == aberration == r.aberrant
    video = _video(tmp_path / aberration / "video.mp4")
    stamps = np.array([s for s, _ in video])
    gaps = np.diff(stamps)
    brightness = np.array([img.mean() for _, img in video])
    sharp = np.array([_sharpness(img) for _, img in video])
    if aberration == "dropped_frames":
        assert gaps.max() > 10 / cfg.fps and len(read_tum(tmp_path / aberration / "groundtruth.txt")) == len(video)
    else:
        assert gaps.max() < 1.5 / cfg.fps
    if aberration == "lens_covered":
        assert (brightness < 45).sum() >= cfg.fps  # at least a second of darkness
    else:
        assert (brightness < 45).sum() == 0
    if aberration == "gave_up":
        assert meta["success"] is False
    if aberration == "motion_blur":
        assert sharp.min() < 0.7 * np.median(sharp)
    if aberration == "textureless":
        normal = _video_sharpness_reference(tmp_path)
        assert np.median(sharp) < 0.5 * normal


def _video_sharpness_reference(tmp_path):
    r = record_episode(EpisodeConfig(task="push", seed=SEED, width=160, height=120), tmp_path / "reference")
    return float(np.median([_sharpness(img) for _, img in _video(r.path + "/video.mp4")]))


@pytest.mark.parametrize(
    "task,split,seed", [("push", "heldout", 201), ("stack", "train", 5), ("stack", "heldout", 202)]
)
def test_demonstrators_succeed(task, split, seed, tmp_path):
    r = record_episode(EpisodeConfig(task=task, seed=seed, split=split, width=96, height=72), tmp_path / "ep")
    meta = json.loads((tmp_path / "ep" / "meta.json").read_text())
    assert r.success, meta["objects"]
    if task == "stack":
        closes = np.diff([f["gripper"] for f in meta["frames"]])
        assert (closes == 1).sum() >= 1 and (closes == -1).sum() >= 1  # grasped and released
    kinds = {k.name: k.split for k in KINDS}
    assert all(kinds[o["kind"]] == split for o in meta["objects"])
    assert meta["room"] in ROOMS[split]


@pytest.mark.parametrize("task,seed", [("push", 3), ("stack", 4)])
def test_demonstrators_correct_their_slips(task, seed, tmp_path):
    """Slips change the path, not the scene, and the demonstrator still succeeds after them."""
    plain = record_episode(EpisodeConfig(task=task, seed=seed, width=96, height=72), tmp_path / "plain")
    cfg = EpisodeConfig(task=task, seed=seed, width=96, height=72, slips=0.5)
    slipped = record_episode(cfg, tmp_path / "slips")
    a, b = (json.loads((tmp_path / n / "meta.json").read_text()) for n in ("plain", "slips"))
    assert plain.success and slipped.success, b["objects"]
    assert a["room"] == b["room"] and a["target"] == b["target"]
    assert [o["xy"] for o in a["objects"]] == [o["xy"] for o in b["objects"]]
    marks = np.array([f["slip"] for f in b["frames"]])
    assert not any(f["slip"] for f in a["frames"])
    assert 0 < marks.mean() < 0.5  # some frames slip, most are the demonstration itself
    # each slip ends and is followed by frames that are not slipping (the correction)
    ends = np.flatnonzero(marks[:-1] & ~marks[1:])
    assert len(ends) >= 1 and not marks[-1]
    ta, tb = read_tum(tmp_path / "plain" / "groundtruth.txt"), read_tum(tmp_path / "slips" / "groundtruth.txt")
    n = min(len(ta), len(tb))
    assert np.abs(ta.c[:n] - tb.c[:n]).max() > 0.01  # the path differs by more than tremor


def _hue_bits(png: bytes) -> float:
    """The entropy of a texture's hues (18 bins of 20°, coloured pixels only), in bits."""
    import cv2

    hsv = cv2.cvtColor(cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2HSV)
    p = np.bincount(hsv[..., 0][hsv[..., 1] > 60] // 10, minlength=18) / max(1, int((hsv[..., 1] > 60).sum()))
    p = p[p > 0]
    return float(-(p * np.log2(p)).sum())


def test_the_home_look_changes_the_surfaces_not_the_scene(tmp_path):
    """The same seed in the home look: the same room, objects, target and clutter, other surfaces —
    the studio's table is covered in shapes of every hue, the home's in wood, a cloth of a few
    colours and paper —
    and the demonstrator still succeeds there."""
    from sim.scene import _room_textures

    cfg = {"task": "push", "seed": SEED, "width": 96, "height": 72}
    studio = record_episode(EpisodeConfig(**cfg), tmp_path / "studio")
    home = record_episode(EpisodeConfig(**cfg, look="home"), tmp_path / "home")
    a, b = (json.loads((tmp_path / n / "meta.json").read_text()) for n in ("studio", "home"))
    assert studio.success and home.success
    assert (a["look"], b["look"]) == ("studio", "home")
    assert a["room"] == b["room"] and a["target"] == b["target"]
    assert [o["xy"] for o in a["objects"]] == [o["xy"] for o in b["objects"]]
    for room in (*ROOMS["train"][:3], *ROOMS["heldout"][:2]):
        s, h = _room_textures(room, "studio"), _room_textures(room, "home")
        assert set(s) == set(h) and s["table.png"] != h["table.png"] and s["wall0.png"] != h["wall0.png"]
        assert _hue_bits(s["table.png"]) > 3.5 > 2.5 > _hue_bits(h["table.png"])  # of log2(18) = 4.17 at most
    first = []
    for n in ("studio", "home"):
        decoded = frames(tmp_path / n / "video.mp4")
        first.append(next(decoded)[2])
        decoded.close()  # closes the container
    assert np.abs(first[0].astype(int) - first[1].astype(int)).mean() > 10  # the camera sees other surfaces
    with pytest.raises(ValueError, match="look must be one of studio, home, lived-in, not 'disco'"):
        GrabberEnv("push", look="disco")


def _table_features(png: bytes) -> int:
    """SIFT keypoints on a table texture at about the pixel size the camera sees it (512 px)."""
    import cv2

    grey = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_GRAYSCALE)
    return len(cv2.SIFT_create().detect(cv2.resize(grey, (512, 512), interpolation=cv2.INTER_AREA), None))


def test_the_lived_in_look_gives_structure_from_motion_more_to_hold_than_the_home_look(tmp_path):
    """The lived-in look is the home look with a table in use (printed cloth or worn wood under
    magazines, books and mats): the same room and walls, at least twice the home table's SIFT
    keypoints in every room, and still muted (far below the studio's hues); a demonstrator
    succeeds there."""
    from sim.scene import _room_textures

    for room in (*ROOMS["train"], *ROOMS["heldout"]):
        home, lived = _room_textures(room, "home"), _room_textures(room, "lived-in")
        assert lived["wall0.png"] == home["wall0.png"] and lived["floor.png"] == home["floor.png"]
        assert _table_features(lived["table.png"]) > 2 * _table_features(home["table.png"]), room
        assert _hue_bits(lived["table.png"]) < 3.2, room
    cfg = {"task": "push", "seed": SEED, "width": 96, "height": 72}
    assert record_episode(EpisodeConfig(**cfg, look="lived-in"), tmp_path / "lived").success


def test_splits_do_not_overlap():
    train = {k.name for k in KINDS if k.split == "train"}
    held = {k.name for k in KINDS if k.split == "heldout"}
    assert train and held and not train & held
    assert not set(ROOMS["train"]) & set(ROOMS["heldout"])


def test_a_control_step_lasts_its_period(push_episode):
    """At 10 Hz a step spans three 30 Hz frames with the target interpolated in between: the tool
    passes the recorded intermediate frames' poses, not just the step's end."""
    _out, _result, _meta, gt = push_episode
    env = GrabberEnv("push", width=96, height=72)
    env.reset(SEED, start=(gt.R[0], gt.c[0]))
    t = int(np.argmax(np.linalg.norm(gt.c[3:] - gt.c[:-3], axis=1)))  # the fastest stretch
    env.world.set_tool_pose(gt.R[t], gt.c[t])
    env._R, env._c = gt.R[t].copy(), gt.c[t].copy()
    frames_before = env.world.time_frames
    seen = []
    advance = env.world.advance

    def spy(R, c, g):
        seen.append(np.array(c))
        advance(R, c, g)

    env.world.advance = spy
    dx, dR = relative_motion(gt.R[t], gt.c[t], gt.R[t + 3], gt.c[t + 3])
    _obs, info = env.step(Action(dx=dx, dR=dR, gripper=1), duration_s=0.1)
    assert info["frames"] == 3 and env.world.time_frames - frames_before == 3
    assert np.allclose(seen[-1], gt.c[t + 3], atol=1e-9)
    # the intermediate targets lie on the chord at thirds: the world moved for the whole period
    assert np.allclose(seen[0], gt.c[t] + (gt.c[t + 3] - gt.c[t]) / 3, atol=1e-9)
    assert np.linalg.norm(gt.c[t + 3] - gt.c[t]) > 0.02  # a step that a one-frame world would jump
    env.close()


def test_cli_records_with_a_progress_bar(tmp_path):
    out = tmp_path / "eps"
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "server.cli",
            "sim",
            "record",
            "--task",
            "push",
            "--episodes",
            "2",
            "--seed",
            "40",
            "--out",
            str(out),
            "--resolution",
            "96x72",
            "--aberrant-rate",
            "0",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr
    assert "recording push" in run.stderr and "2/2" in run.stderr  # tqdm's bar
    index = json.loads((out / "index.json").read_text())
    assert [e["episode"] for e in index] == ["push_000040", "push_000041"]
    for e in index:
        assert (out / e["episode"] / "video.mp4").stat().st_size > 1000
    bad = subprocess.run(
        [
            sys.executable,
            "-m",
            "server.cli",
            "sim",
            "record",
            "--task",
            "push",
            "--out",
            str(out),
            "--resolution",
            "big",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bad.returncode == 2 and "WIDTHxHEIGHT" in bad.stderr


def test_the_grabber_lifts_a_centred_grasp_and_drops_one_beside_the_object():
    """bench/grasp_tolerance.py's grasp: the stack demonstrator's, put off the object's centre. At
    the centre the lift holds the small object; 7 cm to its side the fingers close on nothing."""
    from bench.grasp_tolerance import FIRST_SEED, offset_grasp

    for seed in (FIRST_SEED, FIRST_SEED + 1):
        assert offset_grasp(seed, "heldout", "across", 0.0)[1], seed
        assert not offset_grasp(seed, "heldout", "across", 0.07)[1], seed
        assert not offset_grasp(seed, "heldout", "heading", -0.07)[1], seed


def test_a_grasp_approached_along_the_line_of_sight_keeps_the_object_in_view(tmp_path):
    """Stack's demonstrator from straight above: the tool's shaft hides the small object's top
    through most of the last move; along the camera's line of sight (``approach="sighted"``) and
    sliding in along the table (``"low"``, from the grasp's own height 8–16 cm short of it along
    the heading) the camera sees it all the way in (the first thing its ray there meets is the
    object), and the demonstrations still succeed."""
    from sim.demonstrators import LOW_APPROACH_M, MIN_TCP_HEIGHT, Plan, StackScript, start_pose
    from sim.env import random_streams
    from sim.hand import Hand
    from sim.tasks import task_scene
    from sim.tool import camera_centre_for_tcp, tool_orientation
    from sim.world import World

    for seed in (700_000, 700_002):
        rs = random_streams(seed)
        world = World(task_scene(rs["scene"], "stack", "heldout"), width=160, height=120, fps=30, samples=1)
        try:
            world.settle(5)
            hidden = {}
            for approach in ("above", "sighted", "low"):
                hand = Hand(rs["hand"], 30, start_pose(rs["hand"]))
                script = StackScript(world, hand, rs["script"], Plan(approach=approach))
                o, yaw = world.object_position(1), script._grasp_yaw(1, script.top)
                grasp = np.array([o[0], o[1], TABLE_TOP + max(world.object_half_height(1), MIN_TCP_HEIGHT)])
                start, R = script._approach_from(grasp, yaw), tool_orientation(yaw, script.pitch)
                if approach == "low":  # at the grasp's height, short of it along the heading
                    short = grasp - start
                    assert short[2] == 0 and LOW_APPROACH_M[0] <= np.linalg.norm(short) <= LOW_APPROACH_M[1]
                    assert np.degrees(np.arccos(short[:2] @ [np.cos(yaw), np.sin(yaw)] / np.linalg.norm(short))) < 1
                hidden[approach] = []
                top = o + np.array([0.0, 0.0, world.object_half_height(1)])
                for f in (1.0, 0.75, 0.5, 0.25):  # along the last move, its start first
                    c = camera_centre_for_tcp(R, grasp + f * (start - grasp))
                    world.set_tool_pose(R, c)
                    hidden[approach].append(world._first_hit_body(c, top) != world.model.body("obj1").id)
            assert sum(hidden["above"]) >= 2 and not any(hidden["sighted"] + hidden["low"]), (seed, hidden)
        finally:
            world.close()
    for approach in ("sighted", "low"):
        r = record_episode(
            EpisodeConfig(task="stack", seed=5, width=96, height=72, approach=approach), tmp_path / approach
        )
        meta = json.loads((tmp_path / approach / "meta.json").read_text())
        assert r.success and meta["approach"] == approach, meta["objects"]
    with pytest.raises(ValueError, match="approach"):
        record_episode(EpisodeConfig(task="stack", seed=5, approach="sideways"), tmp_path / "bad")


def _push_speeds(folder) -> np.ndarray:
    """The tool centre point's speed along its heading (m/s, over a control step: three frames, which
    averages the hand's tremor out) while it is down at pushing height (within 1.5 cm of its lowest),
    from the first to the last step it moves at half their median speed or more."""
    tr = read_tum(folder / "groundtruth.txt")
    tcp = tcp_path(folder)
    heading = np.array([R[:2, 2] / np.linalg.norm(R[:2, 2]) for R in tr.R])
    speed = np.einsum("ij,ij->i", tcp[3:, :2] - tcp[:-3, :2], heading[:-3]) * 10
    down = np.flatnonzero(tcp[3:, 2] < tcp[:, 2].min() + 0.015)
    pushing = speed[down[0] : down[-1] + 1]
    moving = np.flatnonzero(pushing >= 0.5 * np.median(pushing))
    return pushing[moving[0] : moving[-1] + 1]


@pytest.mark.parametrize("seed", [1, 6])
def test_a_glide_slides_the_object_home_without_stopping_where_legs_stop_between_legs(seed, tmp_path):
    """Push's two strokes from the same scene and person: both push the object home; the legs come
    to rest between legs (each a minimum-jerk move from rest to rest), the glide keeps moving at
    about one speed from the start of the push to its end."""
    speeds = {}
    for stroke in ("legs", "glide"):
        cfg = EpisodeConfig(task="push", seed=seed, width=96, height=72, look="home", stroke=stroke)
        r = record_episode(cfg, tmp_path / stroke)
        meta = json.loads((tmp_path / stroke / "meta.json").read_text())
        assert r.success and meta["stroke"] == stroke
        speeds[stroke] = _push_speeds(tmp_path / stroke)
    legs, glide = speeds["legs"], speeds["glide"]
    assert legs.min() < 0.25 * np.median(legs)  # at rest between two legs
    assert glide.min() > 0.25 * np.median(glide)  # never at rest until home
    # the same person's pace: the glide's steady speed inside the legs' range
    assert legs.min() < np.median(glide) < legs.max()


def test_a_glides_slips_are_marked_and_the_way_back_from_them_is_not(tmp_path, monkeypatch):
    """While gliding the hand slips up or aside now and then: those frames are marked (training
    leaves their motion out), each slip starts down at pushing height, and the frames after one
    upwards, unmarked, take it back down. The height a slip adds is read against the same glide
    without slips (the same hand, so the same tremor and drift, which move it by millimetres too)."""
    import sim.demonstrators as demonstrators

    ups = 0
    for seed in (1, 3, 5, 7):
        runs = {}
        for name, rate in (("held", 0.0), ("slipping", demonstrators.GLIDE_SLIPS_PER_S)):
            monkeypatch.setattr(demonstrators, "GLIDE_SLIPS_PER_S", rate)
            cfg = EpisodeConfig(task="push", seed=seed, width=96, height=72, look="home", stroke="glide")
            assert record_episode(cfg, tmp_path / f"{name}{seed}").success
            meta = json.loads((tmp_path / f"{name}{seed}" / "meta.json").read_text())
            runs[name] = np.array([f["slip"] for f in meta["frames"]]), tcp_path(tmp_path / f"{name}{seed}")[:, 2]
        (held_marks, held), (marks, z) = runs["held"], runs["slipping"]
        assert not held_marks.any()
        starts, ends = np.flatnonzero(marks[1:] & ~marks[:-1]) + 1, np.flatnonzero(marks[:-1] & ~marks[1:]) + 1
        for start in starts:
            assert z[start - 1] < z.min() + 0.012  # down at the object, pushing
        if len(starts):  # the first slip: until it the two glides are the same
            start, end = starts[0], ends[0]
            assert np.abs(z[:start] - held[:start]).max() < 1e-6
            rise = z[end - 1] - held[end - 1]
            if rise > 0.004 and not marks[end : end + 10].any():  # upwards, and no slip straight after
                ups += 1
                assert z[end + 9] - held[end + 9] < 0.5 * rise  # brought back down within 0.3 s
    assert ups >= 1


def test_an_unknown_stroke_is_refused(tmp_path):
    with pytest.raises(ValueError, match="stroke must be one of"):
        record_episode(EpisodeConfig(task="push", seed=1, width=96, height=72, stroke="shove"), tmp_path / "x")
