"""Scenes: a table in a room, randomised from a seed, as MJCF with in-memory textures.

Rooms come in families (think: the homes where demonstrators live). Training episodes use
rooms 0–11 and held-out episodes rooms 12–15; within a room every episode moves the clutter,
the lights and the task objects. ``textureless`` makes every surface a flat colour (an aberrant
recording for quality control to catch).

Three looks (``LOOKS``): ``studio``, every surface covered in random coloured shapes over noise (made
for structure from motion); ``home``: wood, woven cloth, printed paper, painted walls with a few
framed pictures, clutter of card, wood and cloth (``sim.textures``' home look); and ``lived-in``:
the home look's walls, floor and clutter with a table in use, a printed cloth or worn wood under
ten to eighteen magazines, letters, books and place mats (what real tables give structure from
motion to hold on to, in muted colours). A look changes the surfaces only: the same seed gives the
same room, layout, lights and objects in each.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from sim import textures
from sim.objects import ObjectSpec
from sim.tool import (
    FINGER_CENTRE_Z,
    FINGER_GAP0,
    FINGER_HALF,
    FINGER_TRAVEL,
    FINGER_Y,
    FOVY_DEG,
    STICK_FROM_Z,
    STICK_RADIUS,
    STICK_TO_Z,
    STICK_Y,
    TIP_Z,
)

ROOMS = {"train": tuple(range(12)), "heldout": tuple(range(12, 16))}
TABLE_TOP = 0.75
TABLE_HALF = (0.6, 0.4)
ROOM_HALF = 2.0
WALL_HEIGHT = 2.5
TARGET_RADIUS = 0.05
LOOKS = ("studio", "home", "lived-in")


@dataclass
class Light:
    pos: list[float]
    diffuse: list[float]


@dataclass
class Clutter:
    shape: str  # box | cylinder
    pos: list[float]
    size: list[float]
    yaw: float
    texture_seed: int


@dataclass
class SceneSpec:
    room: int
    seed: int
    textureless: bool = False
    look: str = "studio"  # the surfaces' look (LOOKS)
    lights: list[Light] = field(default_factory=list)
    clutter: list[Clutter] = field(default_factory=list)
    objects: list[ObjectSpec] = field(default_factory=list)
    target: list[float] | None = None  # push: centre of the red circle (x, y)
    flat_colours: dict[str, list[float]] = field(default_factory=dict)


def random_scene(rng: np.random.Generator, split: str, *, textureless: bool = False, look: str = "studio") -> SceneSpec:
    if look not in LOOKS:
        raise ValueError(f"look must be one of {', '.join(LOOKS)}, not {look!r}")
    room = int(rng.choice(ROOMS[split]))
    spec = SceneSpec(room=room, seed=int(rng.integers(1 << 31)), textureless=textureless, look=look)
    for _ in range(int(rng.integers(2, 4))):
        spec.lights.append(
            Light(
                pos=[float(rng.uniform(-1.5, 1.5)), float(rng.uniform(-1.5, 1.5)), float(rng.uniform(1.8, 2.4))],
                diffuse=[float(v) for v in rng.uniform(0.35, 0.6) * (1 + rng.uniform(-0.1, 0.1, 3))],
            )
        )
    # clutter on the far and side edges of the table, and furniture along the walls
    for _ in range(int(rng.integers(4, 8))):
        side = rng.integers(3)
        if side == 0:
            x, y = rng.uniform(-0.5, 0.5), rng.uniform(0.28, 0.35)
        else:
            x, y = (1 if side == 1 else -1) * rng.uniform(0.35, 0.52), rng.uniform(-0.3, 0.35)
        h = rng.uniform(0.03, 0.12)
        spec.clutter.append(
            Clutter(
                shape=str(rng.choice(["box", "cylinder"])),
                pos=[float(x), float(y), TABLE_TOP + h],
                size=[float(rng.uniform(0.025, 0.05)), float(rng.uniform(0.025, 0.05)), float(h)],
                yaw=float(rng.uniform(0, np.pi)),
                texture_seed=int(rng.integers(1 << 31)),
            )
        )
    for _ in range(int(rng.integers(3, 6))):
        a = rng.uniform(0, 2 * np.pi)
        r = rng.uniform(1.2, 1.7)
        h = rng.uniform(0.2, 0.7)
        spec.clutter.append(
            Clutter(
                shape="box",
                pos=[float(r * np.cos(a)), float(r * np.sin(a)), float(h)],
                size=[float(rng.uniform(0.15, 0.3)), float(rng.uniform(0.15, 0.3)), float(h)],
                yaw=float(a),
                texture_seed=int(rng.integers(1 << 31)),
            )
        )
    spec.flat_colours = {k: [float(v) for v in rng.uniform(0.3, 0.8, 3)] for k in ("floor", "wall", "table", "clutter")}
    return spec


@lru_cache(maxsize=8)
def _room_textures(room: int, look: str = "studio") -> dict[str, bytes]:
    """The room's surfaces; the same for every episode in the room, so they are cached."""
    rng = np.random.default_rng(10_000 + room)
    out = {"floor.png": textures.png_bytes(textures.wood(rng, 512))}
    if look != "studio":  # the home looks share walls and floor; the lived-in table is in use
        for i in range(4):
            out[f"wall{i}.png"] = textures.png_bytes(textures.painted(rng, 768))
        table = textures.home_table if look == "home" else textures.lived_in_table
        out["table.png"] = textures.png_bytes(table(rng, 1024))
        return out
    for i in range(4):
        out[f"wall{i}.png"] = textures.png_bytes(textures.textured(rng, 768, shapes=500))
    out["table.png"] = textures.png_bytes(textures.textured(rng, 1024, shapes=1500))
    return out


