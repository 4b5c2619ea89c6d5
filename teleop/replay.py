"""Replay stored demos in rerun, and re-simulate them to check they reproduce.

Why it is built this way:
- The hand is drawn from the kinematic table (`shadowhand_env.kinematics.BODIES`), the same one the URDF
  is generated from, with forward kinematics batched over the episode in numpy: one Transform3D column
  per link for the whole episode, no physics client needed (a test checks it against PyBullet's
  `link_poses`). Every link is a flat child of `<episode>/hand` carrying its world pose, so an entity's
  transform is readable on its own in the .rrd. (rerun 0.41's URDF loader does draw capsules, but
  animates through named coordinate frames shared by the recording; per-episode entities keep episodes
  apart without frame prefixes.)
- Bulk data goes through `rr.send_columns` (one call per entity per episode): a 100-step episode is
  logged in a few tens of milliseconds, where per-step `rr.log` manages ~440 steps/s.
- Each episode lives under its own entity path `/<episode_id>` and gets its own tab in the blueprint.

Timelines: `step` is the index t of the state s_t (t = 0..T). Quantities produced by action a_t (reward,
is_success, the hold counter, the command) are stamped t + 1, where their effect is shown; the source
frame that drove a_t is stamped t. `source_time` (seconds since the first frame) is the source's own
clock, on the Leap entities, where the file has source frames.

Entities under /<episode_id>:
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
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shadowhand_env import joints as J
from shadowhand_env.files import partial_path
from shadowhand_env.goals import rotation_distance
from shadowhand_env.kinematics import BODIES, MOUNT_EULER, MOUNT_POSITION
from shadowhand_env.rotations import from_axis_angle, from_euler, multiply, normalize, rotate
from teleop.episodes import Episode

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


def leap_skeleton(frames: Sequence[dict | None]) -> tuple[list[np.ndarray], list[list[np.ndarray]]]:
    """Per frame: joint points (K, 3) in world metres and bone polylines (one per digit + the knuckles).

    Leap positions are mm in the device frame; they are turned into the world's z-up axes and placed at
    `LEAP_OFFSET`, beside the simulated hand. Missing joints (NaN carp on some formats) are left out.
    """
    from teleop.leap import frame_from_dict

    points, bones = [], []
    for d in frames:
        pts: list[np.ndarray] = []
        strips: list[np.ndarray] = []
        if d:
            frame, _ = frame_from_dict(d, keep_raw=False)
            for hand in frame.hands:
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
        to_world = lambda p: LEAP_OFFSET + (np.asarray(p) * 1e-3) @ LEAP_TO_WORLD.T  # noqa: E731
        points.append(to_world(np.concatenate(pts)) if pts else np.zeros((0, 3)))
        bones.append([to_world(s) for s in strips])
    return points, bones


# -------------------------------------------------------------------------------------------- loading


@dataclass
class ReplayEpisode:
    """An Episode with what only the replay needs: its raw source frames and an entity name."""

    episode: Episode
    name: str
    source_frames: list[dict] | None = None  # /source_frame messages: t, timestamp_us, frame


def load_replay(path: str | os.PathLike, episode: str | int | None = None) -> list[ReplayEpisode]:
    """Episodes under `path` (a demo file or a folder of them); `episode` picks one by index or id.

    Bad files are reported on stderr and skipped; raises ValueError when nothing is left to replay.
    """
    import sys

    from teleop.mcap_io import SOURCE_FRAME_TOPIC, DemoFileError, load_episodes, read_messages

    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such file or folder")
    loaded = load_episodes(p)
    for file, why in loaded.errors:
        print(f"replay: skipped {file}: {why}", file=sys.stderr)
    eps = list(loaded.episodes)
    if not eps:
        why = f" ({loaded.errors[0][1]})" if len(loaded.errors) == 1 else ""
        raise ValueError(f"{p}: no readable demo files{why}")
    if episode is not None:
        eps = [_pick(eps, episode, p)]
    out, used = [], set()
    for i, ep in enumerate(eps):
        name = _entity_name(str(ep.metadata.get("episode_id") or Path(ep.path or f"episode_{i}").stem))
        while name in used:
            name += "_"
        used.add(name)
        frames = None
        if ep.path:
            try:
                frames = read_messages(ep.path, SOURCE_FRAME_TOPIC) or None
            except DemoFileError:
                frames = None
        out.append(ReplayEpisode(ep, name, frames))
    return out


def _pick(eps: list[Episode], key: str | int, path: Path) -> Episode:
    s = str(key)
    for ep in eps:
        if s in (str(ep.metadata.get("episode_id")), Path(ep.path or "").stem, Path(ep.path or "").name):
            return ep
    if s.lstrip("-").isdigit():
        k = int(s)
        if 0 <= k < len(eps):
            return eps[k]
        raise ValueError(f"--episode {k}: {path} holds {len(eps)} readable episodes (0..{len(eps) - 1})")
    raise ValueError(f"--episode {s!r}: no episode with that index or id in {path}")


def _entity_name(s: str) -> str:
    return "".join(c if c.isalnum() or c in "_-" else "_" for c in s) or "episode"


def parse_joints(spec: str | Sequence[str] | None) -> tuple[str, ...]:
    """'FFJ2,THJ4' or 'all' -> joint names; unknown names are an error that lists the known ones."""
    if spec is None:
        return DEFAULT_JOINTS
    names = [s.strip() for s in spec.split(",")] if isinstance(spec, str) else list(spec)
    if names == ["all"]:
        return J.JOINT_NAMES
    bad = [n for n in names if n not in J.JOINT_INDEX]
    if bad:
        raise ValueError(f"unknown joint {bad[0]!r}; joints: {', '.join(J.JOINT_NAMES)} or 'all'")
    return tuple(names)


# -------------------------------------------------------------------------------------------- logging


def _static_geometry(rec, root: str) -> None:
    """The hand's primitives in each link's own frame (static; the link transforms animate them)."""
    import rerun as rr

    for b in BODIES:
        caps = [s for s in b.shapes if s.kind == "capsule"]
        boxes = [s for s in b.shapes if s.kind == "box"]
        color = _DISTAL_RGBA if b.name.endswith("distal") else _HAND_RGBA
        if caps:
            # MuJoCo capsules are centred on pos with a half-length along local z; rerun's start at one end.
            quats = np.array([s.quat for s in caps], float)
            halves = np.array([s.size[1] for s in caps])
            starts = np.array([s.pos for s in caps], float) - rotate(quats, np.c_[0 * halves, 0 * halves, halves])
            rec.log(
                f"{root}/{b.name}/capsules",
                rr.Capsules3D(
                    lengths=2 * halves,
                    radii=[s.size[0] for s in caps],
                    translations=starts,
                    quaternions=_xyzw(quats),
                    colors=[color] * len(caps),
                ),
                static=True,
            )
        if boxes:
            rec.log(
                f"{root}/{b.name}/boxes",
                rr.Boxes3D(
                    half_sizes=[s.size for s in boxes],
                    centers=[s.pos for s in boxes],
                    quaternions=_xyzw(np.array([s.quat for s in boxes], float)),
                    colors=[color] * len(boxes),
                    fill_mode="solid",
                ),
                static=True,
            )


def _scalars(rec, entity: str, steps: np.ndarray, values) -> None:
    import rerun as rr

    rec.send_columns(
        entity,
        indexes=[rr.TimeColumn("step", sequence=steps)],
        columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)),
    )


def _transforms(rec, entity: str, steps: np.ndarray, pos: np.ndarray, quat_wxyz: np.ndarray) -> None:
    import rerun as rr

    rec.send_columns(
        entity,
        indexes=[rr.TimeColumn("step", sequence=steps)],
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
    indexes = [rr.TimeColumn("step", sequence=t)]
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
        indexes=[rr.TimeColumn("step", sequence=np.arange(len(obs)))],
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


@dataclass
class ReplayResult:
    episodes: list[str]  # entity roots
    path: Path | None  # the .rrd written, None when a viewer was spawned
    seconds: float


def replay(
    path: str | os.PathLike,
    *,
    episode: str | int | None = None,
    save: str | os.PathLike | None = None,
    joints: Sequence[str] | str | None = None,
    camera: bool = False,
    camera_size: tuple[int, int] = (256, 256),
    spawn: bool = True,
) -> ReplayResult:
    """Log the demos under `path` to rerun: to `save` (.rrd, written as .partial then renamed) or a viewer."""
    import rerun as rr

    t0 = time.perf_counter()
    names = parse_joints(joints)
    items = load_replay(path, episode)
    rec = rr.RecordingStream(APP_ID, recording_id=f"replay-{Path(path).name}")
    bp = blueprint([it.name for it in items], camera)
    out = tmp = None
    if save is not None:
        out = Path(save)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = partial_path(out)
        rec.save(tmp, default_blueprint=bp)
    elif spawn:
        try:
            rec.spawn(default_blueprint=bp)
        except (RuntimeError, OSError) as exc:  # no viewer binary on PATH, or it cannot start (no display)
            msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise ValueError(f"cannot start the rerun viewer ({msg}); use --save FILE.rrd") from None
    ok = False
    try:
        rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        roots = [log_episode(rec, it, joints=names, camera=camera, camera_size=camera_size) for it in items]
        rec.flush()
        ok = True
    except RuntimeError as exc:
        if save is None and spawn:  # no display, no viewer binary: say what to do instead
            msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise ValueError(f"cannot reach the rerun viewer ({msg}); use --save FILE.rrd") from None
        raise
    finally:
        try:
            rec.disconnect()  # writes the .rrd footer
        except RuntimeError:
            pass
        if tmp is not None and not ok:
            tmp.unlink(missing_ok=True)
    if tmp is not None:
        tmp.replace(out)
    return ReplayResult(roots, out, time.perf_counter() - t0)


# ---------------------------------------------------------------------------------------------- resim


@dataclass
class ResimResult:
    """Largest deviation of a re-simulated trajectory from the file (0.0 = bit-identical)."""

    name: str
    max_observation_deviation: float
    max_achieved_goal_deviation: float
    worst_step: int  # state index t of the largest observation deviation
    worst_component: int  # observation index there
    reset_with_options: bool

    @property
    def max_deviation(self) -> float:
        return max(self.max_observation_deviation, self.max_achieved_goal_deviation)


def resimulate(ep: Episode, name: str = "episode") -> ResimResult:
    """Replay the recorded actions in a fresh env reset like the recorder did, and compare states.

    The recorder resets with the seed alone when that yields the stored initial and goal orientations
    (options would re-normalise them, which can move the last bit); so do we, else we pass them.
    """
    import gymnasium as gym

    import shadowhand_env  # noqa: F401  (registers the ids)

    md = ep.metadata
    env_id, seed = md.get("env_id"), md.get("seed")
    if seed is None:
        raise ValueError(f"{name}: no seed in the metadata; cannot re-simulate")
    if env_id not in gym.registry:
        raise ValueError(f"{name}: env {env_id!r} is not registered; cannot re-simulate")
    env = gym.make(env_id, max_episode_steps=max(len(ep), 1))
    try:
        obs, _ = env.reset(seed=int(seed))
        init = np.asarray(env.unwrapped.initial_quat).tolist() if hasattr(env.unwrapped, "initial_quat") else None
        want_i, want_g = md.get("initial_quat"), md.get("goal_quat")
        options = None
        if (want_i is not None and list(want_i) != init) or (
            want_g is not None and list(want_g) != np.asarray(obs["desired_goal"][3:7]).tolist()
        ):
            options = {k: [float(x) for x in v] for k, v in (("initial_quat", want_i), ("goal_quat", want_g)) if v}
            obs, _ = env.reset(seed=int(seed), options=options)
        sim_obs, sim_ag = [obs["observation"]], [obs["achieved_goal"]]
        for a in np.asarray(ep.actions, dtype=np.float64):
            obs, *_ = env.step(a)
            sim_obs.append(obs["observation"])
            sim_ag.append(obs["achieved_goal"])
    finally:
        env.close()
    d_obs = np.abs(np.asarray(sim_obs) - ep.observations)
    d_ag = np.abs(np.asarray(sim_ag) - ep.achieved_goals)
    worst = np.unravel_index(int(np.argmax(d_obs)), d_obs.shape)
    return ResimResult(
        name=name,
        max_observation_deviation=float(d_obs.max()),
        max_achieved_goal_deviation=float(d_ag.max()),
        worst_step=int(worst[0]),
        worst_component=int(worst[1]),
        reset_with_options=options is not None,
    )


def resimulate_path(path: str | os.PathLike, episode: str | int | None = None) -> list[ResimResult]:
    return [resimulate(it.episode, it.name) for it in load_replay(path, episode)]


__all__ = [
    "DEFAULT_JOINTS",
    "ReplayEpisode",
    "ReplayResult",
    "ResimResult",
    "blueprint",
    "forward_kinematics",
    "hold_counter",
    "leap_skeleton",
    "load_replay",
    "log_episode",
    "parse_joints",
    "replay",
    "resimulate",
    "resimulate_path",
]
