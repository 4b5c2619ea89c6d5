"""`sagail record --source leap-live` against a loopback Leap service, and recording that session again."""

import json

from test_sources import FIXTURES, fixture_lines, leap_server

from sagail.cli import main


def _attempts(folder):
    session = json.loads((folder / "session.json").read_text())
    keys = ("length", "success_steps", "max_hold_steps", "episode_return", "goal_distance")
    return [{k: a[k] for k in keys} for a in session["episodes"]]


def test_live_session_is_saved_and_records_again_identically(tmp_path):
    lines = fixture_lines(FIXTURES / "claps-stream.jsonl")
    live, again = tmp_path / "live", tmp_path / "again"
    common = ["--episodes", "1", "--episode-length", "5", "--seed", "3", "--hand", "right"]
    with leap_server(lines, speed=10.0) as url:
        steer = ["--display", "none", "--reset-s", "0"]  # no view, no countdown: the stream from its first frame
        assert main(["record", "--source", "leap-live", "--url", url, "--out", str(live), *common, *steer]) == 0
    saved = live / "leap-stream.jsonl"
    assert saved.exists()
    assert main(["record", "--source", "leap-replay", "--input", str(saved), "--out", str(again), *common]) == 0
    first, second = _attempts(live), _attempts(again)
    assert len(first) == 1 and first == second