def _rgba(c: list[float], a: float = 1.0) -> str:
    return " ".join(f"{v:.4f}" for v in [*c, a])


def _vec(v) -> str:
    return " ".join(f"{float(x):.6f}" for x in v)


def _object_xml(o: ObjectSpec, index: int) -> str:
    name = f"obj{index}"
    z = TABLE_TOP + o.half_height + 0.0005
    euler = f"0 0 {o.yaw:.6f}"
    common = f'rgba="{_rgba(o.rgba[:3])}" friction="{o.friction:.3f} 0.01 0.001" condim="4" solref="0.004 1"'
    if o.shape == "box":
        geoms = f'<geom name="{name}" type="box" size="{_vec(o.size)}" mass="{o.mass:.5f}" {common}/>'
    elif o.shape == "cylinder":
        geoms = (
            f'<geom name="{name}" type="cylinder" size="{o.size[0]:.5f} {o.size[2]:.5f}" mass="{o.mass:.5f}" {common}/>'
        )
    else:  # mug: a cylinder with a handle
        r, h = o.size[0], o.size[2]
        geoms = (
            f'<geom name="{name}" type="cylinder" size="{r:.5f} {h:.5f}" mass="{0.85 * o.mass:.5f}" {common}/>'
            f'<geom name="{name}_handle" type="box" pos="{r + 0.008:.5f} 0 0" size="0.008 0.004 {0.6 * h:.5f}" '
            f'mass="{0.15 * o.mass:.5f}" {common}/>'
        )
    return (
        f'<body name="{name}" pos="{o.xy[0]:.6f} {o.xy[1]:.6f} {z:.6f}" euler="{euler}">'
        f'<freejoint name="{name}_free"/>{geoms}</body>'
    )


