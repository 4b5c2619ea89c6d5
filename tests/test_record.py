"""The recording loop on a tiny fake goal env and crafted sources, the CLI, and (with the real sources
and env) the synthetic -> record -> export -> re-record round trip."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from mcap.reader import make_reader
from test_mcap_io import validate

from sagail.cli import main as cli_main
from shadowhand_env import rotations
from shadowhand_env.goals import BLOCK_ROTATION
from shadowhand_env.joints import JOINT_INDEX, JOINT_NAMES, N_JOINTS, action_to_targets, actuators_to_joints
from teleop.frames import JointFrame
from teleop.hold import hold_stats
from teleop.mcap_io import load_episodes
from teleop.record import RecordConfig, RecordError, TickFeed, episode_seed, record
from teleop.sources.base import _REGISTRY, Source, SourceError

FAKE_ENV = "FakeBlockHold-v0"
WRIST = JOINT_INDEX["WRJ1"]  # the fake env turns the block to the goal while WRJ1 is above its centre


class FakeBlockEnv(gym.Env):
    """The hand task's spaces without physics. The block sits at its initial yaw and snaps to the goal
    while action[0] > 0; the reset consumes the rng like the real env (goals only when not given as
    options, then position noise), so a reset with options differs from one with the seed alone."""

    def __init__(self) -> None:
        box = spaces.Box(-np.inf, np.inf, (7,), dtype=np.float64)
        self.observation_space = spaces.Dict(
            {"observation": spaces.Box(-np.inf, np.inf, (61,), dtype=np.float64), "achieved_goal": box,
             "desired_goal": box}
        )  # fmt: skip
        self.action_space = spaces.Box(-1.0, 1.0, (20,), dtype=np.float32)
        self.dt = 0.04
        self.initial_quat = np.array([1.0, 0, 0, 0])
        self.resets = 0

    def _yaw_quat(self, rng) -> np.ndarray:
        return rotations.from_axis_angle(np.array([0.0, 0.0, 1.0]), rng.uniform(-np.pi, np.pi))

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        options = options or {}
        rng = self.np_random
        init = options.get("initial_quat")
        goal = options.get("goal_quat")
        self.initial_quat = self._yaw_quat(rng) if init is None else np.asarray(init, float)
        goal = self._yaw_quat(rng) if goal is None else np.asarray(goal, float)
        if rotations.angle_between(self.initial_quat, goal) < 0.5:  # keep the start away from the goal
            goal = rotations.multiply(rotations.from_axis_angle(np.array([0.0, 0.0, 1.0]), 1.0), goal)
        self.goal = np.concatenate([[0.0, 0.0, 0.05], goal])
        self.pos = np.array([0.0, 0.0, 0.05]) + rng.normal(0, 0.002, 3)
        self.quat = self.initial_quat.copy()
        self.q = np.zeros(24)
        self.resets += 1
        return self._obs(), {"is_success": False}

    def _obs(self):
        ag = np.concatenate([self.pos, self.quat])
        return {
            "observation": np.concatenate([self.q, np.zeros(30), self.pos, self.quat]),
            "achieved_goal": ag,
            "desired_goal": self.goal.copy(),
        }

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        assert action.shape == (20,) and np.all(np.abs(action) <= 1.0)
        self.q = actuators_to_joints(action_to_targets(action))  # perfect position control
        self.quat = self.goal[3:] if action[0] > 0 else self.initial_quat
        obs = self._obs()
        ok = bool(BLOCK_ROTATION.success(obs["achieved_goal"], obs["desired_goal"]))
        return obs, float(ok) - 1.0, False, False, {"is_success": ok}


if FAKE_ENV not in gym.registry:
    gym.register(FAKE_ENV, entry_point=FakeBlockEnv, max_episode_steps=100)


class HoldPatternSource(Source):
    """Joint frames whose wrist holds the goal for `holds[k]` ticks in episode k (starting at tick
    `start`), at `rate_hz`, other joints seeded noise; `nan_at` puts a NaN in that frame; `plan` makes it
    carry its own episodes (seeds and goals), like a joint-stream file."""

    name = "test-holds"
    produces = "joints"

    def __init__(self, holds=(8,), length=100, rate_hz=25.0, start=10, seed=0, nan_at=None, plan=None):
        super().__init__()
        self.holds, self.length, self.rate_hz, self.start = list(holds), length, rate_hz, start
        self.nan_at, self.plan = nan_at, plan
        self.rng = np.random.default_rng(seed)
        self.n = 0
        self.total = int(len(self.holds) * length * rate_hz / 25.0)
        self.closed = False

    def read(self, observation=None):
        if self.n >= self.total:
            return None
        per_episode = self.length * self.rate_hz / 25.0
        k, i = int(self.n // per_episode), self.n % per_episode
        tick = i * 25.0 / self.rate_hz
        q = 0.1 * self.rng.standard_normal(N_JOINTS)
        q[WRIST] = 0.1 if self.start <= tick < self.start + self.holds[k] else -0.4
        if self.nan_at == self.n:
            q[3] = np.nan
        ts = int(round(self.n * 1e6 / self.rate_hz))
        if self.plan is not None:  # episode-relative clock, as an exported stream has
            ts = int(round(i * 1e6 / self.rate_hz))
        self.n += 1
        self.stats["frames"] += 1
        return JointFrame(ts, q, episode=k if self.plan is not None else None)

    def episodes(self):
        return self.plan

    def close(self):
        self.closed = True
        super().close()


@pytest.fixture(autouse=True)
def test_sources(monkeypatch):
    """The crafted sources, registered for each test only (so registry-wide contract tests elsewhere
    never see them)."""
    for cls in (HoldPatternSource, RestPoseSource):
        monkeypatch.setitem(_REGISTRY, cls.name, cls)


def cfg(tmp_path, holds=(8,), name="rec", **kw) -> RecordConfig:
    source_kwargs = {"holds": list(holds), **kw.pop("source_kwargs", {})}
    return RecordConfig(
        source="test-holds",
        out_dir=tmp_path / name,
        source_kwargs=source_kwargs,
        env_id=kw.pop("env_id", FAKE_ENV),
        episodes=kw.pop("episodes", len(holds)),
        created="2024-01-01T00:00:00Z",
        progress=False,
        **kw,
    )


def step_bytes(path) -> list[bytes]:
    with open(path, "rb") as f:
        return [m.data for _, _, m in make_reader(f).iter_messages(topics=["/step"], log_time_order=False)]


def test_hold_filter_decides_what_is_kept(tmp_path):
    holds = [8, 5, 6, 0, 30]
    res = record(cfg(tmp_path, holds))
    assert (res.attempted, res.kept, res.rejected) == (5, 3, 2)
    assert [p.name for p in res.paths] == [
        "episode_000000.mcap",
        "episode_000001.mcap",
        "episode_000002.mcap",
    ]
    assert res.rejection_reasons == {"goal not held long enough": 1, "goal never reached": 1}
    session = json.loads((res.out_dir / "session.json").read_text())
    assert session["kept"] == 3 and session["rejected"] == 2 and session["status"] == "complete"
    assert [e["kept"] for e in session["episodes"]] == [True, False, True, False, True]
    assert [e["max_hold_steps"] for e in session["episodes"]] == holds
    assert session["settings"]["seed"] == 0 and session["source_stats"]["frames"] == 500
    assert not list(res.out_dir.glob("*.partial"))
    # every kept file, read with the plain mcap reader, shows the goal held > 5 consecutive steps
    for path, want in zip(res.paths, [8, 6, 30], strict=True):
        with open(path, "rb") as f:
            reader = make_reader(f)
            md = {m.name: m.metadata for m in reader.iter_metadata()}["episode"]
            steps = []
            for schema, _, msg in reader.iter_messages(topics=["/step"]):
                steps.append(json.loads(msg.data))
                validate(steps[-1], json.loads(schema.data))
        assert hold_stats([s["is_success"] for s in steps]).max_hold_steps == want > 5
        assert md["max_hold_steps"] == str(want) and md["length"] == "100" and md["source"] == "test-holds"
        assert json.loads(md["goal_quat"]) == steps[0]["desired_goal"][3:]
    eps = load_episodes(res.out_dir)
    assert len(eps) == 3 and not eps.errors
    ep = eps[0]
    assert ep.metadata["seed"] == episode_seed(0, 0) and ep.metadata["attempt"] == 0
    assert ep.observations.shape == (101, 61) and ep.joint_targets.shape == (100, 24)
    # the action is the commanded joint targets through joints_to_action
    from shadowhand_env.joints import joints_to_action

    assert np.array_equal(ep.actions, joints_to_action(ep.joint_targets))


def test_hold_steps_setting(tmp_path):
    res = record(cfg(tmp_path, [3, 4], hold_steps=3))
    assert res.kept == 1
    assert load_episodes(res.out_dir)[0].metadata["hold_steps"] == 3


def test_same_seed_same_bytes_other_seed_other_goals(tmp_path):
    a = record(cfg(tmp_path, [8, 9], name="a"))
    b = record(cfg(tmp_path, [8, 9], name="b"))
    c = record(cfg(tmp_path, [8, 9], name="c", seed=1))
    for pa, pb in zip(a.paths, b.paths, strict=True):
        assert pa.read_bytes() == pb.read_bytes()  # `created` fixed: the whole file is equal
    assert step_bytes(a.paths[0]) != step_bytes(c.paths[0])
    assert episode_seed(0, 1) != episode_seed(1, 1) and episode_seed(0, 0) != episode_seed(0, 1)


def test_resampling_a_faster_stream(tmp_path):
    """100 Hz frames: one in four is in effect at a tick (the latest at or before it)."""
    res = record(cfg(tmp_path, [8], source_kwargs={"rate_hz": 100.0}))
    assert res.kept == 1
    session = res.session
    # ticks at 0..3960 ms use 397 of the 400 frames (the last three come after the last tick)
    assert session["feed_stats"]["ticks"] == 100 and session["feed_stats"]["frames_dropped"] == 297
    assert load_episodes(res.out_dir)[0].metadata["max_hold_steps"] == 8


def test_tick_feed_holds_a_slow_stream_and_stops_at_its_end():
    class Slow(Source):
        name = "slow-inline"
        produces = "joints"

        def __init__(self):
            super().__init__()
            self.ts = [0, 100_000, 200_000]  # 10 Hz

        def read(self, observation=None):
            if not self.ts:
                return None
            t = self.ts.pop(0)
            return JointFrame(t, np.full(24, t / 1e6))

    feed = TickFeed(Slow(), 40_000)
    assert feed.begin_episode(None)
    got = []
    while (due := feed.next(None)) is not None:
        got.append(due[1][0])
    # ticks at 0, 40, 80 ms -> frame 0; 120, 160 -> frame 100 ms; 200 -> frame 200 ms; then the end
    assert got == [0.0, 0.0, 0.0, 0.1, 0.1, 0.2]
    assert feed.stats["held_ticks"] == 3


def test_stream_end_drops_the_incomplete_episode(tmp_path):
    c = cfg(tmp_path, [8, 8], episodes=5)
    res = record(c)
    assert res.attempted == 2 and res.kept == 2 and res.stream_ended
    assert res.session["status"] == "stream ended"


def test_killed_recording_then_resume(tmp_path):
    """A run killed during episode 3 loses only that episode; --resume continues the numbering and the
    seeds, so the files equal those of an uninterrupted run."""
    holds = [8, 2, 9, 7, 10]
    full = record(cfg(tmp_path, holds, name="full"))
    out = tmp_path / "killed"
    script = f"""
