"""The `teleoperator` synthetic generator on the real PyBullet Z task: deterministic, closed loop only,
strict about its options, joint or Leap-hand output, reaches and holds easy goals and not far ones."""

from __future__ import annotations

import contextlib
import io
import json

import gymnasium as gym
import numpy as np
import pytest
from mcap.reader import make_reader

import shadowhand_env  # noqa: F401  (registers the env ids)
from sagail.cli import main as cli_main
from shadowhand_env import joints as J
from shadowhand_env import rotations
from shadowhand_env.goals import rotation_distance
from teleop.frames import HandFrame, JointFrame
from teleop.hold import hold_stats
from teleop.record import RecordConfig, record
from teleop.retarget import Retargeter
from teleop.sources.base import SourceError, make_source
from teleop.sources.teleoperator import Teleoperator

pytest.importorskip("pybullet")

Z_ENV = "ShadowHandBlockRotateZ-v0"
CREATED = "2024-01-01T00:00:00Z"
IDENTITY = [1.0, 0.0, 0.0, 0.0]
EASY = 0.3  # +0.3 rad about z: within the wrist's reach (WRJ1 turns the block at gain -1, down to -0.489)
OUT_OF_WRIST_REACH = -0.3  # needs WRJ1 = +0.3 > its 0.14 limit: the operator rehearses finger moves
FAR = 2.8  # beyond max_try: the operator only fiddles with the wrist


def yaw_goal(angle: float) -> list[float]:
    return rotations.from_axis_angle(np.array([0.0, 0.0, 1.0]), angle).tolist()


def teleop(seed: int, mode: str, duration_s: float = 4.0, **options):
    src = make_source(
        "synthetic", generator="teleoperator", seed=seed, duration_s=duration_s, options={"mode": mode, **options}
    )
    src.open()
    return src


def hand_arrays(frame: HandFrame) -> np.ndarray:
    (hand,) = frame.hands
    parts = [hand.palm_position, hand.palm_normal, hand.direction, hand.wrist, hand.elbow]
    return np.concatenate([np.ravel(p) for p in parts] + [d.joints.ravel() for d in hand.digits])


def run_episode(seed: int, angle: float, mode: str = "joints", steps: int = 100, env_seed: int | None = None):
    """One episode from yaw 0 to yaw `angle`, the source stepping the env directly (one frame a tick,
    hand frames through the recorder's retargeter). -> dict of frames, targets, successes, stats."""
    env = gym.make(Z_ENV)
    src = teleop(seed, mode)
    retarget = Retargeter("right") if mode == "hand" else None
    try:
        options = {"initial_quat": IDENTITY, "goal_quat": yaw_goal(angle)}
        obs, _ = env.reset(seed=seed if env_seed is None else env_seed, options=options)
        frames, targets, successes, observations = [], [], [], [obs["observation"]]
        for _ in range(steps):
            frame = src.read(obs)
            q = np.asarray(frame.positions if retarget is None else retarget(frame), dtype=np.float64)
            obs, _, _, _, info = env.step(J.joints_to_action(q))
            frames.append(frame)
            targets.append(q)
            successes.append(bool(info["is_success"]))
            observations.append(obs["observation"])
        final = float(rotation_distance(obs["achieved_goal"], obs["desired_goal"]))
        return {
            "frames": frames,
            "targets": np.array(targets),
            "observations": np.array(observations),
            "successes": successes,
            "hold": hold_stats(successes),
            "final_distance": final,
            "stats": dict(src.generator.stats),
        }
    finally:
        src.close()
        env.close()


# ------------------------------------------------------------------------------------------ determinism


@pytest.mark.parametrize("mode", ["joints", "hand"])
def test_same_seed_same_episode_same_frames_and_targets(mode):
    """A goal the wrist cannot reach, so the planning copy (finger-move rehearsals) is on the path."""
    a = run_episode(5, OUT_OF_WRIST_REACH, mode, steps=60)
    b = run_episode(5, OUT_OF_WRIST_REACH, mode, steps=60)
    assert a["stats"]["rehearsals"] >= 1, a["stats"]
    assert a["stats"] == b["stats"]
    assert [f.timestamp_us for f in a["frames"]] == [f.timestamp_us for f in b["frames"]]
    assert [f.timestamp_us for f in a["frames"]] == [40_000 * k for k in range(60)]
    if mode == "hand":
        for fa, fb in zip(a["frames"], b["frames"], strict=True):
            assert hand_arrays(fa).tobytes() == hand_arrays(fb).tobytes()
    assert a["targets"].tobytes() == b["targets"].tobytes()
    assert a["observations"].tobytes() == b["observations"].tobytes()
    other = run_episode(6, OUT_OF_WRIST_REACH, mode, steps=20)
    assert not np.array_equal(other["targets"], a["targets"][:20])  # the seed matters