def _tool_xml() -> str:
    fx, fy, fz = FINGER_HALF
    fingers = []
    for side, sign in (("left", -1), ("right", 1)):
        fingers.append(
            f'<body name="finger_{side}" pos="{sign * FINGER_GAP0:.4f} {FINGER_Y} {FINGER_CENTRE_Z}">'
            f'<joint name="finger_{side}" type="slide" axis="{sign} 0 0" range="0 {FINGER_TRAVEL}" damping="2" armature="0.01"/>'
            f'<geom name="finger_{side}" type="box" size="{fx} {fy} {fz}" mass="0.02" rgba="0.12 0.12 0.13 1" '
            f'friction="1.5 0.02 0.002" condim="4" solref="0.004 1"/>'
            f'<geom name="pad_{side}" type="box" pos="{-sign * (fx + 0.0008):.4f} 0 {fz - 0.012:.4f}" size="0.0008 {fy * 0.9:.4f} 0.012" '
            f'rgba="0.85 0.45 0.1 1" contype="0" conaffinity="0" mass="0.001"/>'
            f'<site name="tip_{side}" pos="0 0 {TIP_Z - FINGER_CENTRE_Z:.4f}" size="0.002"/>'
            "</body>"
        )
    # The hand is a mocap body; the tool is a free body welded to it. (Children of a mocap body
    # move without velocity, so contacts would get no friction and grasps would slip.)
    return (
        '<body name="hand" mocap="true" pos="0 -0.5 1.1"/>'
        '<body name="tool" pos="0 -0.5 1.1" gravcomp="1">'
        '<freejoint name="tool_free"/>'
        '<inertial pos="0 0.03 0.1" mass="0.4" diaginertia="0.004 0.004 0.0005"/>'
        f'<camera name="grabber" pos="0 0 0" xyaxes="1 0 0 0 -1 0" fovy="{FOVY_DEG:.2f}"/>'
        f'<geom name="stick" type="capsule" fromto="0 {STICK_Y} {STICK_FROM_Z} 0 {STICK_Y} {STICK_TO_Z}" size="{STICK_RADIUS}" '
        'rgba="0.55 0.56 0.6 1" contype="0" conaffinity="0"/>'
        f'<geom name="jaw" type="box" pos="0 {FINGER_Y + 0.002} {STICK_TO_Z}" size="0.03 0.006 0.012" rgba="0.2 0.2 0.22 1" '
        'contype="0" conaffinity="0"/>'
        '<site name="tcp" pos="0 0.055 0.36" size="0.002"/>' + "".join(fingers) + "</body>"
    )


