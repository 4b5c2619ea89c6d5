"""Foxglove-native channels of a demo file: what Foxglove's 3D and plot panels draw without a converter.

Why: a demo opened in Foxglove should show the hand moving, the block and its goal, and the joints by
name, and that needs Foxglove's own message types, described by their published JSON schemas (vendored
verbatim under `schemas/foxglove/`, see its README; the Python SDK ships them as protobuf only). The
`/step` channel stays the exact record; these channels are drawn from it, so they add no information and
their numbers are rounded to 1 µm / 1 µrad to keep files small.

Channels (message encoding `json`, schema encoding `jsonschema`), one message per state s_0..s_T:
  /tf            foxglove.FrameTransforms: world -> forearm (the mount), then every link in its parent's
                 frame, turned by its joint angle (the kinematic table, `shadowhand_env.kinematics`)
  /scene         foxglove.SceneUpdate: the block (a cube at the achieved goal) and the target (a
                 translucent cube at the goal orientation, beside the palm); at s_0 also the hand's
                 collision primitives, frame-locked to the link frames of /tf, so they follow the joints
  /joint_states  foxglove.JointStates: the 24 joints by name, position and velocity (observation[:48])
The hand channels (/tf, /joint_states, the hand geometry) need the hand's observation layout (61 values,
7-d goals); files of other goal envs (the learner's Fetch recordings) get /scene with the two goals only.
Times: every message's `timestamp` is its log time (the episode's creation time + t x the control step).
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

import numpy as np

from shadowhand_env.joints import JOINT_INDEX, JOINT_NAMES, N_JOINTS
from shadowhand_env.kinematics import BODIES, MOUNT_EULER, MOUNT_POSITION
from shadowhand_env.physics import TARGET_OFFSET, TARGET_RGBA
from shadowhand_env.rotations import from_axis_angle, from_euler, multiply, normalize, rotate

SCHEMA_DIR = Path(__file__).parent / "schemas" / "foxglove"
TF_TOPIC = "/tf"
SCENE_TOPIC = "/scene"
JOINT_STATES_TOPIC = "/joint_states"
SCHEMAS = {TF_TOPIC: "FrameTransforms", SCENE_TOPIC: "SceneUpdate", JOINT_STATES_TOPIC: "JointStates"}
WORLD = "world"
HAND_OBS_DIM = 61
BLOCK_HALF_SIZE = 0.025  # m (shadowhand_env.physics.PhysicsConfig.block_half_size)
DECIMALS = 6

_encode = json.JSONEncoder(separators=(",", ":"), allow_nan=False, ensure_ascii=True).encode
_BLOCK_RGBA = {"r": 0.9, "g": 0.5, "b": 0.2, "a": 1.0}
_TARGET_RGBA = dict(zip("rgba", TARGET_RGBA, strict=True))
_HAND_RGBA = {"r": 0.59, "g": 0.59, "b": 0.63, "a": 1.0}
_FOREVER = {"sec": 0, "nsec": 0}
_NO_PRIMITIVES = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")


@cache
def schema(name: str) -> dict:
    """A vendored Foxglove schema by type name ("FrameTransforms", "SceneUpdate", "JointStates")."""
    return json.loads((SCHEMA_DIR / f"{name}.json").read_text())


@cache
def schema_data(name: str) -> bytes:
    """The schema as stored in a file: the published text, minified (whitespace only)."""
    return _encode(schema(name)).encode()


def topics_for(obs_dim: int, goal_dim: int) -> tuple[str, ...]:
    """The Foxglove channels a file of these dimensions gets (see the module docstring)."""
    if obs_dim == HAND_OBS_DIM and goal_dim == 7:
        return (TF_TOPIC, SCENE_TOPIC, JOINT_STATES_TOPIC)
    if goal_dim in (3, 7):
        return (SCENE_TOPIC,)
    return ()


def _stamp(ns: int) -> dict:
    return {"sec": int(ns // 1_000_000_000), "nsec": int(ns % 1_000_000_000)}


def _vec3(v) -> dict:
    return {"x": v[0], "y": v[1], "z": v[2]}


def _quat(q_wxyz) -> dict:
    """Foxglove's quaternion is x,y,z,w (the project's w,x,y,z converts here, at the boundary)."""
    return {"x": q_wxyz[1], "y": q_wxyz[2], "z": q_wxyz[3], "w": q_wxyz[0]}


def _pose(pos, q_wxyz) -> dict:
    return {"position": _vec3(pos), "orientation": _quat(q_wxyz)}


def _r(x: np.ndarray) -> list:
    return np.round(np.asarray(x, dtype=np.float64), DECIMALS).tolist()


def link_transforms(q: np.ndarray) -> list[tuple[str, str, list, list]]:
    """(parent, child, translation (3), rotations (N, 4) w,x,y,z rounded) for joint positions q (N, 24):
    each body in its parent's frame, as the kinematic table places it, turned about its joint axis."""
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    n = q.shape[0]
    out = []
    for b in BODIES:
        if b.parent is None:
            rot = np.broadcast_to(from_euler(np.asarray(MOUNT_EULER, dtype=np.float64)), (n, 4))
            out.append((WORLD, b.name, _r(MOUNT_POSITION), _r(rot)))
            continue
        rot = np.broadcast_to(np.asarray(b.quat, dtype=np.float64), (n, 4))
        if b.joint is not None:
            axis = np.broadcast_to(np.asarray(b.axis, dtype=np.float64), (n, 3))
            rot = multiply(rot, from_axis_angle(axis, q[:, JOINT_INDEX[b.joint]]))
        out.append((b.parent, b.name, _r(b.pos), _r(normalize(rot))))
    return out


