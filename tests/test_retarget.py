"""Retargeting: the exact inverse of the synthetic hand, real recordings, holding, filtering, the CLI."""

from __future__ import annotations

import time
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from sagail.cli import main as cli_main
from shadowhand_env.block_env import rest_joint_positions
from shadowhand_env.joints import JOINT_HIGH, JOINT_INDEX, JOINT_LOW, JOINT_NAMES, N_JOINTS
from teleop.frames import HandFrame
from teleop.joint_stream import read_joint_stream
from teleop.leap import HandArrays, load_recording, pack_hands
from teleop.retarget import (
    Retargeter,
    calibrate,
    frame_alphas,
    human_to_robot,
    raw_joint_angles,
    retarget_batch,
    retarget_file,
    robot_to_human,
)
from teleop.sources import SourceError
from teleop.sources.synthetic import palm_orientation, pose_hand

FIXTURES = Path(__file__).resolve().parent / "fixtures" / "leap"
SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "leap"
needs_shared = pytest.mark.skipif(not SHARED.is_dir(), reason="../shared/data/leap/ is absent")
J = JOINT_INDEX
FINGERS = ("FF", "MF", "RF", "LF")
FLEX = [J[f + j] for f in FINGERS for j in ("J2", "J1", "J0")]


@cache
def real(name: str):
    return load_recording(SHARED / name, keep_raw=False)


def random_human_pose(rng) -> np.ndarray:
    """Angles inside the region where the inverse is exact (abduction not faded, thumb lifted)."""
    q = np.zeros(N_JOINTS)
    for f in FINGERS:
        q[J[f + "J3"]] = rng.uniform(-0.5, 0.5)
        q[J[f + "J2"]] = rng.uniform(-0.2, 0.9)
        q[J[f + "J1"]] = q[J[f + "J0"]] = rng.uniform(0.0, 1.3)
    q[J["LFJ4"]] = 0.5 * max(q[J["LFJ2"]], 0.0)
    q[J["THJ4"]] = rng.uniform(-1.0, 1.0)
    q[J["THJ3"]] = rng.uniform(0.35, 1.2)
    q[J["THJ2"]] = rng.uniform(-0.2, 0.2)
    q[J["THJ1"]] = rng.uniform(-0.5, 0.5)
    q[J["THJ0"]] = rng.uniform(-1.5, 0.0)
    return q


def frame(hand, t=0) -> HandFrame:
    return HandFrame(t, (hand,))


# ----------------------------------------------------------------------------------- exact inverse
@pytest.mark.parametrize("side", ["right", "left"])
@pytest.mark.parametrize("carp", [False, True])
def test_inverse_of_the_synthetic_hand(side, carp):
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = random_human_pose(rng)
        orient = palm_orientation(*rng.uniform(-1.0, 1.0, 3))
        h = pose_hand(q, side, palm_position=rng.normal(0, 50, 3), orientation=orient, carp=carp)
        got = raw_joint_angles(pack_hands([frame(h)], side))[0]
        np.testing.assert_allclose(got, q, atol=1e-9)


def test_left_hand_is_the_mirror_of_the_right():
    rng = np.random.default_rng(2)
    q = random_human_pose(rng)
    right = pose_hand(q, "right", orientation=palm_orientation(0.2, 0.3, -0.4))
    left = pose_hand(q, "left", orientation=palm_orientation(0.2, 0.3, -0.4))
    np.testing.assert_allclose(left.digits[2].joints[:, 0], -right.digits[2].joints[:, 0] + 0.0, atol=1e-9)
    np.testing.assert_allclose(
        retarget_batch([frame(left)], "left"), retarget_batch([frame(right)], "right"), atol=1e-9
    )


def random_robot_pose(rng) -> np.ndarray:
    """Shadow angles anywhere inside the limits, MCP flexion up to 1.4 rad, the coupled J0 = J1."""
    q = rng.uniform(JOINT_LOW, JOINT_HIGH)
    for f in FINGERS:
        q[J[f + "J2"]] = rng.uniform(0.0, 1.4)
        q[J[f + "J0"]] = q[J[f + "J1"]]
    return q


# The round trip Shadow angles -> pose_hand -> Retargeter is exact except, by design:
# - LFJ4: Leap's palm is rigid, so the cup is unobservable; it is derived from the little finger's MCP
#   flexion (a grasp synergy) and pose_hand does not pose it;
# - THJ4 below THJ3 = asin(0.3) = 0.305 rad: THJ4 turns the thumb's proximal bone about itself as THJ3 -> 0,
#   so it is faded toward 0 there, and THJ2/THJ1, measured in the frame that faded THJ4 reaches, go with it.
THUMB_TWIST = [J["THJ4"], J["THJ2"], J["THJ1"]]
THUMB_FADE_BELOW = float(np.arcsin(0.3))


