"""`synthetic`: seeded generators standing in for a human operator (tests, demos, the quickstart).

Generators live in their own registry (`register_generator`); each gets a `np.random.Generator` from the
source's seed and is asked for the frame at a time: `frame(k, t_us, observation)`. Open-loop ones ignore
the observation; a closed-loop one (`closed_loop = True`) looks at the env observation the recorder
passes to `read(observation)`, as a goal-directed teleoperator would. A generator emits HandFrames (a
synthetic Leap skeleton that goes through the retargeter like a real hand) or JointFrames.

`pose_hand` is the synthetic skeleton: it poses a Leap-style hand (mm, Leap axes) by the Shadow model's
own joint chain from human joint angles, so retargeting it gives the angles back (tests/test_retarget.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from shadowhand_env.joints import JOINT_HIGH, JOINT_INDEX, JOINT_LOW, N_JOINTS
from teleop.frames import Digit, Hand, HandFrame, JointFrame
from teleop.sources.base import Source, SourceError, register
from teleop.sources.hands import check_side
from teleop.timing import CONTROL_RATE_HZ

# ------------------------------------------------------------------------------------- hand model
# Knuckles (mcp; the thumb's carpometacarpal base) in the palm frame, mm, and bone lengths, mm: a
# Leap-sized adult hand (positions as the Leap reports them relative to its palm).
_KNUCKLES = np.array([[25.0, -1.0, -53.0], [25.0, 2.0, 15.0], [1.3, 3.0, 20.0], [-19.5, 3.0, 16.5], [-37.0, -3.0, 8.0]])
_BONES = np.array([[46.0, 32.0, 24.0], [40.0, 23.0, 17.0], [45.0, 27.0, 18.0], [42.0, 26.0, 18.0], [33.0, 19.0, 17.0]])
_META = 60.0  # metacarpal length (mm) where carp positions are emitted
_J = JOINT_INDEX


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def palm_orientation(roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0) -> np.ndarray:
    """Rows x_s, y_s, z_s (right-hand Shadow palm frame) in Leap axes: palm down, fingers away from the
    user (-z) for zero angles, then turned by yaw (about Leap y), pitch (x) and roll (about the fingers)."""
    base = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])  # rows in Leap coords
    r = _ry(yaw) @ _rx(pitch) @ base.T @ _rz(roll)  # columns: palm axes in Leap coords
    return r.T


def pose_hand(
    q_human: np.ndarray,
    side: str = "right",
    palm_position=(0.0, 200.0, 0.0),
    orientation: np.ndarray | None = None,
    carp: bool = False,
    arm: bool = False,
    hand_id: int = 1,
) -> Hand:
    """A Leap hand posed by human joint angles (24, JOINT_NAMES order; `retarget.raw_joint_angles` inverts
    it): fingers Ry(J3) Rx(J2), Rx(J1), Rx(J0); thumb as the Shadow thumb chain from `thbase`. A left hand
    is the mirror image. `carp` adds metacarpal bases, `arm` an elbow and wrist from WRJ1/WRJ0 (the
    Shadow wrist chain, WRJ1 then WRJ0). LFJ4 is not posed: Leap's palm is rigid, so the retargeter
    derives it from the little finger's MCP flexion instead; THJ4 is unobservable (the thumb's proximal
    bone lies along its axis) as THJ3 -> 0, where the retargeter fades it out."""
    from teleop.retarget import R_THUMB_BASE

    q = np.asarray(q_human, float)
    B = palm_orientation() if orientation is None else np.asarray(orientation, float)
    if side == "left":  # the mirror image (Leap x -> -x) of the right hand
        B = B @ np.diag([-1.0, 1.0, 1.0])
    to_world = B.T  # palm coords -> Leap coords
    palm = np.asarray(palm_position, float)
    z = np.array([0.0, 0.0, 1.0])
    digits = []
    # thumb
    R1 = R_THUMB_BASE @ _rz(-q[_J["THJ4"]]) @ _rx(q[_J["THJ3"]])
    R2 = R1 @ _rx(q[_J["THJ2"]]) @ _ry(q[_J["THJ1"]])
    dirs = [R1 @ z, R2 @ z, R2 @ _ry(q[_J["THJ0"]]) @ z]
    base = _KNUCKLES[0]
    pts = [base, base]
    for d, length in zip(dirs, _BONES[0], strict=True):
        pts.append(pts[-1] + length * d)
    digits.append(np.array(pts))
    for f, pre in enumerate(("FF", "MF", "RF", "LF"), start=1):
        a, f2, f1, f0 = (q[_J[pre + j]] for j in ("J3", "J2", "J1", "J0"))
        ra = _ry(a)
        dirs = [ra @ _rx(f2) @ z, ra @ _rx(f2 + f1) @ z, ra @ _rx(f2 + f1 + f0) @ z]
        mcp = _KNUCKLES[f]
        pts = [mcp - _META * z if carp else np.full(3, np.nan), mcp]
        for d, length in zip(dirs, _BONES[f], strict=True):
            pts.append(pts[-1] + length * d)
        digits.append(np.array(pts))
    world = []
    for t, pts in enumerate(digits):  # the thumb's carp == mcp: Leap's zero-length thumb metacarpal
        world.append(Digit(type=t, joints=pts @ to_world.T + palm))
    wrist = elbow = None
    if arm:
        # palm = forearm · Ry(WRJ1) · Rx(WRJ0) (the kinematic table): the forearm axis in palm coords
        f = _rx(-q[_J["WRJ0"]]) @ _ry(-q[_J["WRJ1"]]) @ z
        wrist = palm + to_world @ np.array([0.0, 0.0, -60.0])
        elbow = wrist - 250.0 * (to_world @ f)
    return Hand(
        side=side,
        palm_position=palm,
        palm_normal=-B[1],
        direction=B[2],
        digits=tuple(world),
        wrist=wrist,
        elbow=elbow,
        hand_id=hand_id,
    )


# ------------------------------------------------------------------------------------- generators
_GENERATORS: dict[str, type[Generator]] = {}


def register_generator(cls: type[Generator]) -> type[Generator]:
    """Class decorator: make a generator available as `make_source("synthetic", generator=cls.name)`."""
    _GENERATORS[cls.name] = cls
    return cls


def available_generators() -> list[str]:
    return sorted(_GENERATORS)


def generator_class(name: str) -> type[Generator]:
    """The generator registered as `name`; a SourceError naming the available ones for another."""
    if name not in _GENERATORS:
        raise SourceError(f"unknown generator {name!r}; available: {', '.join(available_generators())}")
    return _GENERATORS[name]


class Generator:
    name: ClassVar[str] = ""
    produces: ClassVar[str] = "hand"  # "hand" or "joints"
    closed_loop: ClassVar[bool] = False
    fps: ClassVar[float] = 100.0
    plans_on_env: ClassVar[bool] = False  # takes an `env_id` option: it rehearses on a copy of the task

    def __init__(self, rng: np.random.Generator, side: str = "right"):
        self.rng, self.side = rng, side

    def frame(self, k: int, t_us: int, observation=None) -> HandFrame | JointFrame:
        raise NotImplementedError


def _robot_pose(**joints) -> np.ndarray:
    q = np.zeros(N_JOINTS)
    for n, v in joints.items():
        q[_J[n]] = v
    return np.clip(q, JOINT_LOW, JOINT_HIGH)


_FLEX = [p + j for p in ("FF", "MF", "RF", "LF") for j in ("J2", "J1", "J0")]
OPEN = _robot_pose(THJ3=0.4, THJ4=0.3)
FIST = _robot_pose(**{n: 1.3 for n in _FLEX}, LFJ4=0.6, THJ4=1.0, THJ3=1.0, THJ1=0.3, THJ0=-0.8)
SPREAD = _robot_pose(FFJ3=0.33, MFJ3=0.1, RFJ3=-0.2, LFJ3=-0.33, THJ4=-0.4, THJ3=0.3)


class _HandPoseGenerator(Generator):
    """Shared by the hand generators: a robot-space pose over time, posed as a human Leap hand."""

    produces = "hand"

    def __init__(self, rng, side="right"):
        super().__init__(rng, side)
        self.period_s = float(rng.uniform(1.5, 3.0))
        self.wobble = rng.normal(0.0, 0.05, 3)
        self.palm = np.array([0.0, 200.0, 0.0]) + rng.normal(0.0, 10.0, 3)

    def pose(self, s: float) -> np.ndarray:
        raise NotImplementedError

    def frame(self, k, t_us, observation=None):
        from teleop.retarget import robot_to_human

        t = t_us / 1e6
        s = 0.5 - 0.5 * np.cos(2 * np.pi * t / self.period_s)  # 0 -> 1 -> 0 each period
        roll, pitch, yaw = self.wobble * np.sin(2 * np.pi * t / (1.7 * self.period_s))
        hand = pose_hand(
            robot_to_human(self.pose(s)), self.side, self.palm, palm_orientation(roll, pitch, yaw), hand_id=1
        )
        return HandFrame(timestamp_us=int(t_us), hands=(hand,), frame_id=k)


@register_generator
class Grasp(_HandPoseGenerator):
    """Open hand -> power grasp -> open, with a seeded period and palm wobble."""

    name = "grasp"

    def pose(self, s):
        return OPEN + s * (FIST - OPEN)


@register_generator
class Splay(_HandPoseGenerator):
    """Fingers together -> spread wide -> together."""

    name = "splay"

    def pose(self, s):
        return OPEN + s * (SPREAD - OPEN)


@register_generator
class Wave(Generator):
    """A flexion wave travelling across the fingers (JointFrames): seeded frequency and amplitude."""

    name = "wave"
    produces = "joints"
    fps = 50.0

    def __init__(self, rng, side="right"):
        super().__init__(rng, side)
        self.freq = float(rng.uniform(0.4, 1.0))
        self.amp = float(rng.uniform(0.4, 0.7))
        self.phase = float(rng.uniform(0, 2 * np.pi))

    def frame(self, k, t_us, observation=None):
        t = t_us / 1e6
        q = OPEN.copy()
        for i, pre in enumerate(("FF", "MF", "RF", "LF")):
            v = self.amp * (0.5 - 0.5 * np.cos(2 * np.pi * self.freq * t - 0.8 * i + self.phase))
            for j in ("J2", "J1", "J0"):
                q[_J[pre + j]] = v
        q[_J["WRJ0"]] = 0.2 * np.sin(2 * np.pi * self.freq * t / 2 + self.phase)
        return JointFrame(int(t_us), np.clip(q, JOINT_LOW, JOINT_HIGH))


@register_generator
class FingerGait(Generator):
    """Finger gaiting: one finger at a time lifts and presses while the others hold, thumb opposing."""

    name = "finger-gait"
    produces = "joints"
    fps = 50.0

    def __init__(self, rng, side="right"):
        super().__init__(rng, side)
        self.step_s = float(rng.uniform(0.3, 0.6))
        self.order = rng.permutation(4)
        self.press = float(rng.uniform(0.5, 0.9))

    def frame(self, k, t_us, observation=None):
        t = t_us / 1e6
        q = OPEN.copy()
        q[_J["THJ4"]], q[_J["THJ3"]] = 0.9, 0.9
        phase = (t / self.step_s) % 4.0
        active = self.order[int(phase)]
        lift = np.sin(np.pi * (phase % 1.0))
        for i, pre in enumerate(("FF", "MF", "RF", "LF")):
            base = self.press if i != active else self.press * (1.0 - lift)
            q[_J[pre + "J2"]] = base
            q[_J[pre + "J1"]] = q[_J[pre + "J0"]] = 0.5 * base
        return JointFrame(int(t_us), np.clip(q, JOINT_LOW, JOINT_HIGH))


@register_generator
class Servo(Generator):
    """Closed loop: reads the hand's joint positions from the observation (the first 24 entries of
    `observation["observation"]`, or of an array) and steps from there toward seeded random poses, as an
    operator correcting toward what they want. Without an observation it follows its own last command."""

    name = "servo"
    produces = "joints"
    closed_loop = True
    fps = CONTROL_RATE_HZ  # one frame a control tick: it answers each observation

    def __init__(self, rng, side="right"):
        super().__init__(rng, side)
        self.q = OPEN.copy()
        self.target = self._new_target()
        self.max_step = 0.08

    def _new_target(self):
        return self.rng.uniform(JOINT_LOW, JOINT_HIGH)

    def frame(self, k, t_us, observation=None):
        if observation is not None:
            obs = observation.get("observation") if isinstance(observation, dict) else observation
            obs = np.asarray(obs, float).ravel()
            if obs.size >= N_JOINTS and np.isfinite(obs[:N_JOINTS]).all():
                self.q = obs[:N_JOINTS].copy()
        err = self.target - self.q
        if np.abs(err).max() < 0.05:
            self.target = self._new_target()
            err = self.target - self.q
        self.q = np.clip(self.q + np.clip(err, -self.max_step, self.max_step), JOINT_LOW, JOINT_HIGH)
        return JointFrame(int(t_us), self.q.copy())


# ---------------------------------------------------------------------------------------- source
@dataclass(frozen=True)
class SyntheticConfig:
    generator: str = field(default="grasp", metadata={"flag": "generator"})
    seed: int = 0
    duration_s: float | None = None  # or `frames`; default 4 s
    frames: int | None = None
    fps: float | None = None  # default: the generator's
    hand: str = "right"  # "right" | "left", for hand generators
    options: dict | None = None  # to the generator (e.g. the teleoperator's `TeleopProfile` fields)


@register
class Synthetic(Source):
    """Settings: `SyntheticConfig`. `produces` and `closed_loop` follow the generator. stats: frames,
    generator, seed, fps.
    """

    name = "synthetic"
    Config = SyntheticConfig

    def __init__(self, config: SyntheticConfig):
        super().__init__()
        generator = config.generator
        cls = generator_class(generator)
        self.fps = float(config.fps or cls.fps)
        if self.fps <= 0:
            raise SourceError(f"fps must be positive, not {config.fps}")
        frames = config.frames
        if frames is None:
            frames = int(round((4.0 if config.duration_s is None else float(config.duration_s)) * self.fps))
        self.n_frames = int(frames)
        self.seed = config.seed
        try:
            self.generator = cls(np.random.default_rng(config.seed), check_side(config.hand), **(config.options or {}))
        except TypeError as exc:
            raise SourceError(f"generator {generator!r}: bad options {config.options}: {exc}") from None
        self.produces = self.generator.produces  # a generator may choose per instance (a mode option)
        self.closed_loop = cls.closed_loop
        self._k = 0
        self.stats.update(generator=generator, seed=config.seed, fps=self.fps)

    def read(self, observation=None):
        self.stats.update(getattr(self.generator, "stats", {}))  # a generator's own counters, if it keeps any
        if self._k >= self.n_frames:
            return None
        k = self._k
        self._k += 1
        self.stats["frames"] += 1
        return self.generator.frame(k, int(round(k * 1e6 / self.fps)), observation)

    def close(self) -> None:
        close = getattr(self.generator, "close", None)
        if close is not None:
            close()
        super().close()
