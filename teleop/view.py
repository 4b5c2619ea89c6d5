"""The rerun drawing of the simulated scene, one module for `sagail replay` and the live view of `sagail record`.

Why it is built this way:
- The hand is drawn from the kinematic table (`shadowhand_env.kinematics.BODIES`), the same one the URDF
  is generated from, with forward kinematics batched in numpy: no physics client needed (a test checks it
  against PyBullet's `link_poses`). The shapes of each link are prepared once (`link_shapes`) and drawn
  two ways from the same numbers: a stored episode as one Transform3D column per link (every link a flat
  child of `<root>/hand` carrying its world pose, readable on its own in the .rrd) over static link
  geometry; a live step as all capsules and boxes in world coordinates in two `log` calls, because 30
  per-link logs cost ~4.6 ms a step here and the live view has a 40 ms control period to share.
- Bulk data goes through `rr.send_columns` (one call per entity per episode): a 100-step episode is
  logged in a few tens of milliseconds, where per-step `rr.log` manages ~440 steps/s.
- Timelines: `step` is the index t of the state s_t (t = 0..T) and `time` the same in seconds at the
  control rate. Quantities produced by action a_t (reward, is_success, the hold counter, the command) are
  stamped t + 1, where their effect is shown; the source frame that drove a_t is stamped t. `source_time`
  (seconds since the first frame) is the source's own clock, on the Leap entities, where there are frames.

Entities of a stored episode, under /<episode_id>:
  hand/<link>              Transform3D (world pose) per step; hand/<link>/capsules|boxes static geometry
  block                    Transform3D per step; block/cube static Boxes3D
  target                   Transform3D per step (goal orientation, shown beside the palm); target/cube
  leap/points, leap/bones  the raw Leap skeleton (m, Leap axes turned to world z-up, beside the hand)
  series/goal_distance     rad, d(achieved, desired) at every state s_t
  series/success, series/hold_steps, series/reward   after each action (steps 1..T)
  joints/<NAME>/actual     observation[:24] at every state; joints/<NAME>/commanded (what the motors got,
                           from the action); joints/<NAME>/retargeted (the file's joint targets, if any)
  camera                   EncodedImage (JPEG) per step, with --camera
  info                     TextDocument: the episode's metadata
The live view (`LiveView`), under /live, on the session's own `step` and `time` timelines: hand/capsules,
hand/boxes (world), block, target, leap/points, leap/bones, series/{goal,hold,counts,stream} and `status`
(a TextLog row every control step, the reset and pause ticks included).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from shadowhand_env import joints as J
from shadowhand_env.files import partial_path
from shadowhand_env.goals import rotation_distance
from shadowhand_env.kinematics import BODIES, MOUNT_EULER, MOUNT_POSITION
from shadowhand_env.rotations import from_axis_angle, from_euler, multiply, normalize, rotate
from teleop.episodes import Episode
from teleop.errors import RecordError
from teleop.timing import CONTROL_PERIOD_S

APP_ID = "goal-sagail-replay"
DEFAULT_JOINTS = ("WRJ1", "FFJ2", "MFJ2", "RFJ2", "LFJ2", "THJ4", "THJ1")
BLOCK_HALF_SIZE = 0.025  # m (shadowhand_env.physics.PhysicsConfig.block_half_size)
TARGET_OFFSET = np.array([0.12, 0.0, 0.0])  # m: the target cube sits beside the palm, not inside the block
# Leap (x right, y up, z toward the user; mm) -> world (z up, the user facing -y): x -> -x, y -> z, z -> y.
LEAP_TO_WORLD = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
LEAP_OFFSET = np.array([0.3, 0.05, -0.2])  # m: where the Leap device sits, so a hovering hand is beside ours

_HAND_RGBA = (150, 150, 160, 255)
_DISTAL_RGBA = (205, 205, 210, 255)
_BLOCK_RGBA = (230, 128, 50, 255)
_TARGET_RGBA = (60, 200, 90, 90)


# ------------------------------------------------------------------------------------------ kinematics


def forward_kinematics(q: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """World pose of every body frame for joint positions q (N, 24) -> {link: (pos (N,3), quat (N,4))}.

    Quaternions w,x,y,z. The forearm is the fixed base at the env's mount pose; each body's frame is its
    parent's, moved by the table's (pos, rot), then turned about its joint axis by the joint angle.
    """
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    n = q.shape[0]
    base_q = np.broadcast_to(from_euler(np.asarray(MOUNT_EULER)), (n, 4))
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for b in BODIES:
        if b.parent is None:
            out[b.name] = (np.broadcast_to(np.asarray(MOUNT_POSITION, float), (n, 3)).copy(), base_q.copy())
            continue
        pp, pq = out[b.parent]
        pos = pp + rotate(pq, np.broadcast_to(np.asarray(b.pos, float), (n, 3)))
        quat = multiply(pq, np.broadcast_to(np.asarray(b.quat, float), (n, 4)))
        if b.joint is not None:
            axis = np.broadcast_to(np.asarray(b.axis, float), (n, 3))
            quat = multiply(quat, from_axis_angle(axis, q[:, J.JOINT_INDEX[b.joint]]))
        out[b.name] = (pos, normalize(quat))
    return out


def _xyzw(q_wxyz: np.ndarray) -> np.ndarray:
    """Rerun wants x,y,z,w (the project's only other quaternion order, besides pybullet's)."""
    return np.ascontiguousarray(np.concatenate([q_wxyz[..., 1:], q_wxyz[..., :1]], axis=-1))


# --------------------------------------------------------------------------------------------- leap


def leap_to_world(p_mm) -> np.ndarray:
    """Leap device positions (mm) -> world metres, beside the simulated hand."""
    return LEAP_OFFSET + (np.asarray(p_mm, dtype=np.float64) * 1e-3) @ LEAP_TO_WORLD.T


def hand_skeleton(frame) -> tuple[np.ndarray, list[np.ndarray]]:
    """One HandFrame -> joint points (K, 3) in world metres and bone polylines (one per digit + the
    knuckles). Missing joints (NaN carp on some formats) are left out."""
    pts: list[np.ndarray] = []
    strips: list[np.ndarray] = []
    for hand in frame.hands if frame is not None else ():
        knuckles = []
        pts.append(hand.palm_position[None])
        for digit in hand.digits:
            j = digit.joints[np.isfinite(digit.joints).all(axis=1)]
            if len(j):
                pts.append(j)
            if len(j) >= 2:
                strips.append(j)
            if np.isfinite(digit.joints[1]).all():
                knuckles.append(digit.joints[1])
        if len(knuckles) >= 2:
            strips.append(np.array(knuckles))
    return (leap_to_world(np.concatenate(pts)) if pts else np.zeros((0, 3))), [leap_to_world(s) for s in strips]


def leap_skeleton(frames: Sequence[dict | None]) -> tuple[list[np.ndarray], list[list[np.ndarray]]]:
    """Per protocol-6 frame dict: `hand_skeleton` of it (Leap axes turned into the world's z-up ones and
    placed at `LEAP_OFFSET`, beside the simulated hand)."""
    from teleop.leap import frame_from_dict

    points, bones = [], []
    for d in frames:
        pts, strips = hand_skeleton(frame_from_dict(d, keep_raw=False)[0] if d else None)
        points.append(pts)
        bones.append(strips)
    return points, bones


# -------------------------------------------------------------------------------------------- logging


@dataclass
class ReplayEpisode:
    """An Episode with what only the replay needs: its raw source frames and an entity name."""

    episode: Episode
    name: str
    source_frames: list[dict] | None = None  # /source_frame messages: t, timestamp_us, frame


@dataclass(frozen=True)
class LinkShapes:
    """A link's primitives in its own frame, as rerun draws them (capsules start at one end)."""

    link: str
    color: tuple[int, int, int, int]
    capsule_starts: np.ndarray  # (C, 3)
    capsule_quats: np.ndarray  # (C, 4) w,x,y,z
    capsule_lengths: np.ndarray  # (C,)
    capsule_radii: np.ndarray  # (C,)
    box_centers: np.ndarray  # (B, 3)
    box_quats: np.ndarray  # (B, 4) w,x,y,z
    box_half_sizes: np.ndarray  # (B, 3)


