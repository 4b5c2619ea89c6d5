"""The operator's side of `sagail record`: a loopback Leap service replaying a real recording as protocol-6
frames, the controls (a FIFO, a file), the live view into a .rrd read back with rerun's own reader, and
the endings a live session can have (quit, a lost device, Ctrl-C, a stalled stream), each resumable."""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from collections import defaultdict
from pathlib import Path

import pytest
from test_sources import SHARED, leap_server, needs_shared

from sagail.cli import main
from teleop.controls import Controls, parse_command
from teleop.errors import RecordError
from teleop.record import episode_seed
from teleop.sources.base import make_source

pytestmark = needs_shared


def real_lines(seconds: float, name: str = "pinch-57fps.json.lz") -> list[str]:
    """A real recording's frames as protocol-6 messages, looped (timestamps and ids continued) to `seconds`."""
    from teleop.leap import load_recording

    frames = [f.raw for f in load_recording(SHARED / name).frames]
    t0, t1 = frames[0]["timestamp"], frames[-1]["timestamp"]
    span = t1 - t0 + 17_000
    out, k = [], 0
    while not out or json.loads(out[-1])["timestamp"] - t0 < seconds * 1e6:
        for i, f in enumerate(frames):
            d = dict(f, timestamp=f["timestamp"] + k * span, id=int(f.get("id") or 0) + k * len(frames) + i)
            out.append(json.dumps(d))
        k += 1
    return out


def session(folder) -> dict:
    return json.loads((folder / "session.json").read_text())


def feed_fifo(path, commands, first_s: float, gap_s: float, after=None) -> threading.Thread:
    """Write `commands` to the FIFO once the recorder opens it (and the file `after` exists, when given: the
    session has started, so a loaded machine's slow start-up does not eat the delays): the first after
    `first_s`, then one every `gap_s`."""

    def run():
        deadline = time.monotonic() + 60
        while True:
            try:
                fd = os.open(path, os.O_WRONLY | os.O_NONBLOCK)
                break
            except OSError:  # ENXIO: no reader yet
                if time.monotonic() > deadline:
                    return
                time.sleep(0.05)
        with os.fdopen(fd, "w") as f:
            while after is not None and not Path(after).exists() and time.monotonic() < deadline:
                time.sleep(0.05)
            time.sleep(first_s)
            for cmd in commands:
                f.write(cmd + "\n")
                f.flush()
                time.sleep(gap_s)

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t