import sys, os
sys.path.insert(0, {str(Path(__file__).parent)!r})
import test_record as T
from pathlib import Path
from teleop.sources.base import register
register(T.HoldPatternSource)
import teleop.record as R
orig = R._write
calls = []
def dying_write(path, *a, **k):
    calls.append(path)
    if len(calls) == 3:  # killed while the third kept episode is being written
        open(str(path) + ".partial", "wb").write(b"half")
        os._exit(9)
    return orig(path, *a, **k)
R._write = dying_write
c = T.cfg(Path({str(tmp_path)!r}), {holds!r}, name="killed")
R.record(c)
"""
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 9, proc.stderr
    # .lock: left by the killed writer, no longer held (the kernel released it)
    assert sorted(p.name for p in out.iterdir()) == [
        ".lock", "episode_000000.mcap", "episode_000001.mcap", "episode_000002.mcap.partial", "session.json"
    ]  # fmt: skip
    session = json.loads((out / "session.json").read_text())
    assert (session["attempted"], session["kept"], session["status"]) == (3, 2, "recording")
    with pytest.raises(RecordError, match="--resume"):
        record(cfg(tmp_path, holds, name="killed"))
    first = (out / "episode_000000.mcap").stat().st_mtime_ns
    res = record(cfg(tmp_path, holds, name="killed", resume=True))
    assert (res.attempted, res.kept, res.rejected) == (5, 4, 1)
    assert (out / "episode_000000.mcap").stat().st_mtime_ns == first  # existing files untouched
    assert not list(out.glob("*.partial"))
    names = sorted(p.name for p in out.glob("*.mcap"))
    assert names == [p.name for p in full.paths]
    for name in names:
        assert (out / name).read_bytes() == (full.out_dir / name).read_bytes()
    assert [r["resumed"] for r in res.session["runs"]] == [False, True]
    # resuming a finished session with a larger count extends it; different settings are refused
    with pytest.raises(RecordError, match="seed"):
        record(cfg(tmp_path, holds, name="killed", resume=True, seed=3))


def test_ctrl_c_keeps_what_was_done(tmp_path, monkeypatch):
    """KeyboardInterrupt in the middle of episode 2: episode 1's file and the session survive, the
    interrupted episode leaves nothing, and a resume finishes the session."""
    orig = HoldPatternSource.read

    def read(self, observation=None):
        if self.n == 150:
            raise KeyboardInterrupt
        return orig(self, observation)

    monkeypatch.setattr(HoldPatternSource, "read", read)
    with pytest.raises(KeyboardInterrupt):
        record(cfg(tmp_path, [8, 8, 8]))
    out = tmp_path / "rec"
    assert sorted(p.name for p in out.iterdir()) == ["episode_000000.mcap", "session.json"]
    session = json.loads((out / "session.json").read_text())
    assert (session["attempted"], session["kept"], session["status"]) == (1, 1, "interrupted")
    monkeypatch.setattr(HoldPatternSource, "read", orig)
    res = record(cfg(tmp_path, [8, 8, 8], resume=True))
    assert (res.attempted, res.kept) == (3, 3) and res.session["status"] == "complete"


def test_sigterm_stops_like_ctrl_c(tmp_path):
    """`kill` on a background `sagail record` (where SIGINT is ignored): exit 143 with one line, the session
    marked interrupted, no partial file, and --resume carries on."""
    out, root = tmp_path / "rec", Path(__file__).resolve().parents[1]
    argv = [sys.executable, "-m", "sagail.cli", "record", "--source", "synthetic", "--generator", "grasp",
            "--out", str(out), "--episode-length", "20"]  # fmt: skip
    proc = subprocess.Popen([*argv, "--episodes", "100000"], stderr=subprocess.PIPE, text=True, cwd=root)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if (out / "session.json").exists() and json.loads((out / "session.json").read_text())["attempted"]:
                break
            time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        err = proc.communicate(timeout=60)[1]
    finally:
        proc.kill()
    assert proc.returncode == 143, err
    assert err.strip().splitlines()[-1] == "sagail record: terminated (SIGTERM)"
    session = json.loads((out / "session.json").read_text())
    assert session["status"] == "interrupted" and 1 <= session["attempted"] < 100000
    assert not list(out.glob("*.partial"))
    done = session["attempted"]
    resumed = subprocess.run([*argv, "--episodes", str(done + 1), "--resume"], capture_output=True, text=True,
                             timeout=120, cwd=root)  # fmt: skip
    assert resumed.returncode == 0, resumed.stderr
    assert json.loads((out / "session.json").read_text())["attempted"] == done + 1


def test_resume_adopts_a_file_written_before_session_json(tmp_path):
    holds = [8, 9]
    c = cfg(tmp_path, holds, episodes=1)
    record(c)
    out = tmp_path / "rec"
    session = json.loads((out / "session.json").read_text())
    record(cfg(tmp_path, holds, name="other"))  # a full run, to take its second file
    (out / "episode_000001.mcap").write_bytes((tmp_path / "other" / "episode_000001.mcap").read_bytes())
    (out / "session.json").write_text(json.dumps(session))  # as if killed before session.json was updated
    res = record(cfg(tmp_path, holds, resume=True))
    assert (res.attempted, res.kept) == (2, 2) and res.paths == []  # adopted, not recorded twice
    assert sorted(p.name for p in out.glob("*.mcap")) == ["episode_000000.mcap", "episode_000001.mcap"]


def test_source_with_its_own_episodes(tmp_path):
    """A stream that carries seeds and goals: the seed alone when it reproduces them, else options."""
    env = FakeBlockEnv()
    env.reset(seed=123)
    seeded = {"seed": 123, "initial_quat": env.initial_quat.tolist(), "goal_quat": env.goal[3:].tolist()}
    z = np.array([0.0, 0.0, 1.0])
    given = {
        "seed": 5,
        "initial_quat": rotations.from_axis_angle(z, 0.3).tolist(),
        "goal_quat": rotations.from_axis_angle(z, 2.0).tolist(),
        "length": 40,
    }
    plan = [seeded, given]
    res = record(cfg(tmp_path, [8, 8], episodes=None, source_kwargs={"plan": plan}))
    assert res.kept == 2
    a, b = load_episodes(res.out_dir)
    assert a.metadata["seed"] == 123 and a.metadata["source_episode"] == 0
    assert a.metadata["initial_quat"] == seeded["initial_quat"] and a.metadata["goal_quat"] == seeded["goal_quat"]
    env.reset(seed=123)
    assert np.array_equal(a.observations[0], env._obs()["observation"])  # seed-only reset: same noise
    assert len(b) == 40 and b.metadata["seed"] == 5
    assert (b.metadata["initial_quat"], b.metadata["goal_quat"]) == (
        given["initial_quat"],
        given["goal_quat"],
    )


def test_nan_joints_fail_with_one_line(tmp_path):
    with pytest.raises(RecordError, match=r"frame 130 .*non-finite joint target FFJ2"):
        record(cfg(tmp_path, [8, 8], source_kwargs={"nan_at": 130}))
    session = json.loads((tmp_path / "rec" / "session.json").read_text())
    assert session["attempted"] == 1 and session["kept"] == 1 and session["status"] == "interrupted"


def test_bad_settings(tmp_path):
    with pytest.raises(SourceError, match="unknown source 'nope'; available: .*test-holds"):
        record(RecordConfig(source="nope", out_dir=tmp_path / "x", env_id=FAKE_ENV, progress=False))
    assert not (tmp_path / "x").exists()
    with pytest.raises(RecordError, match="unknown env 'Nope-v0'"):
        record(cfg(tmp_path, env_id="Nope-v0"))
    with pytest.raises(RecordError, match="input file not found"):
        record(cfg(tmp_path, source_kwargs={"path": tmp_path / "missing.csv"}))
    with pytest.raises(RecordError, match="hold-steps"):
        record(cfg(tmp_path, hold_steps=-1))


# ---------------------------------------------------------------------------------------------- CLI


def run_cli(*args) -> tuple[int, str]:
    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = cli_main(["record", *map(str, args)])
    return rc, err.getvalue()


def test_cli_unknown_source_one_line(tmp_path):
    rc, err = run_cli("--source", "nope", "--out", tmp_path / "o")
    assert rc == 2
    assert err.strip().count("\n") == 0
    assert "unknown source 'nope'; available: " in err and "test-holds" in err


def test_cli_input_errors_are_one_line(tmp_path):
    def one_line_error(*args) -> str:
        rc, err = run_cli(*args)
        assert rc == 2 and err.strip().count("\n") == 0 and err.startswith("sagail record: error: "), err
        return err

    out = ("--out", tmp_path / "o", "--env", FAKE_ENV)
    assert "input file not found" in one_line_error("--source", "joints", "--input", tmp_path / "no.csv", *out)
    assert "needs --input" in one_line_error("--source", "joints", *out)
    assert "takes no --input" in one_line_error("--source", "test-holds", "--input", tmp_path / "x", *out)
    bad = tmp_path / "nan.csv"
    header = "timestamp_us," + ",".join(JOINT_NAMES)
    bad.write_text(header + "\n0," + ",".join(["0.0"] * 23 + ["nan"]) + "\n")
    assert "non-finite" in one_line_error("--source", "joints", "--input", bad, *out)
    assert "unknown generator 'nope'" in one_line_error("--source", "synthetic", "--generator", "nope", *out)
    assert "unknown env" in one_line_error("--source", "test-holds", "--out", tmp_path / "o", "--env", "X-v0")
    assert not (tmp_path / "o").exists()  # nothing created on bad input


def test_cli_synthetic_runs_as_long_as_the_episodes_asked(tmp_path):
    args = ("--source", "synthetic", "--generator", "grasp", "--out", tmp_path / "o", "--env", FAKE_ENV)
    rc, err = run_cli(*args, "--episodes", 3, "--episode-length", 10)
    assert rc == 0, err
    assert "3 attempted, 3 kept" in err
    rc, err = run_cli(*args, "--episodes", 5, "--episode-length", 10, "--resume")  # extend the session
    assert rc == 0, err
    assert "5 attempted, 5 kept" in err and "episode 4/5" in err
    assert len(list((tmp_path / "o").glob("episode_*.mcap"))) == 5


def test_cli_records(tmp_path):
    rc, err = run_cli("--source", "test-holds", "--out", tmp_path / "o", "--env", FAKE_ENV, "--episodes", "1")
    assert rc == 0, err
    assert "1 attempted, 1 kept, 0 rejected" in err and "episode 1/1 kept" in err
    assert (tmp_path / "o" / "episode_000000.mcap").exists()
    rc, err = run_cli("--source", "test-holds", "--out", tmp_path / "o", "--env", FAKE_ENV)
    assert rc == 2 and "--resume" in err


# ------------------------------------------------------------------------------------------ round trip


@pytest.mark.parametrize("suffix", [".csv", ".jsonl"])
def test_export_then_rerecord_is_byte_exact(tmp_path, suffix):
    from teleop.record import export_joint_stream

    first = record(cfg(tmp_path, [8, 0, 7, 9], name="first", source_kwargs={"rate_hz": 60.0}))
    assert first.kept == 3
    summary = export_joint_stream(first.out_dir, tmp_path / f"demos{suffix}")
    assert (summary["episodes"], summary["frames"]) == (3, 300)
    again = record(
        RecordConfig(
            source="joints",
            out_dir=tmp_path / "again",
            source_kwargs={"path": tmp_path / f"demos{suffix}"},
            env_id=FAKE_ENV,
            episodes=None,
            progress=False,
        )
    )
    assert again.kept == 3 and again.attempted == 3
    for a, b in zip(first.paths, again.paths, strict=True):
        assert step_bytes(a) == step_bytes(b)
        ea, eb = load_episodes(a)[0], load_episodes(b)[0]
        assert np.array_equal(ea.joint_targets, eb.joint_targets)
        assert (eb.metadata["seed"], eb.metadata["goal_quat"]) == (
            ea.metadata["seed"],
            ea.metadata["goal_quat"],
        )


class RestPoseSource(Source):
    """The real hand's rest pose with a small wrist wiggle, in episodes of its own (seed and goals)."""

    name = "test-rest"
    produces = "joints"

    def __init__(self, plan, wiggle=0.05):
        super().__init__()
        from shadowhand_env.block_env import rest_joint_positions

        self.rest = rest_joint_positions()
        self.plan, self.wiggle, self.k, self.t = plan, wiggle, 0, 0

    def read(self, observation=None):
        if self.k >= len(self.plan):
            return None
        q = self.rest.copy()
        q[WRIST] += self.wiggle * np.sin(0.3 * self.t)
        frame = JointFrame((1000 * self.k + self.t) * 40_000, q, episode=self.k)
        self.t += 1
        if self.t >= self.plan[self.k]["length"]:
            self.k, self.t = self.k + 1, 0
        return frame

    def episodes(self):
        return self.plan