@lru_cache(maxsize=1)
def link_shapes() -> tuple[LinkShapes, ...]:
    """Every body's primitives from the kinematic table (MuJoCo capsules are centred on pos with a
    half-length along local z; rerun's start at one end)."""
    out = []
    for b in BODIES:
        caps = [s for s in b.shapes if s.kind == "capsule"]
        boxes = [s for s in b.shapes if s.kind == "box"]
        cq = np.array([s.quat for s in caps], float).reshape(-1, 4)
        halves = np.array([s.size[1] for s in caps], float)
        ends = rotate(cq, np.c_[0 * halves, 0 * halves, halves])
        starts = np.array([s.pos for s in caps], float).reshape(-1, 3) - ends
        out.append(
            LinkShapes(
                link=b.name,
                color=_DISTAL_RGBA if b.name.endswith("distal") else _HAND_RGBA,
                capsule_starts=starts.reshape(-1, 3),
                capsule_quats=cq,
                capsule_lengths=2 * halves,
                capsule_radii=np.array([s.size[0] for s in caps], float),
                box_centers=np.array([s.pos for s in boxes], float).reshape(-1, 3),
                box_quats=np.array([s.quat for s in boxes], float).reshape(-1, 4),
                box_half_sizes=np.array([s.size for s in boxes], float).reshape(-1, 3),
            )
        )
    return tuple(out)