def step_bytes(path) -> list[bytes]:
    with open(path, "rb") as f:
        return [m.data for _, _, m in make_reader(f).iter_messages(topics=["/step"], log_time_order=False)]


def test_record_twice_with_the_same_seed_gives_the_same_bytes(tmp_path):
    # seed 9 keeps its 2nd attempt (measured); up to 4 attempts so small behaviour changes still keep one
    def run(name):
        synthetic = {"generator": "teleoperator", "seed": 9, "duration_s": 16.0, "options": {"mode": "hand"}}
        return record(
            RecordConfig("synthetic", tmp_path / name, synthetic, env_id=Z_ENV, episodes=4, seed=9, keep=1,
                         created=CREATED, progress=False)
        )  # fmt: skip

    a, b = run("a"), run("b")
    assert a.kept == 1, f"seed 9 kept nothing in 4 attempts ({a.rejection_reasons}): pick another seed"
    assert (a.attempted, a.kept) == (b.attempted, b.kept)
    for pa, pb in zip(a.paths, b.paths, strict=True):
        assert step_bytes(pa) == step_bytes(pb) and len(step_bytes(pa)) == 100
        assert pa.read_bytes() == pb.read_bytes()  # `created` fixed: the whole file
    strip = ("file",)
    assert [{k: v for k, v in e.items() if k not in strip} for e in a.session["episodes"]] == [
        {k: v for k, v in e.items() if k not in strip} for e in b.session["episodes"]
    ]  # the rejected attempts went the same way too


# ---------------------------------------------------------------------------------------- bad input


def test_refuses_to_run_without_an_observation():
    src = teleop(0, "joints")
    try:
        assert src.closed_loop
        for bad in (None, {"observation": np.zeros(61)}, np.zeros(61)):
            with pytest.raises(SourceError) as e:
                src.read(bad)
            assert "closed loop" in str(e.value) and "\n" not in str(e.value)
    finally:
        src.close()


def test_refuses_unknown_and_bad_options():
    with pytest.raises(SourceError, match=r"unknown option\(s\) \['bogus'\]; known: .*'lag_s'") as e:
        teleop(0, "joints", bogus=1)
    assert "\n" not in str(e.value)
    with pytest.raises(SourceError, match="mode must be 'hand' or 'joints'"):
        teleop(0, "feet")
    bad = [
        ({"speed": 0}, "speed must be a number > 0"),
        ({"lag_s": -0.1}, "lag_s must be >= 0"),
        ({"lag_s": [0.1, 0.2, 0.3]}, "lag_s wants a number or"),
        ({"tremor_corr": 1.5}, r"tremor_corr must be in \[0, 1\]"),
        ({"attempts": "x"}, "attempts must be an integer"),
        ({"env_id": "Nope-v0"}, "unknown env_id 'Nope-v0'"),
    ]
    for options, match in bad:
        with pytest.raises(SourceError, match=match):
            teleop(0, "joints", **options)
    assert teleop(0, "joints", lag_s=0.15, attempts=1).generator.profile.lag_s == (0.15, 0.15)


def test_cli_bad_option_is_one_line_and_creates_nothing(tmp_path):
    for option, match in (("bogus=1", "unknown option(s) ['bogus']"), ("speed=0", "speed must be")):
        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            rc = cli_main(["record", "--source", "synthetic", "--generator", "teleoperator", "--option", option,
                           "--out", str(tmp_path / "o"), "--episodes", "1"])  # fmt: skip
        assert rc == 2 and err.getvalue().strip().count("\n") == 0, err.getvalue()
        assert match in err.getvalue()
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------------------------------ the frames


