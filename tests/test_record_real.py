"""Recording on the real PyBullet env with the real sources: the teleoperator -> record -> export ->
re-record round trip, every real Leap recording through `sagail record` and `sagail retarget`, and the
teleoperator through `sagail record --keep --option`."""

from __future__ import annotations

import contextlib
import io
import json
import math

import numpy as np
import pytest
from mcap.reader import make_reader

from sagail.cli import main as cli_main
from teleop.export import export_joint_stream
from teleop.joint_stream import read_joint_stream
from teleop.mcap_io import load_episodes, read_messages
from teleop.record import RecordConfig, record

pytest.importorskip("pybullet")

Z_ENV = "ShadowHandBlockRotateZ-v0"
CREATED = "2024-01-01T00:00:00Z"
# Run seeds whose teleoperator keeps episodes early (measured): hand mode, seed 9 keeps attempts 2 and
# 11 (~7 s); joints mode, seed 9 keeps attempt 2 (~2 s). The attempt budgets leave room beyond that.
HAND_SEED, HAND_KEEP, HAND_ATTEMPTS = 9, 2, 20
JOINTS_SEED = 9


def topic_bytes(path, topic: str) -> list[bytes]:
    with open(path, "rb") as f:
        return [m.data for _, _, m in make_reader(f).iter_messages(topics=[topic], log_time_order=False)]


def run_cli(*args) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = cli_main([*map(str, args)])
    return rc, err.getvalue()


# ------------------------------------------------------------------------------------------ round trip


@pytest.fixture(scope="module")
def teleop_recording(tmp_path_factory):
    """Leap-hand frames from the teleoperator, retargeted on the fly, on the real Z task."""
    out = tmp_path_factory.mktemp("teleop") / "first"
    synthetic = {
        "generator": "teleoperator",
        "seed": HAND_SEED,
        "duration_s": 4.0 * HAND_ATTEMPTS,
        "options": {"mode": "hand"},
    }
    res = record(
        RecordConfig("synthetic", out, synthetic, env_id=Z_ENV, episodes=HAND_ATTEMPTS, seed=HAND_SEED,
                     keep=HAND_KEEP, created=CREATED, progress=False)
    )  # fmt: skip
    assert res.kept >= 1, f"seed {HAND_SEED} kept nothing in {res.attempted} attempts: {res.rejection_reasons}"
    return res


@pytest.mark.parametrize("suffix", [".csv", ".jsonl"])
def test_teleoperator_record_export_rerecord_is_byte_exact(teleop_recording, tmp_path, suffix):
    first = teleop_recording
    assert first.kept == HAND_KEEP and first.session["status"] == "complete"
    joints = tmp_path / f"demos{suffix}"
    summary = export_joint_stream(first.out_dir, joints)
    assert (summary["episodes"], summary["frames"], summary["skipped"]) == (first.kept, 100 * first.kept, [])
    stream = read_joint_stream(joints)
    assert [e["seed"] for e in stream.episodes] == [load_episodes(p)[0].metadata["seed"] for p in first.paths]
    again = record(
        RecordConfig("joints", tmp_path / "again", {"path": joints}, env_id=Z_ENV, episodes=None,
                     created=CREATED, progress=False)
    )  # fmt: skip
    assert (again.attempted, again.kept, again.rejected) == (first.kept, first.kept, 0)
    on_disk = [json.loads((r.out_dir / "session.json").read_text()) for r in (first, again)]
    assert on_disk[0]["kept"] == on_disk[1]["kept"] == first.kept
    assert [p.name for p in again.paths] == [p.name for p in first.paths]
    for a, b in zip(first.paths, again.paths, strict=True):
        steps = topic_bytes(a, "/step")
        assert len(steps) == 100 and steps == topic_bytes(b, "/step")
        assert topic_bytes(a, "/final") == topic_bytes(b, "/final")
        assert topic_bytes(a, "/joint_targets") == topic_bytes(b, "/joint_targets")
        assert read_messages(a, "/joint_targets") == read_messages(b, "/joint_targets")
        ea, eb = load_episodes(a)[0], load_episodes(b)[0]
        for key in ("seed", "initial_quat", "goal_quat", "length", "return", "max_hold_steps"):
            assert ea.metadata[key] == eb.metadata[key], key
        assert ea.metadata["max_hold_steps"] > 5
        assert ea.metadata["source"] == "synthetic" and eb.metadata["source"] == "joints"