def _static_geometry(rec, root: str) -> None:
    """The hand's primitives in each link's own frame (static; the link transforms animate them)."""
    import rerun as rr

    for sh in link_shapes():
        if len(sh.capsule_radii):
            rec.log(
                f"{root}/{sh.link}/capsules",
                rr.Capsules3D(
                    lengths=sh.capsule_lengths,
                    radii=sh.capsule_radii,
                    translations=sh.capsule_starts,
                    quaternions=_xyzw(sh.capsule_quats),
                    colors=[sh.color] * len(sh.capsule_radii),
                ),
                static=True,
            )
        if len(sh.box_half_sizes):
            rec.log(
                f"{root}/{sh.link}/boxes",
                rr.Boxes3D(
                    half_sizes=sh.box_half_sizes,
                    centers=sh.box_centers,
                    quaternions=_xyzw(sh.box_quats),
                    colors=[sh.color] * len(sh.box_half_sizes),
                    fill_mode="solid",
                ),
                static=True,
            )


def _qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)  # fmt: skip


def _qrot(q, v):
    w, ux, uy, uz = q
    tx, ty, tz = 2.0 * (uy * v[2] - uz * v[1]), 2.0 * (uz * v[0] - ux * v[2]), 2.0 * (ux * v[1] - uy * v[0])
    return (
        v[0] + w * tx + (uy * tz - uz * ty),
        v[1] + w * ty + (uz * tx - ux * tz),
        v[2] + w * tz + (ux * ty - uy * tx),
    )


@lru_cache(maxsize=1)
def _fk_table():
    """Per body (name, parent, pos, quat, unit axis, joint index) as Python floats: one configuration's FK
    in plain arithmetic costs ~0.2 ms where the batched numpy one pays ~0.3 ms of call overhead a body."""
    rows = []
    for b in BODIES:
        axis = None
        if b.joint is not None:
            ax = np.asarray(b.axis, float)
            axis = tuple(float(x) for x in ax / np.linalg.norm(ax))
        rows.append((b.name, b.parent, tuple(map(float, b.pos)), tuple(map(float, b.quat)), axis,
                     J.JOINT_INDEX[b.joint] if b.joint is not None else None))  # fmt: skip
    base = tuple(float(x) for x in from_euler(np.asarray(MOUNT_EULER)))
    return tuple(rows), tuple(map(float, MOUNT_POSITION)), base