def test_round_trip_within_the_limits():
    """200 seeded Shadow poses -> synthetic Leap hand (both sides, turned palm, arm) -> q, within 0.02 rad;
    the batch path gives the live path's answer."""
    rng = np.random.default_rng(11)
    exact = np.ones(N_JOINTS, bool)
    exact[J["LFJ4"]] = False
    for side in ("right", "left"):
        qs = np.array([random_robot_pose(rng) for _ in range(100)])
        frames = []
        for i, q in enumerate(qs):
            orient = palm_orientation(*rng.uniform(-1.0, 1.0, 3))
            h = pose_hand(robot_to_human(q), side, rng.normal(0, 50, 3), orient, carp=bool(i % 2), arm=True)
            frames.append(frame(h, 10_000 * i))
        r = Retargeter(side, alpha=1.0)
        live = np.array([r(f) for f in frames])
        np.testing.assert_allclose(retarget_batch(frames, side, alpha=1.0), live, atol=1e-12)
        err = np.abs(live - qs)
        twist_ok = qs[:, J["THJ3"]] >= THUMB_FADE_BELOW + 1e-3
        err[np.ix_(~twist_ok, THUMB_TWIST)] = 0.0
        assert err[:, exact].max() < 0.02, dict(zip(JOINT_NAMES, err.max(0).round(3), strict=True))


def test_flexed_finger_keeps_its_spread():
    """The reported case: a strongly flexed middle finger (MCP 1.4 rad) and a turned wrist come back."""
    q = rest_joint_positions()
    q[[J["WRJ1"], J["WRJ0"], J["MFJ2"], J["MFJ1"], J["MFJ0"]]] = (-0.3, 0.2, 1.4, 1.2, 1.2)
    got = Retargeter("right", alpha=1.0)(frame(pose_hand(robot_to_human(q), "right", arm=True)))
    keep = np.arange(N_JOINTS) != J["LFJ4"]
    np.testing.assert_allclose(got[keep], q[keep], atol=1e-9)


def test_spread_is_held_parallel_near_ninety_degrees():
    """Within ~0.16 rad of J2 = 90° the abduction fades continuously to parallel fingers (Shadow J3 = 0);
    past 90° of human flexion it is measured again, and the finger's hinge axis (so its J1) never flips."""
    flex = np.linspace(1.3, 1.9, 61)
    q = np.zeros((len(flex), N_JOINTS))
    q[:, J["THJ3"]] = 0.5
    q[:, [J[f + "J3"] for f in FINGERS]] = 0.3
    q[:, [J[f + "J1"] for f in FINGERS]] = q[:, [J[f + "J0"] for f in FINGERS]] = 0.7
    q[:, [J[f + "J2"] for f in FINGERS]] = flex[:, None]
    frames = [frame(pose_hand(robot_to_human(x)), 10_000 * i) for i, x in enumerate(q)]
    got = retarget_batch(frames, alpha=1.0)
    for f in FINGERS:
        j3 = got[:, J[f + "J3"]]
        np.testing.assert_allclose(j3[(flex <= 1.4) | (flex >= 1.74)], 0.3, atol=1e-9)
        np.testing.assert_allclose(j3[(flex >= 1.55) & (flex <= 1.59)], 0.0, atol=1e-9)
        assert np.abs(np.diff(j3)).max() < 0.06  # continuous
        # J1's hinge axis is turned with the held spread: a small error in the fade band only
        np.testing.assert_allclose(got[:, J[f + "J1"]], 0.7, atol=0.02)
        np.testing.assert_allclose(got[(flex <= 1.4) | (flex >= 1.74), J[f + "J1"]], 0.7, atol=1e-9)
        np.testing.assert_allclose(got[:, J[f + "J2"]], np.minimum(flex, JOINT_HIGH[J[f + "J2"]]), atol=1e-9)


@pytest.mark.parametrize("joint", ["WRJ0", "WRJ1"])
def test_wrist_from_the_forearm(joint):
    q = np.zeros(N_JOINTS)
    q[J[joint]] = 0.3 if joint == "WRJ0" else -0.4
    h = pose_hand(q, "right", orientation=palm_orientation(0.5, -0.3, 0.8), arm=True)
    got = raw_joint_angles(pack_hands([frame(h)]))[0]
    assert got[J[joint]] == pytest.approx(q[J[joint]], abs=1e-9)
    no_arm = raw_joint_angles(pack_hands([frame(pose_hand(q, "right"))]))[0]
    assert no_arm[J["WRJ0"]] == no_arm[J["WRJ1"]] == 0.0