def test_real_env_round_trip(tmp_path):
    """On the PyBullet env: the block resting at its goal is held (kept); export and re-record give
    the same /step bytes (goals passed as options both times)."""
    pytest.importorskip("pybullet")
    from teleop.record import export_joint_stream

    ident = [1.0, 0.0, 0.0, 0.0]
    plan = [{"episode": i, "seed": i, "initial_quat": ident, "goal_quat": ident, "length": 25} for i in range(2)]
    env_id = "ShadowHandBlockRotateZ-v0"
    common = {"env_id": env_id, "episodes": None, "progress": False}
    first = record(RecordConfig("test-rest", tmp_path / "a", source_kwargs={"plan": plan}, **common))
    assert first.kept == 2, first.rejection_reasons
    export_joint_stream(first.out_dir, tmp_path / "j.csv")
    again = record(RecordConfig("joints", tmp_path / "b", source_kwargs={"path": tmp_path / "j.csv"}, **common))
    assert again.kept == 2
    for a, b in zip(first.paths, again.paths, strict=True):
        assert step_bytes(a) == step_bytes(b)


def test_leap_replay_through_the_retargeter(tmp_path, shared_dir):
    """A Leap recording: every frame is retargeted (the filter at the device rate, as `retarget_batch`
    on the whole file), the targets in effect at each tick are commanded, the raw frames are stored."""
    from teleop.leap import load_recording, pack_hands
    from teleop.retarget import Retargeter, retarget_batch
    from teleop.timing import tick_indices

    path = shared_dir / "data" / "leap" / "pinch.json.lz"
    res = record(
        RecordConfig("leap-replay", tmp_path / "o", source_kwargs={"path": path}, env_id=FAKE_ENV,
                     episodes=2, episode_length=20, progress=False)
    )  # fmt: skip
    assert res.kept == 2, res.rejection_reasons  # the fake env: wrist at 0 (no arm data) holds the goal
    rec = load_recording(path)
    arrays = pack_hands(rec.frames, "right")
    live = Retargeter("right")
    q = np.array([live(f) for f in rec.frames])
    _, idx = tick_indices(arrays.timestamp_us)
    eps = load_episodes(res.out_dir)
    got = np.concatenate([e.joint_targets for e in eps])
    assert np.array_equal(got, q[idx[:40]])  # the per-frame path, bit for bit
    assert np.allclose(got, retarget_batch(arrays, "right")[idx[:40]], rtol=0, atol=1e-12)
    with open(res.paths[1], "rb") as f:
        frames = [json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=["/source_frame"])]
    assert [fr["t"] for fr in frames] == list(range(20))
    assert frames[0]["frame"] == rec.frames[idx[20]].raw
    assert frames[0]["timestamp_us"] == rec.frames[idx[20]].timestamp_us
    assert res.session["source_stats"]["frames"] > 0 and res.session["feed_stats"]["ticks"] == 40