def pose_one(q) -> dict[str, tuple[tuple, tuple]]:
    """`forward_kinematics` for one configuration q (24,): {link: (pos, quat w,x,y,z)} as tuples (the live
    view's per-step FK; a test holds it to the batched one)."""
    import math

    rows, base_p, base_q = _fk_table()
    q = [float(x) for x in q]
    out: dict[str, tuple[tuple, tuple]] = {}
    for name, parent, pos, quat, axis, j in rows:
        if parent is None:
            out[name] = (base_p, base_q)
            continue
        pp, pq = out[parent]
        r = _qrot(pq, pos)
        p = (pp[0] + r[0], pp[1] + r[1], pp[2] + r[2])
        o = _qmul(pq, quat)
        if axis is not None:
            h = 0.5 * q[j]
            sh = math.sin(h)
            o = _qmul(o, (math.cos(h), sh * axis[0], sh * axis[1], sh * axis[2]))
        n = math.sqrt(o[0] * o[0] + o[1] * o[1] + o[2] * o[2] + o[3] * o[3])
        out[name] = (p, (o[0] / n, o[1] / n, o[2] / n, o[3] / n))
    return out


@lru_cache(maxsize=1)
def _primitive_index():
    """Which link each capsule and box belongs to, and their local poses stacked (for one batched compose)."""
    shapes = link_shapes()
    cap_links = [sh.link for sh in shapes for _ in range(len(sh.capsule_radii))]
    box_links = [sh.link for sh in shapes for _ in range(len(sh.box_half_sizes))]
    cat = lambda name, width: np.concatenate([getattr(sh, name).reshape(-1, width) for sh in shapes])  # noqa: E731
    return {
        "cap_links": cap_links,
        "box_links": box_links,
        "capsule_starts": cat("capsule_starts", 3),
        "capsule_quats": cat("capsule_quats", 4),
        "capsule_lengths": np.concatenate([sh.capsule_lengths for sh in shapes]),
        "capsule_radii": np.concatenate([sh.capsule_radii for sh in shapes]),
        "capsule_colors": [sh.color for sh in shapes for _ in range(len(sh.capsule_radii))],
        "box_centers": cat("box_centers", 3),
        "box_quats": cat("box_quats", 4),
        "box_half_sizes": cat("box_half_sizes", 3),
        "box_colors": [sh.color for sh in shapes for _ in range(len(sh.box_half_sizes))],
    }


def world_primitives(q: np.ndarray) -> dict[str, np.ndarray]:
    """The hand at one joint configuration q (24,) as world-frame primitives: capsule starts, quaternions
    (w,x,y,z), lengths, radii, colours; box centres, quaternions, half sizes, colours (the live view)."""
    fk = pose_one(q)
    ix = _primitive_index()
    out = dict(ix)
    for links, at, rot in ((ix["cap_links"], "capsule_starts", "capsule_quats"),
                           (ix["box_links"], "box_centers", "box_quats")):  # fmt: skip
        lp = np.array([fk[k][0] for k in links])
        lq = np.array([fk[k][1] for k in links])
        out[at] = lp + rotate(lq, ix[at])
        out[rot] = multiply(lq, ix[rot])
    return out


def _step_time(steps: np.ndarray) -> list:
    """The `step` timeline and `time` beside it (seconds at the control rate)."""
    import rerun as rr

    steps = np.asarray(steps)
    return [rr.TimeColumn("step", sequence=steps), rr.TimeColumn("time", duration=steps * CONTROL_PERIOD_S)]


