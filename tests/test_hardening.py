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
    line = one_line(err)  # the first write: config.json's checksum (checksums.json), then config.json
    assert rc == 2 and "Read-only file system" in line and ("config.json" in line or "checksums.json" in line)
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


# ------------------------------------------------------------------------------------- misleading results


def _foreign(path, edit):
    """A demo file whose /step messages pass through `edit(t, message) -> message` (any JSON value; the
    string "INF" becomes the literal 1e400, which a JSON reader turns into infinity)."""
    from test_mcap_io import META, make_episode

    from teleop.mcap_io import STEP_TOPIC, DemoWriter

    ep = make_episode(T=5, joints=False)
    w = DemoWriter(path, {**META, "length": 5}, obs_dim=61)
    for t in range(5):
        msg = {"t": t, "observation": ep.observations[t].tolist(), "achieved_goal": ep.achieved_goals[t].tolist(),
               "desired_goal": ep.desired_goals[t].tolist(), "action": ep.actions[t].tolist(),
               "reward": float(ep.rewards[t]), "is_success": bool(ep.successes[t])}  # fmt: skip
        w._add(STEP_TOPIC, t, json.dumps(edit(t, msg)).replace('"INF"', "1e400"))  # 1e400: inf once read
        w._steps += 1
    w.add_final(ep.observations[5], ep.achieved_goals[5], ep.desired_goals[4])
    w.finish()


def _set(msg, **kv):
    return {**msg, **kv}


@pytest.mark.parametrize(
    ("edit", "why"),
    [
        (lambda t, m: _set(m, is_success="false") if t == 2 else m, "step 2: is_success is 'false'"),
        (lambda t, m: _set(m, is_success=1) if t == 1 else m, "step 1: is_success is 1"),
        (lambda t, m: _set(m, reward=True) if t == 3 else m, "step 3: reward is True"),
        (lambda t, m: _set(m, reward="INF") if t == 0 else m, "message is not JSON (number is infinity"),
        (lambda t, m: _set(m, action=["INF"] * 20) if t == 4 else m, "message is not JSON (number is infinity"),
        (lambda t, m: _set(m, desired_goal=[0, 0, 0, 2, 0, 0, 0]) if t == 1 else m, "step 1: desired_goal quat"),
        (lambda t, m: [m] if t == 0 else m, "message 0 is a JSON list"),
        (lambda t, m: 3 if t == 2 else m, "message 2 is a JSON int"),
    ],
)
def test_a_damaged_step_field_is_named_and_the_folder_still_loads(tmp_path, edit, why):
    from test_mcap_io import META, make_episode

    from teleop.mcap_io import load_episodes, write_episode

    write_episode(tmp_path / "good.mcap", make_episode(), META)
    _foreign(tmp_path / "bad.mcap", edit)
    result = load_episodes(tmp_path)
    assert [os.path.basename(e.path) for e in result] == ["good.mcap"]
    (path, reason), *_ = result.errors
    assert path.endswith("bad.mcap") and why in reason and "\n" not in reason
    _foreign(tmp_path / "fine.mcap", lambda t, m: m)
    assert len(load_episodes(tmp_path / "fine.mcap")) == 1  # the crafting itself is sound


def test_compare_refuses_one_run_named_twice(run_dir, tmp_path):
    rc, err = run_cli("compare", run_dir, run_dir, f"{run_dir}/../{run_dir.name}", "--out", tmp_path / "c")
    assert rc == 2 and "named twice" in one_line(err) and not (tmp_path / "c").exists()


@pytest.mark.parametrize(
    ("flags", "why"),
    [(("--keep", 0), "--keep must be >= 1"), (("--hold-steps", 11), "--hold-steps 11 is longer than the episodes")],
)
def test_record_flags_that_could_keep_nothing_are_refused(tmp_path, flags, why):
    out = tmp_path / "o"
    rc, err = run_cli("record", "--source", "synthetic", "--generator", "grasp", "--env", FAKE_ENV, "--out", out,
                      "--episodes", 1, "--episode-length", 10, *flags)  # fmt: skip
    assert rc == 2 and why in one_line(err) and not out.exists()