@pytest.mark.parametrize(("generator", "hold"), [("grasp", 5), ("servo", 0)])
def test_synthetic_record_export_rerecord_round_trip(tmp_path, generator, hold):
    """synthetic -> record -> export_joint_stream -> record from the joints file: the same /step bytes.
    grasp: Leap-style hand frames at 100 Hz through the retargeter; servo: closed loop at 25 Hz (its
    random wrist only brushes the fake env's goal, so any success keeps an episode there)."""
    from teleop.record import export_joint_stream

    n = 6
    common = {"env_id": FAKE_ENV, "hold_steps": hold, "progress": False}
    synthetic = {"generator": generator, "seed": 3, "duration_s": 4.0 * n}
    first = record(RecordConfig("synthetic", tmp_path / "first", synthetic, episodes=n, seed=11, **common))
    assert first.attempted == n and first.kept >= 2, first.rejection_reasons
    joints = tmp_path / "demos.csv"
    export_joint_stream(first.out_dir, joints)
    again = record(RecordConfig("joints", tmp_path / "again", {"path": joints}, episodes=None, **common))
    assert again.kept == first.kept and again.rejected == 0
    for a, b in zip(first.paths, again.paths, strict=True):
        assert step_bytes(a) == step_bytes(b)
    md = load_episodes(again.out_dir)[0].metadata
    assert md["source"] == "joints" and md["source_file"] == "../demos.csv"  # relative to the session
