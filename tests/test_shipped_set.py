"""The shipped demo set stays reproducible: its command gives its first episode back, byte for byte, and
its files re-simulate exactly with this version of the env."""

from pathlib import Path

import pytest

from teleop.mcap_io import load_episodes, read_messages
from teleop.record import RecordConfig, record
from teleop.replay import resimulate

SET = Path(__file__).resolve().parents[1] / "recordings" / "teleop-z-200"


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
        assert read_messages(res.paths[0], topic) == read_messages(SET / "episode_000000.mcap", topic), topic
