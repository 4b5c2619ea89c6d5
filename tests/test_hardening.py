"""Bad input and faults end in one clear line, and nothing stored is lost: the CLI's error boundary, writers
that refuse to replace stored demos, failed writes (disk full, read-only) leaving no debris."""

from __future__ import annotations

import contextlib
import errno
import io
import json
import os

import pytest
from test_record import FAKE_ENV

from learner.config import make_config
from learner.trainer import train
from sagail.cli import main

ENV = "PointReach-v0"


def run_cli(*args) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main([*map(str, args)])
    return rc, err.getvalue()


def one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("record: episode")]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("hardening") / "run"
    train(make_config("smoke", env_id=ENV, out=str(out), epochs=1))
    return out


def _files(folder) -> dict:
    return {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in sorted(folder.iterdir())}


# --------------------------------------------------------------------------------------------- data loss


def test_evaluate_record_refuses_a_folder_holding_other_demos(tmp_path, run_dir):
    """A recorder's set (or another evaluation's) is never replaced; the same evaluation rerun into its own
    output is a resume that leaves every file it wrote as it was."""
    synth = ("record", "--source", "synthetic", "--generator", "grasp", "--env", FAKE_ENV, "--episodes", 2,
             "--episode-length", 10)  # fmt: skip
    human = tmp_path / "human"
    assert run_cli(*synth, "--out", human)[0] == 0
    before = _files(human)
    rc, err = run_cli("evaluate", run_dir, "--episodes", 2, "--record", human)
    assert rc == 2 and "already holds demos" in one_line(err) and str(human) in err
    assert _files(human) == before

    own = tmp_path / "own"
    assert run_cli("evaluate", run_dir, "--episodes", 3, "--record", own)[0] == 0
    kept = _files(own)
    rc, err = run_cli("evaluate", run_dir, "--episodes", 3, "--record", own, "--seed", 7)  # another evaluation
    assert rc == 2 and "already holds demos" in one_line(err)
    assert _files(own) == kept
    (own / "session.json").unlink()  # killed before its session.json: the files say who wrote them
    assert run_cli("evaluate", run_dir, "--episodes", 3, "--record", own)[0] == 0
    again = _files(own)
    assert {k: v for k, v in again.items() if k != "session.json"} == {
        k: v for k, v in kept.items() if k != "session.json"
    }  # resumed: the episode files untouched (bytes and mtime)
    assert json.loads(again["session.json"][0]) == json.loads(kept["session.json"][0])

    rc, err = run_cli("record", "--source", "synthetic", "--generator", "grasp", "--env", FAKE_ENV, "--out", own)
    assert rc == 2 and "--resume" in one_line(err)  # the recorder refuses an evaluation's set too
    afile = tmp_path / "a.mcap"
    afile.write_bytes(b"x")
    rc, err = run_cli("evaluate", run_dir, "--episodes", 1, "--record", afile)
    assert rc == 2 and "not a directory" in one_line(err) and afile.read_bytes() == b"x"


def test_retarget_refuses_an_existing_out_file(tmp_path):
    from pathlib import Path

    target = tmp_path / "joints.csv"
    target.write_text("stored\n")
    fixture = Path(__file__).parent / "fixtures" / "grasp-0.1.json.lz"
    rc, err = run_cli("retarget", fixture, "--out", target)
    assert rc == 2 and "already exists" in one_line(err) and target.read_text() == "stored\n"


# ----------------------------------------------------------------------------------------- error boundary


def _fail_open(monkeypatch, module: str, code: int, suffix: str):
    """Make `open(..., "wb")` of files ending in `suffix` fail in `module` as a full or read-only disk does."""
    import builtins

    real = builtins.open

    def fake(file, mode="r", *args, **kwargs):
        if "w" in mode and str(file).endswith(suffix):
            raise OSError(code, os.strerror(code), str(file))
        return real(file, mode, *args, **kwargs)

    monkeypatch.setattr(f"{module}.open", fake, raising=False)


def _fail_replace(monkeypatch, code: int, suffix: str):
    """`os.replace` onto a name ending in `suffix` fails (the data written, the rename refused)."""
    real = os.replace

    def fake(src, dst, *args, **kwargs):
        if str(dst).endswith(suffix):
            raise OSError(code, os.strerror(code), str(dst))
        return real(src, dst, *args, **kwargs)

    monkeypatch.setattr(os, "replace", fake)


