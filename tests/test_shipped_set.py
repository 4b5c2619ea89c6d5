"""The shipped demo sets stay reproducible: the teleoperation set's command gives its first episode back
(every integer, flag and string exactly, floats to FLOAT_TOL: on another CPU numpy's SIMD math rounds the last
bits differently, and the contacts amplify that over an episode), and its files
re-simulate exactly with this version of the env; the Fetch expert sets load, analyse as shipped, and re-run
in MuJoCo (when the gymrobotics extra is there); the EggRotate expert's snapshot records the first attempts of
its two sessions (EggRotate, and BlockRotateXYZ with `--env`) again."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from teleop.mcap_io import load_episodes, read_messages
from teleop.record import RecordConfig, record
from teleop.replay import resimulate

SET = Path(__file__).resolve().parents[1] / "recordings" / "teleop-z-200"
# Against the AVX-512 Xeon that recorded the set: 0 there, 5e-13 at most on an AVX2 EPYC, and on an AVX-512
# EPYC (Zen 5) 1e-16 from step 5 grown by the contacts to 4.6e-9 at step 36 of the first episode: 1e-6 leaves
# 200x room over that and still holds every value of the episode to its sixth decimal.
FLOAT_TOL = 1e-6


def test_the_set_is_complete_and_loads():
    loaded = load_episodes(SET)
    assert len(loaded.episodes) == 200 and not loaded.errors
    assert {ep.metadata["env_id"] for ep in loaded.episodes} == {"ShadowHandBlockRotateZ-v0"}


@pytest.mark.parametrize("name", ["episode_000000.mcap", "episode_000123.mcap"])
def test_shipped_files_resimulate_exactly(name):
    assert resimulate(load_episodes([SET / name]).episodes[0]).max_deviation == 0.0


def test_the_recording_command_reproduces_the_first_episode(tmp_path):
    # = sagail record --source synthetic --generator teleoperator --seed 2026 ..., stopped after one kept
    kwargs = {"generator": "teleoperator", "seed": 2026, "duration_s": 4.0,
              "options": {"env_id": "ShadowHandBlockRotateZ-v0"}}  # fmt: skip
    res = record(RecordConfig(source="synthetic", out_dir=tmp_path, source_kwargs=kwargs, episodes=1, seed=2026,
                              progress=False))  # fmt: skip
    assert res.kept == 1
    for topic in ("/step", "/joint_targets", "/final"):
        assert_same(read_messages(res.paths[0], topic), read_messages(SET / "episode_000000.mcap", topic), topic)


def assert_same(got, want, where: str) -> None:
    """Equal in structure and every non-float; floats within FLOAT_TOL (the last bits of SIMD math vary by CPU)."""
    if isinstance(want, dict):
        assert isinstance(got, dict) and got.keys() == want.keys(), where
        for k in want:
            assert_same(got[k], want[k], f"{where}.{k}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), where
        for i, (g, w) in enumerate(zip(got, want, strict=True)):
            assert_same(g, w, f"{where}[{i}]")
    elif isinstance(want, float):
        assert isinstance(got, float) and abs(got - want) <= FLOAT_TOL, f"{where}: {got} != {want}"
    else:
        assert type(got) is type(want) and got == want, f"{where}: {got!r} != {want!r}"


EXPERT_SETS = {"fetchpush-expert-10": "FetchPush-v4", "fetchpickandplace-expert-10": "FetchPickAndPlace-v4"}


@pytest.mark.parametrize("name", sorted(EXPERT_SETS))
def test_the_expert_sets_load_and_their_analysis_reproduces(tmp_path, name):
    from teleop.analyze import analyze

    loaded = load_episodes(SET.parent / name)
    assert len(loaded.episodes) == 10 and not loaded.errors
    assert {ep.metadata["env_id"] for ep in loaded.episodes} == {EXPERT_SETS[name]}
    assert all(ep.successes[-1] for ep in loaded.episodes)  # only successful rollouts were kept
    got = analyze([SET.parent / name], tmp_path, plot=False)
    shipped = json.loads((SET.parent / f"{name}-analysis" / "summary.json").read_text())
    for key in ("episodes", "goal_family", "goal_distance_counts", "mean_time_at_goal_fraction", "mean_longest_hold"):
        assert got[key] == shipped[key], key


@pytest.mark.skipif(importlib.util.find_spec("gymnasium_robotics") is None, reason="gymrobotics extra absent")
@pytest.mark.parametrize("name", sorted(EXPERT_SETS))
def test_the_expert_demos_are_real_rollouts_of_the_env(name):
    """Re-running a demo's actions from its seed gives its observations back: the files are what the env did."""
    from learner.envs import make_env

    ep = load_episodes([sorted((SET.parent / name).glob("*.mcap"))[0]]).episodes[0]
    env = make_env(EXPERT_SETS[name])
    try:
        obs, _ = env.reset(seed=int(ep.metadata["seed"]))
        observations = [obs["observation"]]
        for u in ep.actions:
            obs, *_ = env.step(u)
            observations.append(obs["observation"])
    finally:
        env.close()
    np.testing.assert_allclose(np.array(observations), ep.observations, atol=1e-6)


