"""The 3D test bed of a recording, read from the compiled model: entity paths, geoms, rotor hinges.

Every geom is read from the compiled model (``Plant.model``: geom_type/size/pos/quat/rgba, body
tree), so the 3D view and the MJCF cannot disagree. Entity paths mirror the body tree
(``world/<body>/<child body>/<geom name>``); the world body's geoms go under ``world/stand``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import mujoco
import numpy as np
import rerun as rr

from .. import quat
from .layout import DESIRED, FRAME_BODY, GHOST_INFLATE, GHOST_PAD, GHOST_RGBA, STAND, THRUST_RGB, WORLD


def _rgba8(rgba) -> tuple[int, int, int, int]:
    return tuple(int(round(255 * min(1.0, max(0.0, float(c))))) for c in rgba)  # type: ignore[return-value]


def body_paths(model: mujoco.MjModel) -> dict[int, str]:
    """Entity path of every body, mirroring the body tree; the world body is ``world``."""
    paths = {0: WORLD}
    for b in range(1, model.nbody):  # MuJoCo orders parents before children
        name = model.body(b).name or f"body{b}"
        paths[b] = f"{paths[int(model.body_parentid[b])]}/{rr.escape_entity_path_part(name)}"
    return paths


def geom_archetype(model: mujoco.MjModel, g: int, rgba=None):
    """The Rerun archetype of geom g in its body's frame, or None for a type not drawn."""
    kind = model.geom_type[g]
    size = model.geom_size[g]
    pos = [model.geom_pos[g]]
    rot = [rr.Quaternion(xyzw=quat.to_xyzw(model.geom_quat[g]))]
    color = [rgba if rgba is not None else _rgba8(model.geom_rgba[g])]
    solid = rr.components.FillMode.Solid
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return rr.Boxes3D(half_sizes=[size], centers=pos, quaternions=rot, colors=color, fill_mode=solid)
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], centers=pos, quaternions=rot, colors=color, fill_mode=solid)
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], centers=pos, quaternions=rot, colors=color, fill_mode=solid)
    if kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        return rr.Ellipsoids3D(half_sizes=[size], centers=pos, quaternions=rot, colors=color, fill_mode=solid)
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]], translations=pos, quaternions=rot, colors=color)
    return None


def visible_geoms(model: mujoco.MjModel) -> list[int]:
    """What MuJoCo's viewer shows by default: groups 0..2, not fully transparent."""
    return [g for g in range(model.ngeom) if model.geom_group[g] <= 2 and model.geom_rgba[g][3] > 0]


@dataclass(frozen=True)
class Rotor:
    path: str  # entity path of the rotor body
    pos: np.ndarray  # (3,) float32, its translation in the frame
    axis: np.ndarray  # (3,) unit hinge axis
    rest: np.ndarray | None  # rest orientation quat_wxyz in the frame, None for the identity


@dataclass(frozen=True)
class Scene:
    """What the sink needs from the compiled model, and the static 3D content built from it once."""

    frame_path: str
    frame_pos: np.ndarray  # (3,) float32, the pivot in the world
    rotors: tuple[Rotor, ...]  # rotors 1..4
    static: tuple  # (entity path, archetype) pairs, logged static

    @property
    def thrust_path(self) -> str:
        return f"{self.frame_path}/thrust"


@lru_cache(maxsize=16)
def scene(plant) -> Scene:
    """The 3D test bed of a compiled plant, built once per plant."""
    m = plant.model
    paths = body_paths(m)
    frame_id = int(m.body(FRAME_BODY).id)
    frame_path = paths[frame_id]
    rotor_ids = [int(m.body(f"rotor{i}").id) for i in range(1, 5)]
    rotors = []
    for b in rotor_ids:
        joint = int(m.body_jntadr[b])
        axis = np.array(m.jnt_axis[joint] if m.body_jntnum[b] > 0 else (0.0, 0.0, 1.0), dtype=float)
        body_quat = np.asarray(m.body_quat[b], dtype=float)  # wxyz, rest orientation in the frame
        rest = None if np.allclose(body_quat, (1.0, 0.0, 0.0, 0.0)) else body_quat
        rotors.append(Rotor(paths[b], np.asarray(m.body_pos[b], dtype=np.float32), axis / np.linalg.norm(axis), rest))
    origins = []  # thrust arrows start at the thrust sites, lifted above the propeller tops
    for i, b in enumerate(rotor_ids, start=1):
        site = np.array(m.site_pos[m.site(f"thrust{i}").id], dtype=float)
        tops = [m.geom_pos[g][2] + m.geom_size[g][2] for g in range(m.ngeom) if m.geom_bodyid[g] == b]
        site[2] += (max(tops) if tops else 0.0) + 0.005
        origins.append(site)

    static: list = [(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP)]
    for g in visible_geoms(m):
        b = int(m.geom_bodyid[g])
        arch = geom_archetype(m, g)
        if arch is not None:
            static.append((f"{STAND if b == 0 else paths[b]}/{rr.escape_entity_path_part(m.geom(g).name or f'geom{g}')}", arch))
    for b in range(1, m.nbody):  # bodies without a joint (none in hover.xml): their pose once
        if m.body_jntnum[b] == 0 and b != frame_id and b not in rotor_ids:
            static.append((paths[b], rr.Transform3D(translation=m.body_pos[b], quaternion=rr.Quaternion(xyzw=quat.to_xyzw(m.body_quat[b])))))
    static.append((DESIRED, rr.TransformAxes3D(0.3)))
    for g in visible_geoms(m):
        if m.geom_bodyid[g] == frame_id and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            ghost = rr.Boxes3D(
                half_sizes=[np.asarray(m.geom_size[g]) * GHOST_INFLATE + GHOST_PAD],
                centers=[m.geom_pos[g]],
                quaternions=[rr.Quaternion(xyzw=quat.to_xyzw(m.geom_quat[g]))],
                colors=[GHOST_RGBA],
                fill_mode=rr.components.FillMode.Solid,
            )
            static.append((f"{DESIRED}/ghost/{rr.escape_entity_path_part(m.geom(g).name or f'geom{g}')}", ghost))
    static.append(
        (
            f"{frame_path}/thrust",
            # no static vectors: static data would hide the per-row ones
            rr.Arrows3D.from_fields(origins=np.array(origins), colors=[THRUST_RGB] * 4, radii=[0.006], labels=["F1", "F2", "F3", "F4"], show_labels=False),
        )
    )
    return Scene(frame_path, np.asarray(m.body_pos[frame_id], dtype=np.float32), tuple(rotors), tuple(static))