def _entity(stamp: dict, frame_id: str, entity_id: str, *, frame_locked: bool = False, **primitives) -> dict:
    body = {"timestamp": stamp, "frame_id": frame_id, "id": entity_id, "lifetime": _FOREVER,
            "frame_locked": frame_locked, "metadata": []}  # fmt: skip
    for key in _NO_PRIMITIVES:
        body[key] = primitives.get(key, [])
    return body


def _cube(pos, q_wxyz, half: float, color: dict) -> dict:
    return {"pose": _pose(pos, q_wxyz), "size": _vec3([2 * half] * 3), "color": color}


def hand_entities(stamp: dict) -> list[dict]:
    """The hand's collision primitives (boxes; capsules as a cylinder and two spheres), one entity per
    link in that link's frame, frame-locked: drawn once, they move with the /tf transforms."""
    out = []
    for b in BODIES:
        cubes, cylinders, spheres = [], [], []
        for s in b.shapes:
            q = np.asarray(s.quat, dtype=np.float64)
            if s.kind == "box":
                size = [2 * v for v in s.size]
                cubes.append({"pose": _pose(list(s.pos), q), "size": _vec3(size), "color": _HAND_RGBA})
            elif s.kind == "capsule":
                r, half = s.size
                cylinders.append({"pose": _pose(list(s.pos), q), "size": _vec3([2 * r, 2 * r, 2 * half]),
                                  "bottom_scale": 1.0, "top_scale": 1.0, "color": _HAND_RGBA})  # fmt: skip
                for sign in (-1.0, 1.0):
                    end = np.asarray(s.pos) + rotate(q, np.array([0.0, 0.0, sign * half]))
                    spheres.append({"pose": _pose(_r(end), [1.0, 0.0, 0.0, 0.0]), "size": _vec3([2 * r] * 3),
                                    "color": _HAND_RGBA})  # fmt: skip
        if cubes or cylinders or spheres:
            out.append(_entity(stamp, b.name, f"hand/{b.name}", frame_locked=True, cubes=cubes,
                               cylinders=cylinders, spheres=spheres))  # fmt: skip
    return out


def messages(
    times_ns: np.ndarray, observations: np.ndarray, achieved: np.ndarray, desired: np.ndarray
) -> dict[str, list[str]]:
    """Encoded messages per Foxglove channel, one per state (rows of the arrays: s_0..s_T)."""
    obs = np.asarray(observations, dtype=np.float64)
    ag = np.asarray(achieved, dtype=np.float64)
    dg = np.asarray(desired, dtype=np.float64)
    n, goal_dim = len(obs), ag.shape[1]
    topics = topics_for(obs.shape[1], goal_dim)
    stamps = [_stamp(int(t)) for t in times_ns]
    out: dict[str, list[str]] = {}
    # /tf and /joint_states are the bulk (25 transforms, 24 joints a state): their JSON is put together from
    # pre-encoded pieces, the same text `_encode` gives for the dicts (a test checks), ~3x faster.
    stamp_text = [_encode(st) for st in stamps]
    if TF_TOPIC in topics:
        links = [(_encode({"parent_frame_id": p, "child_frame_id": c, "translation": _vec3(tr)})[1:-1], rot)
                 for p, c, tr, rot in link_transforms(obs[:, :N_JOINTS])]  # fmt: skip
        out[TF_TOPIC] = [
            '{"transforms":['
            + ",".join(f'{{"timestamp":{stamp_text[i]},{head},"rotation":{{"x":{r[1]!r},"y":{r[2]!r},"z":{r[3]!r},'
                       f'"w":{r[0]!r}}}}}' for head, rot in links for r in (rot[i],))
            + "]}"
            for i in range(n)
        ]  # fmt: skip
    if JOINT_STATES_TOPIC in topics:
        q, dq = _r(obs[:, :N_JOINTS]), _r(obs[:, N_JOINTS : 2 * N_JOINTS])
        names = [_encode(name) for name in JOINT_NAMES]
        out[JOINT_STATES_TOPIC] = [
            f'{{"timestamp":{stamp_text[i]},"joints":['
            + ",".join(f'{{"name":{nm},"position":{q[i][j]!r},"velocity":{dq[i][j]!r}}}' for j, nm in enumerate(names))
            + "]}"
            for i in range(n)
        ]  # fmt: skip
    if SCENE_TOPIC in topics:
        identity = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        rotation = goal_dim == 7
        block_q = _r(ag[:, 3:7]) if rotation else identity.tolist()
        target_q = _r(dg[:, 3:7]) if rotation else identity.tolist()
        block_p = _r(ag[:, :3])
        target_p = _r(dg[:, :3] + (np.asarray(TARGET_OFFSET) if rotation else 0.0))
        h = BLOCK_HALF_SIZE
        rows = []
        for i in range(n):
            entities = [
                _entity(stamps[i], WORLD, "block", cubes=[_cube(block_p[i], block_q[i], h, _BLOCK_RGBA)]),
                _entity(stamps[i], WORLD, "target", cubes=[_cube(target_p[i], target_q[i], h, _TARGET_RGBA)]),
            ]
            if i == 0 and TF_TOPIC in topics:
                entities += hand_entities(stamps[0])
            rows.append(_encode({"deletions": [], "entities": entities}))
        out[SCENE_TOPIC] = rows
    return out