# TrainConfig.validate's table, field by field: (field, a value outside its range, one inside it)
BAD_SETTINGS = [
    ("seed", -1, 3), ("epochs", 0, 1), ("n_cycles", 0, 1), ("episodes_per_cycle", 0, 1), ("num_envs", 0, 1),
    ("n_batches", 0, 1), ("batch_size", 0, 1), ("disc_batches", 0, 1), ("disc_batch_size", 1, 2),
    ("n_test_episodes", 0, 1), ("buffer_size", 0, 1), ("hidden", 0, 1), ("layers", -1, 1), ("gamma", 1.0, 0.0),
    ("polyak", 1.5, 1.0), ("lr_actor", 0.0, 1e-4), ("lr_critic", -1.0, 1e-4), ("lr_disc", 0.0, 1e-4),
    ("action_l2", -0.1, 0.0), ("noise_eps", -0.1, 0.0), ("random_eps", 1.1, 1.0), ("replay_k", -1, 0),
    ("clip_obs", 0.0, 1.0), ("norm_clip", 0.0, 1.0), ("prm_loss_weight", -1.0, 0.0), ("aux_loss_weight", -1.0, 0.0),
    ("delta_start", 1.5, 1.0), ("delta_end", -0.5, 0.0), ("expert_fraction_start", 2.0, 0.0),
    ("expert_fraction_end", -1.0, 1.0), ("anneal_epochs", 0, None), ("c_comb", 0.0, None),
    ("expert_cap_factor", 0, 1), ("expert_cap", 0, None), ("trivial_return", float("nan"), None),
    ("torch_threads", -1, None), ("hidden", True, 2), ("gamma", "0.9", 0.5), ("layers", 2.5, 2),
]  # fmt: skip


@pytest.mark.parametrize(("name", "bad", "good"), BAD_SETTINGS)
def test_train_config_ranges(name, bad, good):
    from learner.config import RANGES, TrainConfig

    assert name in RANGES
    with pytest.raises(ValueError, match=rf"^{name}=.*(outside|must be)"):
        TrainConfig(**{name: bad}).validate()
    TrainConfig(**{name: good}).validate()


def test_every_numeric_setting_has_a_range():
    import dataclasses

    from learner.config import RANGES, TrainConfig

    defaults = {f.name: getattr(TrainConfig(), f.name) for f in dataclasses.fields(TrainConfig)}
    numeric = {n for n, v in defaults.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}
    numeric |= {"anneal_epochs", "c_comb", "expert_cap", "trivial_return", "torch_threads"}  # None by default
    assert numeric - {"env_workers"} == set(RANGES)  # env_workers: 0 to num_envs, checked beside the table
    assert {n for n, *_ in BAD_SETTINGS} == set(RANGES)


def test_train_cli_bad_settings_are_one_line(tmp_path):
    for setting in ("gamma=1", "replay_k=-1", "hidden=0", "n_batches=0"):
        rc, err = run_cli("train", "--algo", "ddpg-her", "--env", ENV, "--preset", "smoke", "--out", tmp_path / "r",
                          "--set", setting)  # fmt: skip
        assert rc == 2 and setting.split("=")[0] in one_line(err)
    rc, err = run_cli("train", "--algo", "ddpg-her", "--env", ENV, "--preset", "smoke", "--out", tmp_path / "r",
                      "--threads", -1)  # fmt: skip
    assert rc == 2 and "torch_threads" in one_line(err)
    assert not (tmp_path / "r").exists()


# -------------------------------------------------------------------------------------------- integrity


def _zero_tensor_bytes(path, n: int = 8) -> None:
    """Zero `n` bytes in the middle of the checkpoint's largest tensor (torch stores them uncompressed and
    does not check them, so the file still loads)."""
    import struct
    import zipfile

    with zipfile.ZipFile(path) as z:
        info = max((i for i in z.infolist() if "/data/" in i.filename), key=lambda i: i.file_size)
    data = bytearray(path.read_bytes())
    name_len, extra_len = struct.unpack("<HH", data[info.header_offset + 26 : info.header_offset + 30])
    start = info.header_offset + 30 + name_len + extra_len + info.file_size // 2
    data[start : start + n] = bytes(n)
    path.write_bytes(bytes(data))


def test_a_checkpoint_with_zeroed_bytes_does_not_load(run_dir, tmp_path):
    import shutil

    import torch

    from learner.runs import CheckpointError, build_policy, read_checkpoint

    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    read_checkpoint(run)  # intact: verified and loaded
    _zero_tensor_bytes(run / "checkpoint.pt")
    torch.load(run / "checkpoint.pt", weights_only=True)  # torch alone takes it
    with pytest.raises(CheckpointError, match=r"checkpoint.pt is damaged .*sha256"):
        read_checkpoint(run)
    snap = next((run / "policies").glob("epoch-*.pt"))
    _zero_tensor_bytes(snap)
    with pytest.raises(CheckpointError, match=rf"{snap.name} is damaged"):
        build_policy(run, epoch=int(snap.stem.split("-")[1]))
    rc, err = run_cli("evaluate", run, "--episodes", 1, "--epoch", int(snap.stem.split("-")[1]))
    assert rc == 2 and "is damaged" in one_line(err)


def test_a_checkpoint_from_before_checksums_still_loads(run_dir, tmp_path):
    import shutil

    import torch

    from learner.runs import CHECKSUM_KEY, build_policy

    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    state = torch.load(run / "checkpoint.pt", weights_only=True)
    assert CHECKSUM_KEY in state
    del state[CHECKSUM_KEY]
    torch.save(state, run / "checkpoint.pt")
    build_policy(run)