def _scalars(rec, entity: str, steps: np.ndarray, values) -> None:
    import rerun as rr

    rec.send_columns(
        entity,
        indexes=_step_time(steps),
        columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)),
    )


def _transforms(rec, entity: str, steps: np.ndarray, pos: np.ndarray, quat_wxyz: np.ndarray) -> None:
    import rerun as rr

    rec.send_columns(
        entity,
        indexes=_step_time(steps),
        columns=rr.Transform3D.columns(translation=np.ascontiguousarray(pos), quaternion=_xyzw(quat_wxyz)),
    )


def hold_counter(successes: np.ndarray) -> np.ndarray:
    """Consecutive successes up to and including each step (the quantity the hold filter thresholds)."""
    s = np.asarray(successes, dtype=bool)
    idx = np.arange(1, s.size + 1)
    last_fail = np.maximum.accumulate(np.where(~s, idx, 0))
    return np.where(s, idx - last_fail, 0)


def log_episode(
    rec,
    item: ReplayEpisode,
    *,
    joints: Sequence[str] = DEFAULT_JOINTS,
    camera: bool = False,
    camera_size: tuple[int, int] = (256, 256),
) -> str:
    """Log one episode under /<name> with columnar sends -> the entity root."""
    import rerun as rr

    ep, root = item.episode, f"/{item.name}"
    obs = np.asarray(ep.observations, dtype=np.float64)
    T = len(ep)
    steps = np.arange(T + 1)
    after = np.arange(1, T + 1)  # where per-action results are stamped

    # Hand: batched FK over all states.
    _static_geometry(rec, f"{root}/hand")
    for link, (pos, quat) in forward_kinematics(obs[:, : J.N_JOINTS]).items():
        _transforms(rec, f"{root}/hand/{link}", steps, pos, quat)

    # Block and target.
    ag = np.asarray(ep.achieved_goals, dtype=np.float64)
    dg = np.asarray(ep.desired_goals, dtype=np.float64)
    dg_states = np.concatenate([dg, dg[-1:]])  # the goal at every state s_0..s_T
    _transforms(rec, f"{root}/block", steps, obs[:, -7:-4], normalize(obs[:, -4:]))
    h = BLOCK_HALF_SIZE
    rec.log(
        f"{root}/block/cube",
        rr.Boxes3D(half_sizes=[[h, h, h]], colors=[_BLOCK_RGBA], fill_mode="solid"),
        static=True,
    )
    _transforms(rec, f"{root}/target", steps, dg_states[:, :3] + TARGET_OFFSET, normalize(dg_states[:, 3:7]))
    rec.log(
        f"{root}/target/cube",
        rr.Boxes3D(half_sizes=[[h, h, h]], colors=[_TARGET_RGBA], fill_mode="solid"),
        static=True,
    )

    # Series.
    _scalars(rec, f"{root}/series/goal_distance", steps, rotation_distance(ag, dg_states))
    succ = np.asarray(ep.successes, dtype=bool)
    _scalars(rec, f"{root}/series/success", after, succ.astype(np.float64))
    _scalars(rec, f"{root}/series/hold_steps", after, hold_counter(succ))
    _scalars(rec, f"{root}/series/reward", after, ep.rewards)
    commanded = J.actuators_to_joints(J.action_to_targets(np.asarray(ep.actions, dtype=np.float64)))
    for name in joints:
        j = J.JOINT_INDEX[name]
        _scalars(rec, f"{root}/joints/{name}/actual", steps, obs[:, j])
        _scalars(rec, f"{root}/joints/{name}/commanded", after, commanded[:, j])
        if ep.joint_targets is not None:
            _scalars(rec, f"{root}/joints/{name}/retargeted", after, ep.joint_targets[:, j])

    if item.source_frames:
        _log_leap(rec, root, item.source_frames)
    if camera:
        _log_camera(rec, root, obs, camera_size)
    md = {k: v for k, v in ep.metadata.items() if k != "settings"}
    text = "\n".join(f"- **{k}**: `{json.dumps(v) if not isinstance(v, str) else v}`" for k, v in md.items())
    rec.log(f"{root}/info", rr.TextDocument(f"# {item.name}\n\n{text}", media_type="text/markdown"), static=True)
    return root