def rrd_rows(path) -> dict[str, list[int]]:
    """{entity: the `step` of every row} with rerun's own reader (static rows left out)."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    rows: dict[str, list[int]] = defaultdict(list)
    for chunk in reader.stream(store=reader.recordings()[0]):
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        rows[str(chunk.entity_path)] += batch.column("step").to_pylist()
    return rows


COMMON = ["--source", "leap-live", "--episodes", "6", "--episode-length", "60", "--seed", "5"]


def test_fifo_controls_and_the_rrd_view(tmp_path):
    out, rrd, fifo = tmp_path / "s", tmp_path / "view.rrd", tmp_path / "controls"
    os.mkfifo(fifo)
    with leap_server(real_lines(14.0), speed=1.0) as url:
        writer = feed_fifo(fifo, ["redo", "pause", "resume", "next", "quit"], first_s=1.0, gap_s=0.6,
                           after=out / "session.json")  # fmt: skip
        args = ["record", *COMMON, "--url", url, "--out", str(out), "--reset-s", "0.2", "--controls", str(fifo)]
        assert main([*args, "--display", f"rrd:{rrd}"]) == 0
        writer.join(timeout=10)
    s = session(out)
    eps = s["episodes"]
    assert [e["operator_action"] for e in eps] == ["redo", "next", "quit"]
    assert eps[0]["reason"] == "redo" and eps[2]["reason"] == "quit" and not eps[2]["kept"]
    assert eps[0]["seed"] == eps[1]["seed"] == episode_seed(5, 0) and eps[2]["seed"] == episode_seed(5, 1)
    if eps[0]["goal_distance"] is not None and eps[1]["goal_distance"] is not None:
        assert eps[0]["goal_distance"] == eps[1]["goal_distance"]  # the same goal, from the same state
    assert s["status"] == "quit" and s["attempted"] == 3
    assert all("operator_action" in e for e in eps)

    rows = rrd_rows(rrd)
    for entity in ("/live/hand/capsules", "/live/hand/boxes", "/live/block", "/live/target", "/live/leap/points"):
        assert rows[entity], entity
    status = sorted(rows["/live/status"])
    assert status == list(range(len(status)))  # one status row per control tick, none missing
    assert len(status) >= sum(e["length"] for e in eps) + 5  # the run steps plus the reset and paused ticks
    assert sorted(rows["/live/series/goal"]) == status
    assert not rrd.with_name(rrd.name + ".partial").exists()

    # `quit` left a session that --resume continues: the quit goal comes back
    again = tmp_path / "next.txt"
    again.write_text("next\n")
    with leap_server(real_lines(3.0), speed=1.0) as url:
        args = ["record", *COMMON, "--url", url, "--out", str(out), "--resume", "--episodes", "4"]
        assert main([*args, "--display", "none", "--reset-s", "0", "--controls", str(again)]) == 0
    s = session(out)
    assert s["attempted"] == 4 and s["episodes"][3]["seed"] == eps[2]["seed"]
    assert s["episodes"][3]["operator_action"] == "next" and s["status"] == "complete"
    assert len(s["runs"]) == 2 and (out / "leap-stream-2.jsonl").exists()


def test_device_disconnect_discards_the_attempt_and_resumes(tmp_path, capsys):
    out = tmp_path / "s"
    with leap_server(real_lines(1.5), speed=1.0) as url:  # the service goes away 1.5 s in
        assert main(["record", *COMMON, "--url", url, "--out", str(out), "--display", "none", "--reset-s", "0"]) == 0
    assert "device disconnected" in capsys.readouterr().err
    s = session(out)
    last = s["episodes"][-1]
    assert last["reason"] == "device disconnected" and not last["kept"] and last["operator_action"] == "none"
    assert s["status"] == "device disconnected"
    lost_seed = last["seed"]
    quit_now = tmp_path / "quit.txt"
    quit_now.write_text("quit\n")
    with leap_server(real_lines(2.0), speed=1.0) as url:
        args = ["record", *COMMON, "--url", url, "--out", str(out), "--resume", "--display", "none"]
        assert main([*args, "--controls", str(quit_now)]) == 0
    s = session(out)
    assert s["episodes"][-1]["seed"] == lost_seed and s["episodes"][-1]["operator_action"] == "quit"


def test_ctrl_c_leaves_a_resumable_session(tmp_path):
    out = tmp_path / "s"
    # A shell's background job inherits SIGINT ignored, and Python then installs no KeyboardInterrupt handler.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    with leap_server(real_lines(20.0), speed=1.0) as url:
        timer = threading.Timer(3.0, os.kill, (os.getpid(), signal.SIGINT))
        timer.start()
        try:
            rc = main(["record", *COMMON, "--url", url, "--out", str(out), "--display", "none", "--reset-s", "0"])
        finally:
            timer.cancel()
            signal.signal(signal.SIGINT, previous)
    assert rc == 130
    s = session(out)
    assert s["status"] == "interrupted"
    quit_now = tmp_path / "quit.txt"
    quit_now.write_text("quit\n")
    with leap_server(real_lines(2.0), speed=1.0) as url:
        args = ["record", *COMMON, "--url", url, "--out", str(out), "--resume", "--display", "none"]
        assert main([*args, "--controls", str(quit_now)]) == 0
    assert session(out)["status"] == "quit"


def test_a_stalled_stream_ends_the_session_with_exit_2(tmp_path, capsys):
    lines = real_lines(0.6)
    frozen = json.loads(lines[-1])
    lines += [json.dumps(dict(frozen, id=frozen["id"] + 1 + i)) for i in range(150)]  # the clock stops, 3 s
    out = tmp_path / "s"
    with leap_server(lines, interval_s=0.02) as url:
        args = ["record", *COMMON, "--url", url, "--out", str(out), "--display", "none", "--reset-s", "0"]
        rc = main([*args, "--stall-s", "0.5"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and "stream stalled" in err[-1]
    s = session(out)
    assert s["status"] == "stream stalled" and s["episodes"][-1]["reason"] == "stream stalled"


def _served(lines, tmp_path, **kwargs):
    save = tmp_path / "live.jsonl"
    with leap_server(lines, interval_s=0.0) as url:
        with make_source("leap-live", url=url, save=save, frame_timeout_s=3.0, **kwargs) as src:
            got = list(iter(src.read, None))
    return src, got, save


def test_malformed_and_oversized_messages_are_skipped_and_counted(tmp_path):
    good = real_lines(0.3)
    frame = json.loads(good[0])
    bad = [
        "[1, 2, 3]",  # a list: not an object
        "42",
        json.dumps(dict(frame, id=None)),
        json.dumps(dict(frame, hands={"0": 1})),
        json.dumps(dict(frame, hands=[dict(frame["hands"][0], id=None)])),
        json.dumps(dict(frame, timestamp=float("nan"))),
        json.dumps(dict(frame, timestamp=1e300)),
        json.dumps(dict(frame, timestamp="soon")),
    ]
    bound = max(len(line) for line in good) + 100
    bad.append(json.dumps(dict(frame, pad="x" * bound)))  # over the bound
    lines = good[:3] + bad + good[3:]
    src, got, save = _served(lines, tmp_path, max_message_bytes=bound)
    assert len(got) == len(good)  # every good frame, the reader never died
    st = src.stats
    assert st["bad_messages"] == 2 and st["malformed_frames"] == 6 and st["oversized_messages"] == 1
    with make_source("leap-replay", path=save) as again:  # only parsed messages were saved
        assert len(list(iter(again.read, None))) == len(good)


def test_an_attempt_without_usable_hand_frames_is_not_kept(tmp_path):
    lines = real_lines(1.6)
    for i in range(2, len(lines)):  # the hand seen in two frames, then all NaN
        d = json.loads(lines[i])
        for h in d["hands"]:
            h["palmPosition"] = [float("nan")] * 3
        lines[i] = json.dumps(d)
    out = tmp_path / "s"
    with leap_server(lines, speed=1.0) as url:
        args = ["record", *COMMON, "--url", url, "--out", str(out), "--display", "none", "--reset-s", "0"]
        assert main([*args, "--episodes", "1", "--episode-length", "20"]) == 0
    s = session(out)
    (ep,) = s["episodes"]
    assert not ep["kept"] and ep["reason"].startswith("no usable hand frames")
    assert s["source_stats"]["nan_frames"] > 0


def test_controls_file_and_words(tmp_path):
    p = tmp_path / "c.txt"
    p.write_text("# a script\nnext\n\nredo\npause\nresume  # again\nbogus\nquit\n")
    with Controls(p) as c:
        deadline = time.monotonic() + 5
        got = []
        while len(got) < 5 and time.monotonic() < deadline:
            cmd = c.poll()
            if cmd:
                got.append(cmd)
            else:
                time.sleep(0.01)
        assert got == ["next", "redo", "pause", "resume", "quit"] and c.errors and "bogus" in c.errors[0]
    assert parse_command("  NEXT ") == "next" and parse_command("# x") is None
    with pytest.raises(RecordError, match="unknown control"):
        parse_command("stop")
    with pytest.raises(RecordError, match="no such file"):
        Controls(tmp_path / "missing")
    c = Controls()
    c.put("toggle")
    c.put("toggle")
    assert (c.poll(), c.poll()) == ("pause", "resume")


def test_a_second_live_recorder_is_refused_before_it_touches_the_stream_being_saved(tmp_path, capsys, lock_holder):
    """The first recorder writes the stream it receives into the folder from the moment it connects; a second
    one on the same folder is refused by the lock before it connects, so the first's capture is untouched and
    an empty folder it created is not left behind."""
    out = tmp_path / "s"
    out.mkdir()
    capture = out / "leap-stream.jsonl.partial"  # the running recorder's stream in progress
    capture.write_text('{"version": 6}\n{"id": 1}\n')
    with lock_holder(out) as pid:
        with leap_server(real_lines(2.0), speed=1.0) as url:
            rc = main(["record", *COMMON, "--url", url, "--out", str(out), "--display", "none"])
        assert rc == 2 and f"{out} is in use by pid {pid}" in capsys.readouterr().err
        assert capture.read_text() == '{"version": 6}\n{"id": 1}\n'
    fresh = tmp_path / "new"
    rc = main(["record", *COMMON, "--url", "ws://127.0.0.1:9/v6.json", "--out", str(fresh), "--display", "none"])
    assert rc == 2 and not fresh.exists()  # nothing to connect to: the folder it made is gone again