# ------------------------------------------------------------------------------------ real Leap files

LEAP_RUNS = [
    ("HandSplay-110fps.json.lz", "right"),
    ("grab.json.lz", "right"),
    ("pinch-57fps.json.lz", "right"),
    ("pinch.json.lz", "right"),
    ("three-claps.json.lz", "left"),
    ("three-claps.json.lz", "right"),
]


@pytest.mark.parametrize(("name", "hand"), LEAP_RUNS, ids=[f"{n.split('.')[0]}-{h}" for n, h in LEAP_RUNS])
def test_real_leap_recordings_record_and_retarget(shared_dir, tmp_path, name, hand):
    """One 25-step episode each (the files hold 2.3-3.7 s, under a 100-step episode), then the file as
    a joint stream; both exit 0 and write what they say."""
    path = shared_dir / "data" / "leap" / name
    assert path.exists(), path
    out = tmp_path / "rec"
    rc, err = run_cli("record", "--source", "leap-replay", "--input", path, "--out", out, "--episodes", 1,
                      "--episode-length", 25, "--hand", hand, "--env", Z_ENV)  # fmt: skip
    assert rc == 0, err
    session = json.loads((out / "session.json").read_text())
    assert session["attempted"] == 1 and session["status"] == "complete", session["status"]
    assert session["settings"]["hand"] == hand and session["source_stats"]["frames"] > 0
    assert not list(out.glob("*.partial"))
    for ep in load_episodes(out):  # kept or not (the hold filter decides), a kept file is whole
        assert len(ep) == 25 and np.all(np.isfinite(ep.joint_targets))
        assert (out / ep.metadata["source_file"]).resolve() == path.resolve()  # relative to the session
    csv = tmp_path / "joints.csv"
    rc, err = run_cli("retarget", path, "--out", csv, "--hand", hand)
    assert rc == 0, err
    stream = read_joint_stream(csv)
    assert len(stream.positions) > 0 and np.all(np.isfinite(stream.positions))
    assert not list(tmp_path.glob("*.partial"))


# ---------------------------------------------------------------------------------------------- CLI


def test_cli_teleoperator_keep_and_option(tmp_path):
    out = tmp_path / "o"
    rc, err = run_cli("record", "--source", "synthetic", "--generator", "teleoperator", "--option", "mode=joints",
                      "--keep", 1, "--episodes", 30, "--seed", JOINTS_SEED, "--out", out)  # fmt: skip
    assert rc == 0, err
    session = json.loads((out / "session.json").read_text())
    assert session["kept"] == 1 and 1 <= session["attempted"] <= 30 and session["status"] == "complete"
    assert f"{session['attempted']} attempted, 1 kept" in err
    attempts = session["episodes"]
    assert len(attempts) == session["attempted"]
    for a in attempts:
        assert isinstance(a["goal_distance"], float) and 0.0 <= a["goal_distance"] <= math.pi + 1e-9, a
    kept = [a for a in attempts if a["kept"]]
    assert len(kept) == 1 and kept[0]["max_hold_steps"] > 5 and not attempts[-1]["reason"]
    settings = session["settings"]["source_kwargs"]
    assert settings["generator"] == "teleoperator" and settings["options"]["mode"] == "joints"
    (ep,) = load_episodes(out)
    assert ep.metadata["source"] == "synthetic" and ep.metadata["attempt"] == kept[0]["attempt"]