def _log_leap(rec, root: str, messages: list[dict]) -> None:
    import rerun as rr

    msgs = [m for m in messages if isinstance(m, dict)]
    if not msgs:
        return
    points, bones = leap_skeleton([m.get("frame") for m in msgs])
    t = np.array([int(m.get("t", i)) for i, m in enumerate(msgs)])
    ts = np.array([int(m.get("timestamp_us", 0) or 0) for m in msgs], dtype=np.int64)
    indexes = _step_time(t)
    if ts.any():
        indexes.append(rr.TimeColumn("source_time", duration=(ts - ts[0]) / 1e6))
    n_pts = [len(p) for p in points]
    rec.send_columns(
        f"{root}/leap/points",
        indexes=indexes,
        columns=rr.Points3D.columns(positions=np.concatenate(points)).partition(n_pts),
    )
    flat = [s for per in bones for s in per]
    if flat:
        rec.send_columns(
            f"{root}/leap/bones",
            indexes=indexes,
            columns=rr.LineStrips3D.columns(strips=flat).partition([len(b) for b in bones]),
        )
    rec.log(f"{root}/leap/points", rr.Points3D.from_fields(radii=0.004, colors=[(90, 160, 255)]), static=True)
    rec.log(f"{root}/leap/bones", rr.LineStrips3D.from_fields(radii=0.002, colors=[(90, 160, 255)]), static=True)


def _log_camera(rec, root: str, obs: np.ndarray, size: tuple[int, int]) -> None:
    """PyBullet TinyRenderer frames of the recorded states, JPEG-encoded (rerun stores them as is)."""
    import cv2
    import rerun as rr

    from shadowhand_env.physics import HandPhysics

    w, h = size
    ph = HandPhysics()
    try:
        blobs = []
        for s in obs:
            ph.set_joint_positions(s[: J.N_JOINTS])
            ph.set_block_pose(s[-7:-4], s[-4:])
            rgb = ph.render(w, h)
            ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(rgb[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, 85])
            if not ok:
                raise RuntimeError("JPEG encoding failed")
            blobs.append(buf.tobytes())
    finally:
        ph.close()
    rec.send_columns(
        f"{root}/camera",
        indexes=_step_time(np.arange(len(obs))),
        columns=rr.EncodedImage.columns(blob=blobs, media_type=["image/jpeg"] * len(blobs)),
    )


def blueprint(names: Sequence[str], camera: bool = False):
    """A tab per episode: the 3D scene beside its goal/hold series and the joint tracking plots."""
    import rerun.blueprint as rrb

    tabs = []
    for n in names:
        right = [
            rrb.TimeSeriesView(origin=f"/{n}/series", name="goal"),
            rrb.TimeSeriesView(origin=f"/{n}/joints", name="joints"),
        ]
        if camera:
            right.append(rrb.Spatial2DView(origin=f"/{n}/camera", name="camera"))
        scene = rrb.Spatial3DView(origin=f"/{n}", contents=["+ $origin/**", f"- /{n}/camera"], name="scene")
        tabs.append(rrb.Horizontal(scene, rrb.Vertical(*right), name=n, column_shares=[3, 2]))
    return rrb.Blueprint(rrb.Tabs(*tabs), collapse_panels=False)


# ------------------------------------------------------------------------------------------ sinks


