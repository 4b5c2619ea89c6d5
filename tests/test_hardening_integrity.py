"""Integrity of what is stored: one writer per folder (DIR/.lock), the input file a session was recorded from
(its sha256), session.json rebuilt from the kept files (`record --repair`), run records checked on reading."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from test_hardening import ENV, one_line, run_cli
from test_record import FAKE_ENV

from learner.config import make_config
from learner.trainer import train
from shadowhand_env.files import FolderInUse, FolderLock
from teleop.frames import JointFrame
from teleop.joint_stream import write_joint_stream

SYNTH = ("record", "--source", "synthetic", "--generator", "grasp", "--env", FAKE_ENV, "--episode-length", 10)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("integrity") / "run"
    train(make_config("smoke", env_id=ENV, out=str(out), epochs=1))
    return out


# ------------------------------------------------------------------------------------------- concurrency


def test_a_second_writer_is_refused_and_a_live_partial_survives(tmp_path, run_dir, lock_holder):
    out = tmp_path / "o"
    out.mkdir()
    live = out / "episode_000000.mcap.partial"  # the running writer's episode in progress
    live.write_bytes(b"being written")
    with lock_holder(out) as pid:
        rc, err = run_cli(*SYNTH, "--out", out, "--episodes", 1)
        assert rc == 2 and f"{out} is in use by pid {pid}" in one_line(err)
        rc, err = run_cli(*SYNTH, "--out", out, "--episodes", 1, "--resume")
        assert rc == 2 and "in use" in one_line(err)
        assert live.read_bytes() == b"being written"  # the clean-up waits for the lock
    assert run_cli(*SYNTH, "--out", out, "--episodes", 1, "--resume")[0] == 0  # the kernel freed the lock
    assert not live.exists() and not (out / ".lock").exists()


def test_train_and_evaluate_record_take_the_lock(tmp_path, run_dir):
    with FolderLock(run_dir):
        rc, err = run_cli("train", "--algo", "ddpg-her", "--env", ENV, "--preset", "smoke", "--epochs", 2, "--out",
                          run_dir, "--resume", "--quiet")  # fmt: skip
        assert rc == 2 and f"{run_dir} is in use by pid {os.getpid()}" in one_line(err)
    rollouts = tmp_path / "rollouts"
    with FolderLock(rollouts):
        rc, err = run_cli("evaluate", run_dir, "--episodes", 1, "--record", rollouts)
        assert rc == 2 and "is in use by pid" in one_line(err)
        with pytest.raises(FolderInUse):
            FolderLock(rollouts).acquire()
    assert run_cli("evaluate", run_dir, "--episodes", 1, "--record", rollouts)[0] == 0
    assert not (rollouts / ".lock").exists()


# -------------------------------------------------------------------------------------------- integrity


def _joints_file(path: Path, n: int = 30) -> Path:
    rng = np.random.default_rng(0)
    return write_joint_stream(path, [JointFrame(40_000 * i, rng.uniform(-0.1, 0.1, 24)) for i in range(n)])


def test_resume_refuses_a_changed_input_file(tmp_path):
    src = _joints_file(tmp_path / "in.csv")
    out = tmp_path / "o"
    args = ("record", "--source", "joints", "--input", src, "--env", FAKE_ENV, "--episode-length", 10, "--out", out)
    assert run_cli(*args, "--episodes", 1)[0] == 0
    session = json.loads((out / "session.json").read_text())
    assert session["input"]["sha256"] == __import__("hashlib").sha256(src.read_bytes()).hexdigest()
    assert run_cli(*args, "--episodes", 2, "--resume")[0] == 0  # the same file: goes on
    _joints_file(src, n=40)  # re-exported, longer
    rc, err = run_cli(*args, "--episodes", 3, "--resume")
    assert rc == 2 and f"{src} has changed since the session was recorded" in one_line(err)


def _recorded(tmp_path, episodes=4) -> Path:
    out = tmp_path / "o"
    assert run_cli(*SYNTH, "--out", out, "--episodes", episodes, "--hold-steps", 0)[0] == 0
    return out


@pytest.mark.parametrize("damage", ["missing", "truncated", "wrong type"])
def test_repair_rebuilds_session_json_and_resume_continues(tmp_path, damage):
    out = _recorded(tmp_path)
    good = json.loads((out / "session.json").read_text())
    assert good["kept"] >= 1
    if damage == "missing":
        (out / "session.json").unlink()
    elif damage == "truncated":
        (out / "session.json").write_text((out / "session.json").read_text()[:100])
    else:
        (out / "session.json").write_text(json.dumps({**good, "episodes": {"0": 1}}))
    rc, err = run_cli(*SYNTH, "--out", out, "--episodes", 5, "--hold-steps", 0, "--resume")
    assert rc == 2 and ("--repair" in one_line(err) or "no session.json" in err)
    rc, err = run_cli("record", "--repair", out)
    assert rc == 0, err
    fixed = json.loads((out / "session.json").read_text())
    assert fixed["status"] == "repaired" and fixed["settings"] == good["settings"]
    kept = [(e["attempt"], e["file"], e["seed"]) for e in good["episodes"] if e["kept"]]
    assert [(e["attempt"], e["file"], e["seed"]) for e in fixed["episodes"] if e["kept"]] == kept
    last_kept = max(a for a, _, _ in kept)
    assert fixed["attempted"] == last_kept + 1 and fixed["kept"] == len(kept)
    assert (out / "session.json.damaged").exists() == (damage != "missing")
    rc, err = run_cli("record", "--repair", out)
    assert rc == 2 and "intact" in one_line(err)
    assert run_cli(*SYNTH, "--out", out, "--episodes", 6, "--hold-steps", 0, "--resume")[0] == 0
    assert json.loads((out / "session.json").read_text())["attempted"] == 6


def test_repair_refuses_what_it_cannot_rebuild(tmp_path):
    rc, err = run_cli("record", "--repair", tmp_path / "nothing")
    assert rc == 2 and "not a directory" in one_line(err)
    (tmp_path / "empty").mkdir()
    rc, err = run_cli("record", "--repair", tmp_path / "empty")
    assert rc == 2 and "no episode files" in one_line(err)
    rc, err = run_cli("record", "--out", tmp_path / "x")
    assert rc == 2 and "--source" in one_line(err)


@pytest.mark.parametrize(
    ("edit", "why"),
    [
        (lambda s: [s], "not a recording session file"),
        (lambda s: {**s, "settings": "x"}, "settings is a str, not a dict"),
        (lambda s: {**s, "attempted": "3"}, "attempted is a str"),
        (lambda s: {**s, "episodes": [5]}, "episodes[0] is a int"),
        (lambda s: {**s, "episodes": [{**s["episodes"][0], "attempt": "0"}]}, "episodes[0].attempt is '0'"),
        (lambda s: {**s, "runs": {}}, "runs is a dict, not a list"),
    ],
)
def test_a_structurally_wrong_session_json_is_one_line(tmp_path, edit, why):
    out = _recorded(tmp_path, episodes=1)
    session = json.loads((out / "session.json").read_text())
    (out / "session.json").write_text(json.dumps(edit(session)))
    rc, err = run_cli(*SYNTH, "--out", out, "--episodes", 2, "--hold-steps", 0, "--resume")
    assert rc == 2 and why in one_line(err)


@pytest.mark.parametrize("name", ["metrics.csv", "config.json"])
def test_compare_refuses_an_edited_run_record(tmp_path, run_dir, name):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    assert run_cli("compare", run, "--out", tmp_path / "c0")[0] == 0
    text = (run / name).read_text()
    (run / name).write_text(text.replace("0", "1", 1) if name == "metrics.csv" else text.replace("ddpg", "DDPG"))
    rc, err = run_cli("compare", run, "--out", tmp_path / "c")
    assert rc == 2 and f"{run / name} does not match its sha256" in one_line(err)


def test_a_run_killed_between_checksum_and_record_still_reads(tmp_path, run_dir, monkeypatch):
    """checksums.json is written first and accepts the previous content: a kill between the writes is fine."""
    import shutil

    from learner import runs

    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    real = runs.atomic_write

    def killed(path, data):
        if Path(path).name == runs.METRICS:
            raise KeyboardInterrupt  # the process dies before metrics.csv is replaced
        return real(path, data)

    monkeypatch.setattr(runs, "atomic_write", killed)
    with pytest.raises(KeyboardInterrupt):
        runs.write_record(run, runs.METRICS, (run / runs.METRICS).read_text() + "2,0,0\n")
    monkeypatch.undo()
    assert runs.read_metrics(run) and runs.read_config(run)


def test_malformed_run_records_are_one_line(tmp_path, run_dir):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    (run / "checksums.json").unlink()  # a run from before checksums: read unchecked, but still checked in form
    (run / "config.json").write_text('{"gamma": 1}')
    rc, err = run_cli("compare", run, "--out", tmp_path / "c")
    assert rc == 2 and "gamma=1" in one_line(err)
    (run / "config.json").write_text("[1, 2]")
    rc, err = run_cli("compare", run, "--out", tmp_path / "c")
    assert rc == 2 and "not a run configuration" in one_line(err)
    shutil.copy(run_dir / "config.json", run / "config.json")
    (run / "metrics.csv").write_text("a,b\n1,2,3\n")
    rc, err = run_cli("compare", run, "--out", tmp_path / "c")
    assert rc == 2 and "not a metrics table" in one_line(err)


@pytest.mark.parametrize(
    "bad", ["[1]", '{"episodes": 5}', '{"episodes": [{"goal_distance": "x", "kept": true}]}', '{"attempted": []}']
)
def test_analyze_ignores_a_structurally_wrong_session_json_with_a_warning(tmp_path, bad):
    import contextlib
    import io

    from sagail.cli import main

    out = _recorded(tmp_path, episodes=2)
    (out / "session.json").write_text(bad)
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(["analyze", str(out), "--out", str(tmp_path / "a"), "--no-plot"])
    assert rc == 0 and "unreadable session file" in err.getvalue() and "Traceback" not in err.getvalue()
    assert "session" not in json.loads((tmp_path / "a" / "summary.json").read_text())