def build_mjcf(
    spec: SceneSpec, *, timestep: float, width: int, height: int, samples: int = 2
) -> tuple[str, dict[str, bytes]]:
    """The scene as an MJCF string and the PNG assets it names."""
    assets: dict[str, bytes] = {}
    xml_assets: list[str] = []
    if spec.textureless:
        fc = spec.flat_colours
        mats = {
            "floor": f'<material name="floor" rgba="{_rgba(fc["floor"])}"/>',
            "table": f'<material name="table" rgba="{_rgba(fc["table"])}"/>',
        }
        for i in range(4):
            mats[f"wall{i}"] = f'<material name="wall{i}" rgba="{_rgba(fc["wall"])}"/>'
        xml_assets += mats.values()
    else:
        assets.update(_room_textures(spec.room, spec.look))
        xml_assets.append('<texture name="floor" type="2d" file="floor.png"/>')
        xml_assets.append('<material name="floor" texture="floor" texrepeat="4 4"/>')
        for i in range(4):
            xml_assets.append(f'<texture name="wall{i}" type="2d" file="wall{i}.png"/>')
            xml_assets.append(f'<material name="wall{i}" texture="wall{i}" texrepeat="1 1"/>')
        xml_assets.append('<texture name="table" type="2d" file="table.png"/>')
        xml_assets.append('<material name="table" texture="table" texrepeat="1 1"/>')
    clutter_xml = []
    for i, c in enumerate(spec.clutter):
        mat = f"clutter{i}"
        if spec.textureless:
            xml_assets.append(f'<material name="{mat}" rgba="{_rgba(spec.flat_colours["clutter"])}"/>')
        else:
            fname = f"clutter{i}.png"
            crng = np.random.default_rng(c.texture_seed)
            surface = (
                textures.home_object(crng, 128) if spec.look != "studio" else textures.textured(crng, 128, shapes=25)
            )
            assets[fname] = textures.png_bytes(surface)
            xml_assets.append(f'<texture name="{mat}" type="cube" file="{fname}"/>')
            xml_assets.append(f'<material name="{mat}" texture="{mat}"/>')
        size = _vec(c.size) if c.shape == "box" else f"{c.size[0]:.5f} {c.size[2]:.5f}"
        clutter_xml.append(
            f'<geom name="clutter{i}" type="{c.shape}" pos="{_vec(c.pos)}" euler="0 0 {c.yaw:.5f}" size="{size}" material="{mat}"/>'
        )
    W, H = TABLE_HALF
    walls = [
        # xyaxes: the plane's x along the wall, y up, so its normal faces into the room
        ("wall0", (0, ROOM_HALF, WALL_HEIGHT / 2), "1 0 0 0 0 1"),
        ("wall1", (0, -ROOM_HALF, WALL_HEIGHT / 2), "-1 0 0 0 0 1"),
        ("wall2", (ROOM_HALF, 0, WALL_HEIGHT / 2), "0 -1 0 0 0 1"),
        ("wall3", (-ROOM_HALF, 0, WALL_HEIGHT / 2), "0 1 0 0 0 1"),
    ]
    walls_xml = "".join(
        f'<geom name="{n}" type="plane" pos="{_vec(p)}" xyaxes="{z}" size="{ROOM_HALF} {WALL_HEIGHT / 2} 0.1" material="{n}" contype="0" conaffinity="0"/>'
        for n, p, z in walls
    )
    lights_xml = "".join(
        f'<light pos="{_vec(li.pos)}" dir="{_vec(-np.array(li.pos) / np.linalg.norm(li.pos))}" diffuse="{_vec(li.diffuse)}" '
        'specular="0.1 0.1 0.1" castshadow="false" attenuation="1 0 0"/>'
        for li in spec.lights
    )
    legs = "".join(
        f'<geom type="box" pos="{sx * (W - 0.04):.3f} {sy * (H - 0.04):.3f} {(TABLE_TOP - 0.03) / 2:.4f}" '
        f'size="0.025 0.025 {(TABLE_TOP - 0.03) / 2:.4f}" rgba="0.3 0.25 0.2 1" contype="0" conaffinity="0"/>'
        for sx in (-1, 1)
        for sy in (-1, 1)
    )
    target_xml = ""
    if spec.target is not None:
        target_xml = (
            f'<geom name="target" type="cylinder" pos="{spec.target[0]:.6f} {spec.target[1]:.6f} {TABLE_TOP + 0.0004:.5f}" '
            f'size="{TARGET_RADIUS} 0.0004" rgba="0.85 0.05 0.05 1" contype="0" conaffinity="0"/>'
        )
    objects_xml = "".join(_object_xml(o, i) for i, o in enumerate(spec.objects))
    xml = f"""<mujoco model="demoat">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep:.8f}" cone="elliptic" impratio="10" noslip_iterations="3"/>
  <visual>
    <global offwidth="{max(width, 64)}" offheight="{max(height, 64)}"/>
    <quality offsamples="{samples}"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.25 0.25 0.25" specular="0 0 0"/>
    <map znear="0.01" zfar="20"/>
  </visual>
  <asset>{"".join(xml_assets)}</asset>
  <worldbody>
    {lights_xml}
    <geom name="floor" type="plane" size="{ROOM_HALF} {ROOM_HALF} 0.1" material="floor"/>
    {walls_xml}
    <body name="table" pos="0 0 0">
      <geom name="table_top" type="box" pos="0 0 {TABLE_TOP - 0.015}" size="{W} {H} 0.015" rgba="0.35 0.3 0.25 1" friction="0.6 0.01 0.001"/>
      <geom name="table_cloth" type="plane" pos="0 0 {TABLE_TOP + 0.0002}" size="{W} {H} 0.01" material="table" contype="0" conaffinity="0"/>
      {legs}
    </body>
    {"".join(clutter_xml)}
    {target_xml}
    {objects_xml}
    {_tool_xml()}
  </worldbody>
  <equality>
    <weld name="grip" body1="tool" body2="hand" relpose="0 0 0 1 0 0 0" solref="0.005 1" solimp="0.95 0.99 0.001"/>
  </equality>
  <actuator>
    <position name="finger_left" joint="finger_left" kp="300" kv="8" ctrlrange="0 {FINGER_TRAVEL}" forcerange="-25 25"/>
    <position name="finger_right" joint="finger_right" kp="300" kv="8" ctrlrange="0 {FINGER_TRAVEL}" forcerange="-25 25"/>
  </actuator>
</mujoco>"""
    return xml, assets
