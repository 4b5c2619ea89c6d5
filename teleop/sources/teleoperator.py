"""`teleoperator`: a goal-directed synthetic stand-in for a human at the Leap Motion controller.

Closed loop on the env observation, it plays an operator who looks at the block and the target and
moves their hand: small turns about the vertical axis with the wrist (the block rides on the palm),
larger ones by finger pushes it tries out first on a copy of the simulator (PyBullet state restore), as
a person rehearses a move in their head. Human imperfections are settings (`TeleopProfile`):
- reaction lag (100-200 ms): decisions use the observation of `lag` ticks ago;
- tremor: band-limited noise on every joint (and on the palm position in hand mode);
- overshoot: wrist corrections overshoot their aim by a random fraction, then get corrected;
- limited speed: joints move at most `speed` rad/s;
- a skill limit: a few rehearsed finger moves per episode, then the operator gives up; so easy goals
  (within the wrist's reach) are reached and held, hard ones are slow or fail — as in the paper's
  human data, where kept demos cluster on short goal distances.

It emits Leap hand frames (`mode="hand"`: the retargeter is on the path) or joint targets
(`mode="joints"`). Randomness comes from the source's seeded generator only: one stream across the
episodes of a session, so a session resumed after a kill (a fresh operator) gives the same goals but other
episodes than an uninterrupted one. Keying the stream by episode would change every recorded episode,
the shipped teleop-z-200 set's included, and still leave the retargeter's filter and the planning copy's
contact caches as process state; the README states the promise instead.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, fields
from numbers import Integral, Real

import numpy as np

from shadowhand_env import joints as J
from shadowhand_env.goals import rotation_distance
from shadowhand_env.rotations import yaw
from teleop.frames import HandFrame, JointFrame
from teleop.sources.base import SourceError
from teleop.sources.synthetic import Generator, pose_hand, register_generator
from teleop.timing import CONTROL_RATE_HZ

_W = J.JOINT_INDEX["WRJ1"]  # wrist joint about the palm normal: turning it carries the block round
_WRIST_LOW, _WRIST_HIGH = J.JOINT_LIMITS["WRJ1"]
_WRIST_YAW_GAIN = -1.0  # block yaw change per radian of WRJ1 (measured: -0.45 rad -> +0.445 rad)
_FINGERS = ("FF", "MF", "RF", "LF")
_RANGES = ("lag_s", "overshoot", "start_s", "entry_wrist", "satisfied_s")  # [low, high] options


@dataclass(frozen=True)
class TeleopProfile:
    """How good and how steady the operator is. Defaults: an attentive but ordinary human."""

    lag_s: tuple[float, float] = (0.1, 0.2)  # reaction lag, drawn per operator
    tremor_rad: float = 0.02  # joint tremor, std (rad)
    tremor_mm: float = 2.0  # palm tremor in hand mode, std (mm)
    tremor_corr: float = 0.8  # tremor's tick-to-tick correlation
    overshoot: tuple[float, float] = (0.0, 0.5)  # wrist corrections overshoot by this fraction
    speed: float = 1.5  # rad/s, fastest joint motion
    hold_band: float = 0.06  # rad: close enough, stop correcting
    start_s: tuple[float, float] = (0.3, 1.0)  # settling into the device before acting
    entry_wrist: tuple[float, float] = (-0.2, 0.1)  # where the wrist drifts to meanwhile (rad)
    satisfied_s: tuple[float, float] = (0.3, 1.2)  # holds the goal this long, then relaxes
    reengage: float = 0.3  # chance of trying again after relaxing
    attempts: int = 3  # rehearsed finger moves an episode (the skill limit)
    candidates: int = 5  # moves rehearsed per attempt
    max_try: float = 1.6  # rad: farther goals look hopeless; the operator fiddles with the wrist instead
    min_gain: float = 0.05  # rad a rehearsed move must gain to be tried for real
    mode: str = "hand"  # "hand" (Leap frames) or "joints"

    @classmethod
    def from_options(cls, options: dict) -> TeleopProfile:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(options) - known)
        if unknown:
            raise SourceError(f"teleoperator: unknown option(s) {unknown}; known: {sorted(known)}")
        vals = dict(options)
        for key in _RANGES:
            if key in vals:
                try:
                    vals[key] = tuple(float(v) for v in np.broadcast_to(vals[key], (2,)))
                except (TypeError, ValueError):
                    raise SourceError(
                        f"teleoperator: option {key} wants a number or [low, high], got {vals[key]!r}"
                    ) from None
        prof = cls(**vals)
        if prof.mode not in ("hand", "joints"):
            raise SourceError(f"teleoperator: mode must be 'hand' or 'joints', not {prof.mode!r}")
        prof._check()
        return prof

    def _check(self) -> None:
        """Bad values fail here, one line, before a recording starts (not as a crash mid-episode)."""

        def real(v) -> bool:
            return isinstance(v, Real) and not isinstance(v, bool) and bool(np.isfinite(v))

        def count(v) -> bool:
            return isinstance(v, Integral) and not isinstance(v, bool) and v >= 0

        rules = [(k, all(real(v) for v in getattr(self, k)), "finite") for k in _RANGES]
        rules += [
            ("lag_s", min(self.lag_s) >= 0, ">= 0"),
            ("start_s", min(self.start_s) >= 0, ">= 0"),
            ("satisfied_s", min(self.satisfied_s) >= 0, ">= 0"),
            ("overshoot", min(self.overshoot) > -1, "> -1"),
            ("speed", real(self.speed) and self.speed > 0, "a number > 0"),
            ("tremor_corr", real(self.tremor_corr) and 0 <= self.tremor_corr <= 1, "in [0, 1]"),
            ("reengage", real(self.reengage) and 0 <= self.reengage <= 1, "in [0, 1]"),
        ]
        for k in ("tremor_rad", "tremor_mm", "hold_band", "max_try", "min_gain"):
            rules.append((k, real(getattr(self, k)) and getattr(self, k) >= 0, "a number >= 0"))
        rules += [(k, count(getattr(self, k)), "an integer >= 0") for k in ("attempts", "candidates")]
        for key, ok, want in rules:
            if not ok:
                raise SourceError(f"teleoperator: option {key} must be {want}, got {getattr(self, key)!r}")


def _with(q: np.ndarray, **targets: float) -> np.ndarray:
    out = q.copy()
    for name, v in targets.items():
        out[J.JOINT_INDEX[name]] = v
    for follower, leader in J.COUPLED.items():
        out[J.JOINT_INDEX[follower]] = out[J.JOINT_INDEX[leader]]
    return J.clip_joints(out)


def _ramp(a: np.ndarray, b: np.ndarray, max_step: float, hold: int = 0) -> list[np.ndarray]:
    n = max(1, int(np.ceil(np.abs(b - a).max() / max_step)))
    return [a + (b - a) * (i / n) for i in range(1, n + 1)] + [b] * hold


def _wrap(a: float) -> float:
    return float(np.angle(np.exp(1j * a)))


@register_generator
class Teleoperator(Generator):
    """Options (passed as `make_source("synthetic", generator="teleoperator", options={...})`): any
    `TeleopProfile` field, plus `env_id` for the planning copy (default the Z task)."""

    name = "teleoperator"
    produces = "hand"
    closed_loop = True
    fps = CONTROL_RATE_HZ  # one frame a control tick: it answers each observation
    plans_on_env = True

    def __init__(self, rng, side="right", env_id: str = "ShadowHandBlockRotateZ-v0", **options):
        super().__init__(rng, side)
        self.profile = p = TeleopProfile.from_options(options)
        import gymnasium as gym

        import shadowhand_env  # noqa: F401  (registers the ids the planning copy may use)

        if env_id not in gym.registry:  # else it would fail at the first rehearsal, mid-recording
            hand_ids = sorted(k for k in gym.registry if k.startswith("ShadowHand"))
            raise SourceError(f"teleoperator: unknown env_id {env_id!r}; available: {', '.join(hand_ids)}")
        self.produces = p.mode
        self.env_id = env_id
        self.lag = int(round(rng.uniform(*p.lag_s) * self.fps))
        self.max_step = p.speed / self.fps
        self._sim = None  # the planning copy, made on first use
        self._goal = None
        self.stats = {"episodes": 0, "rehearsals": 0, "moves_tried": 0, "gave_up": 0}

    # -- the operator's mind ---------------------------------------------------------------------------
    def _new_episode(self, obs: dict) -> None:
        from shadowhand_env.block_env import rest_joint_positions

        self._goal = np.array(obs["desired_goal"], dtype=np.float64)
        self.q = rest_joint_positions()
        self.history: deque = deque(maxlen=self.lag + 1)
        self.queue: list[np.ndarray] = []
        self.attempts_left = self.profile.attempts
        self.tremor = np.zeros(J.N_JOINTS)
        self.palm_tremor = np.zeros(3)
        self.stats["episodes"] += 1
        p, r = self.profile, self.rng
        self.satisfied_ticks = int(round(r.uniform(*p.satisfied_s) * self.fps))
        self.at_goal = 0
        self.engaged = True
        # Settling in: the hand wanders from the start pose before the operator starts to act.
        entry = _with(self.q, WRJ1=r.uniform(*p.entry_wrist))
        start = max(1, int(round(r.uniform(*p.start_s) * self.fps)))
        self.queue = (_ramp(self.q, entry, self.max_step / 2) + [entry] * start)[:start]

    def _decide(self, obs: dict) -> list[np.ndarray]:
        ag, g = np.asarray(obs["achieved_goal"]), np.asarray(obs["desired_goal"])
        d = float(rotation_distance(ag, g))
        p = self.profile
        if not self.engaged:
            return [self.q] * 5
        if self.at_goal >= self.satisfied_ticks:  # done, as far as the operator is concerned: relax
            self.at_goal = 0
            self.engaged = bool(self.rng.random() < p.reengage)
            relaxed = _with(self.q, WRJ1=0.5 * self.q[_W] + 0.5 * self.rng.uniform(*p.entry_wrist))
            return _ramp(self.q, relaxed, self.max_step / 2) + [relaxed] * int(self.rng.integers(5, 20))
        if d < p.hold_band:
            return [self.q] * 2
        yaw_err = _wrap(float(yaw(g[3:7]) - yaw(ag[3:7])))
        if abs(d - abs(yaw_err)) < 0.1:  # the remaining error is a turn about the vertical
            aim = self.q[_W] + yaw_err / _WRIST_YAW_GAIN * (1.0 + self.rng.uniform(*p.overshoot))
            if _WRIST_LOW - 0.05 <= aim <= _WRIST_HIGH + 0.05:
                return _ramp(self.q, _with(self.q, WRJ1=aim), self.max_step, hold=2)
        if d > p.max_try:  # hopeless: turn the wrist about a bit, as if looking for a way
            return _ramp(self.q, _with(self.q, WRJ1=self.rng.uniform(_WRIST_LOW, _WRIST_HIGH)), self.max_step, 3)
        if self.attempts_left <= 0:
            return [self.q] * 5  # given up: just hold on
        self.attempts_left -= 1
        move = self._rehearse(obs, d)
        if move is None:
            self.stats["gave_up"] += 1
            return [self.q] * 5
        self.stats["moves_tried"] += 1
        return move

    def _moves(self) -> list[list[np.ndarray]]:
        """Candidate moves from the current command: finger pushes (curl, press, release), with and
        without first swinging the wrist to either end."""
        q, s = self.q, self.max_step
        out = []
        for wrist in (None, _WRIST_LOW, _WRIST_HIGH):
            base = q if wrist is None else _with(q, WRJ1=wrist)
            lead = [] if wrist is None else _ramp(q, base, s)
            for f in _FINGERS:
                curl = _with(base, **{f + "J2": 1.57, f + "J1": 1.3})
                out.append(lead + _ramp(base, curl, 2 * s, hold=3) + _ramp(curl, base, 2 * s))
        order = self.rng.permutation(len(out))[: self.profile.candidates]
        return [out[i] for i in order]

    def _rehearse(self, obs: dict, d_now: float) -> list[np.ndarray] | None:
        """Try candidate moves on the planning copy from the perceived state; the best one, if it gains."""
        sim = self._planner()
        self.stats["rehearsals"] += 1
        sim.mirror(obs, self.q)
        best, best_d = None, d_now - self.profile.min_gain
        with sim.checkpoint() as back_to_start:
            for move in self._moves():
                back_to_start()
                for q in move:
                    sim.step_joints(q)
                o = sim.observe()
                d = float(rotation_distance(o["achieved_goal"], o["desired_goal"]))
                if sim.block_on_palm(o["achieved_goal"][:3]) and d < best_d:
                    best, best_d = move, d
        return best

    def _planner(self):
        if self._sim is None:
            import gymnasium as gym

            import shadowhand_env  # noqa: F401

            self._sim = gym.make(self.env_id).unwrapped
            self._sim.reset(seed=0)
        return self._sim

    # -- the generator interface -----------------------------------------------------------------------
    def frame(self, k, t_us, observation=None):
        if not isinstance(observation, dict) or "desired_goal" not in observation:
            raise SourceError("teleoperator is closed loop: it needs the env observation with every read")
        if self._goal is None or not np.array_equal(self._goal, observation["desired_goal"]):
            self._new_episode(observation)
        self.history.append(observation)
        seen = self.history[0]
        at_goal = float(rotation_distance(seen["achieved_goal"], seen["desired_goal"])) < 0.1
        self.at_goal = self.at_goal + 1 if at_goal else 0
        if not self.queue:
            self.queue = self._decide(self.history[0])  # the oldest kept: `lag` ticks ago
        self.q = self.queue.pop(0)
        p = self.profile
        c = p.tremor_corr
        self.tremor = c * self.tremor + np.sqrt(1 - c * c) * self.rng.normal(0.0, p.tremor_rad, J.N_JOINTS)
        q = J.clip_joints(self.q + self.tremor)
        if p.mode == "joints":
            return JointFrame(int(t_us), q)
        from teleop.retarget import robot_to_human

        self.palm_tremor = c * self.palm_tremor + np.sqrt(1 - c * c) * self.rng.normal(0.0, p.tremor_mm, 3)
        hand = pose_hand(robot_to_human(q), self.side, np.array([0.0, 200.0, 0.0]) + self.palm_tremor, arm=True)
        return HandFrame(timestamp_us=int(t_us), hands=(hand,), frame_id=k)

    def close(self) -> None:
        if self._sim is not None:
            self._sim.close()
            self._sim = None