@dataclass(frozen=True)
class Display:
    """Where a view goes: `none`, `spawn` (a local viewer), `serve` (gRPC + web viewer) or `rrd` (a file)."""

    mode: str
    path: Path | None = None

    @classmethod
    def parse(cls, text: str) -> Display:
        if text in ("none", "spawn", "serve"):
            return cls(text)
        if text.startswith("rrd:") and len(text) > 4:
            return cls("rrd", Path(text[4:]))
        raise RecordError(f"--display {text!r}: use none, spawn, serve or rrd:PATH")

    def __str__(self) -> str:
        return f"rrd:{self.path}" if self.mode == "rrd" else self.mode


def display_available() -> bool:
    """A local screen to open a viewer on (X11 / Wayland, or a desktop OS)."""
    import sys

    return sys.platform in ("darwin", "win32") or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def default_display(realtime: bool) -> str:
    """`spawn` for a live source with a screen, `serve` without one; `none` for files and generators."""
    if not realtime:
        return "none"
    return "spawn" if display_available() else "serve"


class Sink:
    """A recording stream with its sink: opened for a `Display`, closed once (a .rrd is written as
    NAME.partial and renamed on close, so a viewer or reader never sees half a file under its name)."""

    def __init__(self, display: Display, app_id: str, recording_id: str, bp=None, announce=print) -> None:
        import rerun as rr

        self.display, self.url = display, None
        self.rec = rr.RecordingStream(app_id, recording_id=recording_id)
        self._tmp = None
        if display.mode == "rrd":
            display.path.parent.mkdir(parents=True, exist_ok=True)
            self._tmp = partial_path(display.path)
            self.rec.save(self._tmp, default_blueprint=bp)
        elif display.mode == "spawn":
            self.rec.spawn(default_blueprint=bp)
        elif display.mode == "serve":
            grpc = self.rec.serve_grpc(default_blueprint=bp)
            web_port = 9090
            rr.serve_web_viewer(web_port=web_port, open_browser=False, connect_to=grpc)
            from urllib.parse import quote

            self.url = f"http://127.0.0.1:{web_port}/?url={quote(grpc, safe='')}"
            announce(f"view: open {self.url} (or `rerun --connect {grpc}`)")
        self.rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    def close(self, keep: bool = True) -> None:
        try:
            self.rec.flush()
            self.rec.disconnect()  # writes the .rrd footer
        except RuntimeError:
            pass
        if self._tmp is not None:
            if keep and self._tmp.exists():
                self._tmp.replace(self.display.path)
            else:
                self._tmp.unlink(missing_ok=True)
            self._tmp = None


# ------------------------------------------------------------------------------------------ live


@dataclass
class LiveState:
    """What the live view shows at one control tick (the recorder fills it)."""

    step: int  # the session run's tick counter (the `step` timeline)
    status: str  # waiting for a hand / recording / holding k of K / kept / rejected: ... / paused / resetting
    attempt: int  # 0-based attempt number
    kept: int
    attempted: int
    hold: int  # consecutive steps at the goal so far
    hold_steps: int  # --hold-steps K (kept when hold > K)
    goal_angle: float | None  # d(g_init, g_d), rad
    distance: float | None  # current d(achieved, desired), rad
    fps: float
    dropped: int
    observation: np.ndarray | None = None  # (61,): the scene; None keeps the last one drawn
    goal_quat: np.ndarray | None = None  # w,x,y,z
    frame: object | None = None  # the HandFrame of this tick, for the skeleton (None: none shown)