EGG_EXPERT = SET.parent / "eggrotate-expert"
# The two hand sets the egg expert's snapshot makes (recordings/README.md): its own task's and, with
# `--env`, BlockRotateXYZ's, whose observation, goal and action sizes are the same.
EXPERT_SESSIONS = {
    "HandManipulateEggRotate-v1": EGG_EXPERT / "session.json",
    "HandManipulateBlockRotateXYZ-v1": SET.parent / "blockrotatexyz-eggexpert" / "session.json",
}


@pytest.mark.parametrize("env_id", EXPERT_SESSIONS)
def test_an_egg_expert_session_accounts_for_its_400_demos(env_id):
    session = json.loads(EXPERT_SESSIONS[env_id].read_text())
    kept = [a for a in session["episodes"] if a["kept"]]
    assert session["settings"]["env_id"] == env_id
    assert session["settings"]["source"].startswith("policy:ddpg-her:")  # then the run folder's name
    assert session["settings"]["source"].split(":")[3] == "epoch-46"
    assert session["kept"] == len(kept) == 400 and session["attempted"] == len(session["episodes"])
    assert all(a["success_steps"] > 0 and a["file"] for a in kept)
    assert {a["reason"] for a in session["episodes"] if not a["kept"]} == {"not successful at the last step"}


@pytest.mark.skipif(importlib.util.find_spec("gymnasium_robotics") is None, reason="gymrobotics extra absent")
@pytest.mark.parametrize("env_id", EXPERT_SESSIONS)
def test_the_shipped_egg_expert_gives_its_sessions_back(tmp_path, env_id):
    """The 400-demo hand sets are not shipped (32 MB each); the expert's snapshot is, and each set's recording
    command replays the first attempts of its session: the same start states and goals exactly, the same
    returns (up to an episode or two, in case bf16 kernels round differently on another CPU), on the env the
    session names."""
    from learner.evaluate import evaluate_run

    evaluate_run(EGG_EXPERT, episodes=8, record=tmp_path, seed=2026, epoch=46, env_id=env_id)
    session = json.loads((tmp_path / "session.json").read_text())
    shipped = json.loads(EXPERT_SESSIONS[env_id].read_text())
    for key in ("env_id", "seed"):
        assert session["settings"][key] == shipped["settings"][key]
    # the source names the run folder (the egg set was recorded from the expert's run, not from recordings/)
    assert session["settings"]["source"].split(":")[3:] == shipped["settings"]["source"].split(":")[3:]
    got, want = session["episodes"], shipped["episodes"][:8]
    assert [a["seed"] for a in got] == [a["seed"] for a in want]
    np.testing.assert_allclose([a["goal_distance"] for a in got], [a["goal_distance"] for a in want], atol=1e-9)
    same = sum(g["episode_return"] == w["episode_return"] for g, w in zip(got, want, strict=True))
    # at most one of the attempts that reached the goal in the session may miss it here (egg 4, block 3 of 8)
    reached = sum(w["success_steps"] > 0 for w in want)
    assert same >= 6 and sum(g["success_steps"] > 0 for g in got) >= reached - 1


@pytest.mark.parametrize("path", [SET / "session.json", *EXPERT_SESSIONS.values()], ids=lambda p: p.parent.name)
def test_the_session_schema_writes_the_shipped_sessions_back_byte_for_byte(tmp_path, path):
    from teleop.session import Session

    indent = 2 if "version" in json.loads(path.read_text()) else 1  # the recorder's, else evaluate's
    Session.from_dict(json.loads(path.read_text())).write(tmp_path / "session.json", indent=indent)
    assert (tmp_path / "session.json").read_bytes() == path.read_bytes()