# --------------------------------------------------------------------------------------- pipeline
def test_outputs_are_clipped_finite_and_coupled():
    rng = np.random.default_rng(3)
    frames = [frame(pose_hand(rng.uniform(-3, 3, N_JOINTS)), 10_000 * i) for i in range(50)]
    q = retarget_batch(frames)
    assert np.isfinite(q).all() and (q >= JOINT_LOW).all() and (q <= JOINT_HIGH).all()
    for f in FINGERS:
        np.testing.assert_array_equal(q[:, J[f + "J0"]], q[:, J[f + "J1"]])


def test_missing_and_nan_bones_hold_the_last_pose():
    rng = np.random.default_rng(4)
    hands = [pose_hand(random_human_pose(rng)) for _ in range(6)]
    frames = [frame(h, 10_000 * i) for i, h in enumerate(hands)]
    frames[2] = HandFrame(20_000, ())  # hand out of view
    a = pack_hands(frames)
    a.joints[4, 1, 3] = np.nan  # index tip lost
    q = retarget_batch(a, smooth=False)
    assert np.isfinite(q).all()
    np.testing.assert_array_equal(q[2], q[1])
    np.testing.assert_array_equal(q[4, [J["FFJ1"], J["FFJ0"]]], q[3, [J["FFJ1"], J["FFJ0"]]])
    assert q[4, J["MFJ2"]] != q[3, J["MFJ2"]]  # the other fingers go on
    none_yet = retarget_batch([HandFrame(0, ())], smooth=False)[0]
    np.testing.assert_allclose(none_yet, np.clip(0.0, JOINT_LOW, JOINT_HIGH), atol=1e-12)


def test_live_path_equals_batch_path():
    rec = load_recording(FIXTURES / "grasp-0.1.json.lz")
    frames = list(rec.frames)
    frames[7] = HandFrame(frames[7].timestamp_us, ())
    batch = retarget_batch(frames)
    r = Retargeter()
    live = np.array([r(f) for f in frames])
    np.testing.assert_allclose(live, batch, atol=1e-12)


def test_filter_is_rate_independent():
    """A step seen at 50 Hz and at 200 Hz is filtered to the same value at the same time."""
    a100 = frame_alphas(np.arange(0, 100_001, 10_000), 0.2)
    a50 = frame_alphas(np.arange(0, 100_001, 20_000), 0.2)
    a200 = frame_alphas(np.arange(0, 100_001, 5_000), 0.2)
    remaining = [np.prod(1 - a[1:]) for a in (a100, a50, a200)]
    np.testing.assert_allclose(remaining, remaining[0], rtol=1e-12)
    assert a100[1] == pytest.approx(0.2)


def test_alpha_one_is_unfiltered():
    rec = load_recording(FIXTURES / "grasp-0.1.json.lz")
    np.testing.assert_array_equal(retarget_batch(rec.frames, alpha=1.0), retarget_batch(rec.frames, smooth=False))


def test_calibration_maps_the_neutral_segment_to_the_zero_pose():
    rng = np.random.default_rng(5)
    offset = random_human_pose(rng) * 0.1
    q0 = np.zeros(N_JOINTS)
    q0[J["THJ3"]] = 0.5
    frames = [frame(pose_hand(q0 + offset + rng.normal(0, 1e-3, N_JOINTS)), 10_000 * i) for i in range(30)]
    off = calibrate(frames, stop=20)
    q = retarget_batch(frames, offsets=off, smooth=False)
    target = np.clip(np.zeros(N_JOINTS), JOINT_LOW, JOINT_HIGH)
    assert np.abs(np.median(q[:20], 0) - target)[FLEX].max() < 0.01


def test_human_ranges_map_onto_the_abduction_range():
    q = np.zeros((2, N_JOINTS))
    q[0, [J["FFJ3"], J["LFJ3"]]] = (-0.26, -0.91)
    q[1, [J["FFJ3"], J["LFJ3"]]] = (0.22, -0.03)
    r = human_to_robot(q)
    np.testing.assert_allclose(r[:, [J["FFJ3"], J["LFJ3"]]], [[-0.349, -0.349], [0.349, 0.349]], atol=1e-12)
    np.testing.assert_array_equal(r[:, FLEX], q[:, FLEX])