def _no_partials(folder):
    return not [p for p in folder.rglob("*") if p.name.endswith(".partial")]


@pytest.mark.parametrize("how", ["open", "replace"])
def test_record_disk_full_is_one_line_no_debris_and_the_session_says_failed(tmp_path, monkeypatch, how):
    if how == "open":
        _fail_open(monkeypatch, "teleop.mcap_io", errno.ENOSPC, ".mcap.partial")
    else:
        _fail_replace(monkeypatch, errno.ENOSPC, ".mcap")
    out = tmp_path / "o"
    rc, err = run_cli("record", "--source", "synthetic", "--generator", "grasp", "--env", FAKE_ENV, "--out", out,
                      "--episodes", 2, "--episode-length", 10)  # fmt: skip
    line = one_line(err)
    assert rc == 2 and "No space left on device" in line and "episode_000000.mcap" in line
    assert _no_partials(out) and not list(out.glob("*.mcap"))
    session = json.loads((out / "session.json").read_text())
    assert session["status"] == "failed" and "No space left" in session["runs"][-1]["error"]


def test_record_read_only_folder_is_one_line(tmp_path, monkeypatch):
    _fail_open(monkeypatch, "shadowhand_env.files", errno.EROFS, "session.json.partial")
    out = tmp_path / "o"
    rc, err = run_cli("record", "--source", "synthetic", "--generator", "grasp", "--env", FAKE_ENV, "--out", out,
                      "--episodes", 1, "--episode-length", 10)  # fmt: skip
    assert rc == 2 and "Read-only file system" in one_line(err) and "session.json" in err
    assert _no_partials(out)


def test_train_read_only_is_one_line(tmp_path, monkeypatch):
    _fail_open(monkeypatch, "shadowhand_env.files", errno.EROFS, ".partial")
    out = tmp_path / "run"
    rc, err = run_cli("train", "--algo", "ddpg-her", "--env", ENV, "--preset", "smoke", "--epochs", 1, "--out", out,
                      "--quiet")  # fmt: skip
    assert rc == 2 and "Read-only file system" in one_line(err) and "config.json" in err
    assert _no_partials(tmp_path)


def test_train_disk_full_on_the_checkpoint_is_one_line(tmp_path, monkeypatch):
    _fail_replace(monkeypatch, errno.ENOSPC, "checkpoint.pt")
    out = tmp_path / "run"
    rc, err = run_cli("train", "--algo", "ddpg-her", "--env", ENV, "--preset", "smoke", "--epochs", 1, "--out", out,
                      "--quiet")  # fmt: skip
    assert rc == 2 and "No space left on device" in one_line(err) and "checkpoint.pt" in err
    assert _no_partials(tmp_path)


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    out = tmp_path_factory.mktemp("hardening") / "demos"
    assert run_cli("record", "--source", "synthetic", "--generator", "grasp", "--env", FAKE_ENV, "--out", out,
                   "--episodes", 1, "--episode-length", 10)[0] == 0  # fmt: skip
    return out


def test_analyze_read_only_is_one_line(tmp_path, monkeypatch, demos):
    _fail_open(monkeypatch, "shadowhand_env.files", errno.EROFS, ".partial")
    rc, err = run_cli("analyze", demos, "--out", tmp_path / "a", "--no-plot")
    assert rc == 2 and "Read-only file system" in one_line(err) and "summary.json" in err
    assert _no_partials(tmp_path)


def test_out_naming_a_file_is_one_line(tmp_path, demos):
    f = tmp_path / "f"
    f.write_text("keep")
    rc, err = run_cli("analyze", demos, "--out", f, "--no-plot")
    assert rc == 2 and str(f) in one_line(err) and f.read_text() == "keep"


def test_internal_error_is_one_line_with_how_to_get_the_traceback(monkeypatch):
    import sagail.compare

    def boom(args):
        raise RuntimeError("a bug\nsecond line")

    monkeypatch.setattr(sagail.compare, "run", boom)
    rc, err = run_cli("compare", "x")
    line = one_line(err)
    assert rc == 1 and "internal error" in line and "RuntimeError: a bug" in line
    assert "--debug" in line and "SAGAIL_DEBUG=1" in line
    with pytest.raises(RuntimeError):
        main(["--debug", "compare", "x"])
    with pytest.raises(RuntimeError):
        main(["compare", "x", "--debug"])
    monkeypatch.setenv("SAGAIL_DEBUG", "1")
    with pytest.raises(RuntimeError):
        main(["compare", "x"])