def test_joints_mode_gives_joint_frames_within_limits():
    src = teleop(1, "joints")
    assert src.produces == "joints" and isinstance(src.generator, Teleoperator)
    src.close()
    ep = run_episode(1, EASY, "joints", steps=50)
    assert all(type(f) is JointFrame and f.positions.shape == (J.N_JOINTS,) for f in ep["frames"])
    q = ep["targets"]
    assert np.all(np.isfinite(q)) and np.all(q >= J.JOINT_LOW) and np.all(q <= J.JOINT_HIGH)
    assert np.ptp(q[:, J.JOINT_INDEX["WRJ1"]]) > 0.1  # the wrist is what turns the block


@pytest.mark.parametrize("side", ["right", "left"])
def test_hand_mode_gives_hand_frames_that_retarget_within_limits(side):
    """Leap frames of one hand (with an arm) that the recorder's retargeter maps into the joint limits;
    unfiltered, the retargeter gives back the operator's commanded joints (WRJ1 exactly)."""
    env = gym.make(Z_ENV)
    src = make_source("synthetic", generator="teleoperator", seed=1, duration_s=2.0, hand=side,
                      options={"mode": "hand"})  # fmt: skip
    src.open()
    assert src.produces == "hand"
    live, raw = Retargeter(side), Retargeter(side, smooth=False)
    try:
        obs, _ = env.reset(seed=1, options={"initial_quat": IDENTITY, "goal_quat": yaw_goal(EASY)})
        errors = []
        for _ in range(50):
            frame = src.read(obs)
            assert isinstance(frame, HandFrame) and len(frame.hands) == 1
            (hand,) = frame.hands
            assert hand.side == side and hand.wrist is not None and hand.elbow is not None
            g = src.generator
            commanded = J.clip_joints(g.q + g.tremor)  # what the operator meant this tick
            q = live(frame)
            assert np.all(np.isfinite(q)) and np.all(q >= J.JOINT_LOW) and np.all(q <= J.JOINT_HIGH)
            errors.append(np.abs(raw(frame) - commanded))
            obs, *_ = env.step(J.joints_to_action(q))
    finally:
        src.close()
        env.close()
    err = np.max(errors, axis=0)
    assert err[J.JOINT_INDEX["WRJ1"]] < 1e-6
    assert err.max() < 0.15, dict(zip(J.JOINT_NAMES, err.round(3), strict=True))


# ------------------------------------------------------------------------------------------- behaviour


@pytest.mark.parametrize("mode", ["joints", "hand"])
def test_easy_goal_is_reached_and_held(mode):
    """yaw 0 -> yaw +0.3: measured held > 5 steps in 4/5 (joints) and 5/5 (hand) of seeds 0-4, 19/20 and
    20/20 of seeds 0-19; 3 of 5 leaves room for the operator's human imperfections."""
    held = []
    for seed in range(5):
        ep = run_episode(seed, EASY, mode)
        held.append(ep["hold"].max_hold_steps)
    assert sum(h > 5 for h in held) >= 3, held


def test_far_goal_is_not_reached():
    for seed in range(3):
        ep = run_episode(seed, FAR, "joints")
        assert ep["hold"].success_steps == 0 and ep["final_distance"] > 2.0, (seed, ep["final_distance"])
        assert ep["stats"]["rehearsals"] == 0  # hopeless: no finger moves rehearsed


def test_stats_count_episodes():
    """A new goal in the observation starts a new episode in the operator's mind."""
    env = gym.make(Z_ENV)
    src = teleop(2, "joints")
    try:
        assert src.generator.stats == {"episodes": 0, "rehearsals": 0, "moves_tried": 0, "gave_up": 0}
        for k, angle in enumerate((EASY, FAR, OUT_OF_WRIST_REACH)):
            obs, _ = env.reset(seed=k, options={"initial_quat": IDENTITY, "goal_quat": yaw_goal(angle)})
            for _ in range(25):
                obs, *_ = env.step(J.joints_to_action(src.read(obs).positions))
            assert src.generator.stats["episodes"] == k + 1
        st = src.generator.stats
        assert st["rehearsals"] >= 1 and st["moves_tried"] + st["gave_up"] == st["rehearsals"]
        assert src.stats["frames"] == 75
        json.dumps(st)  # plain numbers
    finally:
        src.close()
        env.close()