def live_blueprint(root: str = "/live"):
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin=root, contents=[f"+ {root}/**", f"- {root}/status"], name="scene"),
            rrb.Vertical(
                rrb.TimeSeriesView(origin=f"{root}/series", name="goal"),
                rrb.TextLogView(origin=f"{root}/status", name="status"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=False,
    )


# The live view's series: an entity each, its lines named (four logs a tick rather than nine).
SERIES = {
    "goal": ("goal angle (rad)", "distance to the goal (rad)"),
    "hold": ("hold (steps at the goal)", "needed (> --hold-steps)"),
    "counts": ("attempt", "kept", "attempted"),
    "stream": ("source fps", "dropped frames"),
}


class LiveView:
    """The live view of a recording session: one row per control tick, logged as it happens (rr.log, a
    dozen calls: ~1-2 ms a tick). The same geometry as the replay's (`link_shapes`, `forward_kinematics`),
    drawn in world coordinates."""

    ROOT = "/live"

    def __init__(self, sink: Sink) -> None:
        import rerun as rr

        self.sink, self.rec, r = sink, sink.rec, self.ROOT
        h = BLOCK_HALF_SIZE
        self.rec.log(f"{r}/block/cube", rr.Boxes3D(half_sizes=[[h, h, h]], colors=[_BLOCK_RGBA], fill_mode="solid"),
                     static=True)  # fmt: skip
        self.rec.log(f"{r}/target/cube", rr.Boxes3D(half_sizes=[[h, h, h]], colors=[_TARGET_RGBA], fill_mode="solid"),
                     static=True)  # fmt: skip
        self.rec.log(f"{r}/leap/points", rr.Points3D.from_fields(radii=0.004, colors=[(90, 160, 255)]), static=True)
        self.rec.log(f"{r}/leap/bones", rr.LineStrips3D.from_fields(radii=0.002, colors=[(90, 160, 255)]), static=True)
        for name, names in SERIES.items():
            self.rec.log(f"{r}/series/{name}", rr.SeriesLines(names=list(names)), static=True)

    def log(self, s: LiveState) -> None:
        import rerun as rr

        rec, r = self.rec, self.ROOT
        rec.set_time("step", sequence=s.step)
        rec.set_time("time", duration=s.step * CONTROL_PERIOD_S)
        if s.observation is not None:
            obs = np.asarray(s.observation, dtype=np.float64)
            w = world_primitives(obs[: J.N_JOINTS])
            rec.log(f"{r}/hand/capsules", rr.Capsules3D(
                lengths=w["capsule_lengths"], radii=w["capsule_radii"], translations=w["capsule_starts"],
                quaternions=_xyzw(w["capsule_quats"]), colors=w["capsule_colors"]))  # fmt: skip
            rec.log(f"{r}/hand/boxes", rr.Boxes3D(
                half_sizes=w["box_half_sizes"], centers=w["box_centers"], quaternions=_xyzw(w["box_quats"]),
                colors=w["box_colors"], fill_mode="solid"))  # fmt: skip
            rec.log(f"{r}/block", rr.Transform3D(translation=obs[-7:-4], quaternion=_xyzw(normalize(obs[-4:]))))
            if s.goal_quat is not None:
                goal = _xyzw(normalize(np.asarray(s.goal_quat, float)))
                rec.log(f"{r}/target", rr.Transform3D(translation=obs[-7:-4] + TARGET_OFFSET, quaternion=goal))
        pts, strips = hand_skeleton(s.frame)
        rec.log(f"{r}/leap/points", rr.Points3D(pts))
        rec.log(f"{r}/leap/bones", rr.LineStrips3D(strips))
        nan = float("nan")
        for name, values in (
            ("goal", (s.goal_angle, s.distance)),
            ("hold", (s.hold, s.hold_steps + 1)),
            ("counts", (s.attempt + 1, s.kept, s.attempted)),
            ("stream", (s.fps, s.dropped)),
        ):
            rec.log(f"{r}/series/{name}", rr.Scalars([nan if v is None else float(v) for v in values]))
        rec.log(f"{r}/status", rr.TextLog(s.status))

    def close(self, keep: bool = True) -> None:
        self.sink.close(keep)


def open_live_view(display: Display, announce=print) -> LiveView | None:
    """The live view on `display` (None for `none`)."""
    if display.mode == "none":
        return None
    from datetime import datetime, timezone

    rid = "live-" + datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S")
    return LiveView(Sink(display, "goal-sagail-record", rid, live_blueprint(), announce))