# ------------------------------------------------------------------------------------ real files
@needs_shared
@pytest.mark.parametrize(
    "name",
    [
        "pinch-57fps.json.lz",
        "pinch.json.lz",
        "HandSplay-110fps.json.lz",
        "grab.json.lz",
        "three-claps.json.lz",
    ],
)
def test_real_recordings_retarget_inside_the_limits(name):
    rec = real(name)
    for side in rec.sides():
        q = retarget_batch(rec.frames, side)
        assert q.shape == (len(rec.frames), N_JOINTS)
        assert np.isfinite(q).all() and (q >= JOINT_LOW).all() and (q <= JOINT_HIGH).all()
        assert np.ptp(q[:, FLEX], axis=0).max() > 0.1  # the fingers move


@needs_shared
def test_grab_opens_closes_and_opens():
    q = retarget_batch(real("grab.json.lz").frames)
    flex = q[:, FLEX].mean(1)
    k = int(np.argmax(flex))
    assert flex[:10].mean() < 0.3 and flex[k] > 0.8 and flex[-10:].mean() < 0.3
    assert 0 < k < len(flex) - 1


@needs_shared
def test_hand_splay_uses_the_spread_range():
    q = retarget_batch(real("HandSplay-110fps.json.lz").frames)
    for f in FINGERS:
        i = J[f + "J3"]
        assert np.ptp(q[:, i]) >= 0.5 * (JOINT_HIGH[i] - JOINT_LOW[i]), f


@needs_shared
def test_bone_bases_agree_with_geometry():
    """pinch-57fps has bone bases: using them or not changes the flexion angles only a little."""
    a = pack_hands(real("pinch-57fps.json.lz").frames)
    no_bases = HandArrays(*[np.full_like(a.bases, np.nan) if i == 7 else x for i, x in enumerate(a)])
    with_b, without = raw_joint_angles(a), raw_joint_angles(no_bases)
    assert np.abs(with_b - without)[:, FLEX].max() < 0.15


# ----------------------------------------------------------------------------------- file + CLI
def test_retarget_file_and_cli(tmp_path, capsys):
    out = tmp_path / "joints.csv"
    summary = retarget_file(FIXTURES / "grasp-0.1.json.lz", out)
    assert summary["frames"] == 80 and summary["missing_hand"] == 0
    s = read_joint_stream(out)
    rec = load_recording(FIXTURES / "grasp-0.1.json.lz")
    np.testing.assert_array_equal(s.positions, retarget_batch(rec.frames))  # bit-exact through the file
    assert s.timestamp_us[0] == 0
    assert cli_main(["retarget", str(FIXTURES / "claps-stream.jsonl"), "--out", str(tmp_path / "l.jsonl"),
                     "--hand", "left"]) == 0  # fmt: skip
    assert len(read_joint_stream(tmp_path / "l.jsonl").timestamp_us) == 30
    assert cli_main(["retarget", str(FIXTURES / "grasp-0.1.json.lz"), "--out", str(tmp_path / "x.csv"),
                     "--hand", "left"]) == 2  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("sagail retarget: error:") and "no left hand" in err
    assert not (tmp_path / "x.csv").exists() and list(tmp_path.glob("*.partial")) == []


def test_retarget_file_bad_input_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.json.lz"
    bad.write_text((FIXTURES / "grasp-0.1.json.lz").read_text()[:500])
    with pytest.raises(SourceError):
        retarget_file(bad, tmp_path / "o.csv")
    assert cli_main(["retarget", str(bad), "--out", str(tmp_path / "o.csv")]) == 2
    assert "truncated" in capsys.readouterr().err
    assert not (tmp_path / "o.csv").exists()


# ----------------------------------------------------------------------------------- speed
def test_batch_throughput_and_live_latency():
    """Guards against an order-of-magnitude slowdown (a lost vectorisation), not a figure: those come from
    benchmarks/retarget_throughput.py (182k frames/s, 0.29 ms a frame on the Xeon; ~1 ms a frame was seen on an
    AVX2 EPYC under CI), so the bounds leave room for slower machines."""
    rec = load_recording(FIXTURES / "grasp-0.1.json.lz")
    a = pack_hands(rec.frames * 125)  # 10,000 frames
    a = a._replace(timestamp_us=np.arange(a.n_frames) * 10_000)
    best = min(_timed(lambda: retarget_batch(a)) for _ in range(3))
    assert a.n_frames / best > 5_000
    r = Retargeter()
    per = [_timed(lambda f=f: r(f)) for f in rec.frames]
    assert float(np.median(per)) < 5e-3


def _timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t
