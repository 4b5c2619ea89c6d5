"""`sagail sweep` on Ray with the smoke preset: the folders `sagail train` writes with equal metrics, a killed
worker restarted from its checkpoint, an interrupted sweep continued without training an epoch twice, and
the cluster path on two Ray nodes started on 127.0.0.1."""

from __future__ import annotations

import itertools
import json
import logging
import os
import secrets
import shlex
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from learner.demos import generate_demos  # noqa: E402
from learner.runs import TIME_COLUMNS, read_metrics  # noqa: E402
from learner.sweep import SweepSpec, plan, read_record, run_sweep, train_commands, triage  # noqa: E402
from learner.toy_env import scripted_expert  # noqa: E402
from sagail.cli import main  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ENV = "PointReach-v0"
RUN_FILES = {"config.json", "metrics.csv", "checkpoint.pt", "learning_curve.png", "policies", "checksums.json"}


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    from teleop.mcap_io import write_episode

    d = tmp_path_factory.mktemp("demos")
    for k, ep in enumerate(generate_demos(ENV, scripted_expert(ENV), 3, seed=1)):
        write_episode(d / f"episode_{k:06d}.mcap", ep)
    return d


@pytest.fixture(scope="module")
def local_ray():
    """One local Ray for the in-process sweeps (run_sweep uses the Ray this process holds)."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    previous = signal.getsignal(signal.SIGTERM)
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING)
    signal.signal(signal.SIGTERM, previous)
    yield
    ray.shutdown()


def _spec(out, demos, **kw) -> SweepSpec:
    kw = {"algos": ("goal-sagail", "ddpg-her"), "seeds": (0, 1), "env_id": ENV, "preset": "smoke", **kw}
    return SweepSpec(out=str(out), demos=str(demos), **kw)


def _rows(run_dir) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in TIME_COLUMNS} for r in read_metrics(run_dir)]


def _config(run_dir) -> dict:
    cfg = json.loads((Path(run_dir) / "config.json").read_text())
    cfg.pop("out")
    return cfg


def test_folder_names_grid_and_bad_specs(tmp_path, demo_dir):
    spec = _spec(tmp_path / "g", demo_dir, grid=(("gail_mix", ("paper", "add")), ("c_comb", ("0.5",))))
    names = [t.name for t in plan(spec.validate())]
    assert names[:4] == ["goal-sagail-gail_mixpaper-c_comb0.5-s0", "ddpg-her-gail_mixpaper-c_comb0.5-s0",
                         "goal-sagail-gail_mixadd-c_comb0.5-s0", "ddpg-her-gail_mixadd-c_comb0.5-s0"]  # fmt: skip
    plain = [t.name for t in plan(_spec(tmp_path, demo_dir))]
    assert len(names) == 8 and plain == ["goal-sagail-s0", "ddpg-her-s0", "goal-sagail-s1", "ddpg-her-s1"]
    for bad, why in [
        (dict(grid=(("seed", ("1",)),)), "has its own flag"),
        (dict(grid=(("gail_mix", ("add",)),), sets=("gail_mix=paper",)), "both in --set and --grid"),
        (dict(grid=(("no_such", ("1",)),)), "unknown config field"),
        (dict(demos=None), "learns from demonstrations"),
    ]:
        kw = {"algos": ("goal-sagail",), "seeds": (0,), "out": str(tmp_path), "env_id": ENV, "demos": demo_dir, **bad}
        with pytest.raises(ValueError, match=why):
            SweepSpec(**kw).validate()
    assert main(["sweep", "--algos", "goal-gail", "--seeds", "0", "--env", ENV, "--out", str(tmp_path / "x")]) == 2
    with pytest.raises(ValueError, match="demo folder .* does not exist"):
        _spec(tmp_path, tmp_path / "missing").validate()


def test_a_2x2_sweep_writes_train_folders_with_train_metrics(local_ray, tmp_path, demo_dir, capsys):
    """Every trial's folder is the one `sagail train` writes; a printed command line run by hand makes a folder
    with the same config and metrics; a re-run skips everything; more seeds add runs, mismatching settings
    are refused in one line naming the folder."""
    spec = _spec(tmp_path / "sweep", demo_dir)
    direct = _spec(tmp_path / "direct", demo_dir, algos=("goal-sagail",), seeds=(1,))
    (line,), _ = train_commands(direct)
    assert line.startswith("sagail train --algo goal-sagail --env PointReach-v0 --demos ") and "--resume" not in line
    assert main(["sweep", *_cli(direct), "--print-commands"]) == 0 and capsys.readouterr().out.strip() == line
    assert main(shlex.split(line)[1:]) == 0  # the run `sagail train` makes
    assert triage(direct)[1] and not triage(direct)[0]  # a finished plain `sagail train` folder is skipped

    res = run_sweep(spec)
    assert res.failed == [] and {r.status for r in res.trials.values()} == {"finished"}
    for t in plan(spec):
        assert {p.name for p in Path(t.run_dir).iterdir()} == RUN_FILES
    assert (tmp_path / "sweep" / "compare" / "summary.csv").exists() and len(res.compare_table) == 2
    ours, theirs = tmp_path / "sweep" / "goal-sagail-s1", tmp_path / "direct" / "goal-sagail-s1"
    assert _config(ours) == _config(theirs) and _rows(ours) == _rows(theirs) and len(_rows(ours)) == 2

    mtimes = {t.name: (Path(t.run_dir) / "checkpoint.pt").stat().st_mtime_ns for t in plan(spec)}
    again = run_sweep(spec)
    assert {r.status for r in again.trials.values()} == {"skipped"}
    more = _spec(tmp_path / "sweep", demo_dir, seeds=(0, 1, 2))
    lines, finished = train_commands(more)
    assert len(finished) == 4 and [shlex.split(x)[shlex.split(x).index("--out") + 1] for x in lines] == [
        str(tmp_path / "sweep" / n) for n in ("goal-sagail-s2", "ddpg-her-s2")
    ]
    assert mtimes == {t.name: (Path(t.run_dir) / "checkpoint.pt").stat().st_mtime_ns for t in plan(spec)}
    capsys.readouterr()
    rc = main(["sweep", *_cli(spec), "--set", "gail_mix=add"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert f"cannot resume {tmp_path / 'sweep' / 'goal-sagail-s0'}: it was trained with gail_mix='paper'" in err


def test_a_failing_run_is_one_line_naming_its_folder_and_the_others_finish(local_ray, tmp_path, demo_dir, capsys):
    """A run whose training raises is not retried (a settings or data problem stays one); the sweep finishes the
    others, records the error, and exits 2 with one line naming the run folder and sweep.json."""
    empty = tmp_path / "no-demos"
    empty.mkdir()
    spec = _spec(tmp_path / "sweep", empty, algos=("goal-gail", "ddpg-her"), seeds=(0,), epochs=1)
    rc = main(["sweep", *_cli(spec), "--epochs", "1"])
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert rc == 2 and last.startswith(
        f"sagail sweep: error: 1 of 2 runs failed; {tmp_path / 'sweep' / 'goal-gail-s0'}: "
    )
    assert "holds no episodes" in last and last.endswith(f"(all: {tmp_path / 'sweep' / 'sweep.json'})")
    trials = read_record(spec.out)["trials"]
    assert trials["ddpg-her-s0"]["status"] == "finished" and trials["goal-gail-s0"]["status"] == "failed"
    assert len(trials["goal-gail-s0"]["attempts"]) == 1 and "Traceback" not in last


def test_a_killed_worker_is_restarted_from_its_checkpoint(local_ray, tmp_path, demo_dir):
    # 12 epochs: the kill at epoch 1 must land while the run still trains; an idle 2-core machine made 5 epochs
    # before the event reached the driver, and the SIGKILL hit the idle worker after the run had finished.
    spec = _spec(tmp_path / "sweep", demo_dir, algos=("ddpg-her",), seeds=(3,), sets=("epochs=12", "n_cycles=16"))
    pids, killed = {}, []

    def on_event(ev):  # SIGKILL the worker once it has stored epoch 1 (as an OOM kill or a crash would)
        if ev["kind"] == "start":
            pids[ev["trial"]] = ev["pid"]
        elif ev["kind"] == "epoch" and ev["attempt"] == 0 and not killed:
            os.kill(pids[ev["trial"]], signal.SIGKILL)
            killed.append(pids[ev["trial"]])

    res = run_sweep(spec, on_event=on_event)
    rec = res.trials["ddpg-her-s3"]
    assert killed and rec.status == "finished" and len(rec.attempts) == 2, rec
    assert "worker died" in rec.attempts[0]["outcome"] and rec.attempts[1]["pid"] != killed[0]
    assert rec.attempts[1]["first_epoch"] >= 2  # continued from a checkpoint, not from scratch

    from learner.runs import train_config
    from learner.trainer import train

    cfg, explicit = train_config("ddpg-her", ENV, tmp_path / "whole", preset="smoke", seed=3, sets=spec.sets,
                                 threads=1, quiet=True)  # fmt: skip
    train(cfg, explicit=explicit)
    whole = _rows(tmp_path / "whole")
    assert _rows(tmp_path / "sweep" / "ddpg-her-s3") == whole and len(whole) == 12


def test_an_interrupted_sweep_continues_and_trains_nothing_twice(local_ray, tmp_path, demo_dir):
    """SIGTERM to `sagail sweep`: exit 143 with one line; running it again resumes each unfinished run right
    after its last stored epoch and skips the finished ones; a third run trains nothing."""
    sets = ("epochs=6", "n_cycles=8")
    spec = _spec(tmp_path / "sweep", demo_dir, algos=("ddpg-her", "goal-gail"), seeds=(0,), sets=sets)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "RAY_USAGE_STATS_ENABLED": "0"}
    proc = subprocess.Popen([sys.executable, "-m", "sagail.cli", "sweep", *_cli(spec)], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    deadline = time.time() + 120
    while time.time() < deadline and not any((Path(t.run_dir) / "metrics.csv").exists() for t in plan(spec)):
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert err.strip().splitlines()[-1] == "sagail sweep: terminated (SIGTERM)"
    stored = {t.name: len(read_metrics(t.run_dir)) if (Path(t.run_dir) / "metrics.csv").exists() else 0
              for t in plan(spec)}  # fmt: skip
    assert any(stored.values()) and not all(n == 6 for n in stored.values())

    res = run_sweep(spec)
    for name, n in stored.items():
        rec = res.trials[name]
        assert rec.status == ("skipped" if n == 6 else "finished") and rec.epoch == 6
        if n < 6:
            assert [a["first_epoch"] for a in rec.attempts] == [n + 1], (name, n, rec.attempts)
        if n:  # the interrupted attempt is kept: where it ran, and that it was interrupted
            assert rec.earlier[-1]["outcome"] == "interrupted" and rec.earlier[-1]["pid"] != rec.attempts[0]["pid"]
    again = run_sweep(spec).trials
    assert {r.status for r in again.values()} == {"skipped"}
    assert all(again[n].earlier == [*res.trials[n].earlier, *res.trials[n].attempts] for n in again)


def _cli(spec: SweepSpec) -> list[str]:
    argv = ["--algos", *spec.algos, "--seeds", *map(str, spec.seeds), "--env", spec.env_id, "--demos", spec.demos,
            "--preset", spec.preset, "--out", spec.out]  # fmt: skip
    for s in spec.sets:
        argv += ["--set", s]
    return argv + (["--epochs", str(spec.epochs)] if spec.epochs is not None else [])


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_sweep_on_a_two_node_cluster_on_this_machine(tmp_path, demo_dir):
    """A head and a second node, each `ray start` in its own process group with 1 CPU; `sagail sweep
    --address` places the trials on both (sweep.json names each trial's node id), and every run finishes.
    Teardown kills only the two process groups started here."""
    ray_bin = str(Path(sys.executable).with_name("ray"))
    port = _free_port()
    env = {**os.environ, "PYTHONPATH": str(ROOT), "RAY_USAGE_STATS_ENABLED": "0",
           "RAY_AUTH_TOKEN": secrets.token_hex(32)}  # fmt: skip
    env.pop("RAY_ADDRESS", None)

    def node(*extra):
        common = ["--num-cpus=1", "--node-ip-address=127.0.0.1", "--block", "--disable-usage-stats",
                  f"--dashboard-agent-listen-port={_free_port()}", f"--metrics-export-port={_free_port()}"]  # fmt: skip
        log = open(tmp_path / f"node-{next(started)}.log", "w")
        return subprocess.Popen([ray_bin, "start", *extra, *common], env=env, start_new_session=True,
                                stdout=log, stderr=subprocess.STDOUT)  # fmt: skip

    nodes: list[subprocess.Popen] = []
    started = itertools.count()
    try:
        nodes.append(node("--head", f"--port={port}", "--include-dashboard=false"))
        _wait_for(lambda: _gcs_up(port), 60, "the head node")
        probe = (f"import ray, time; ray.init(address='127.0.0.1:{port}', logging_level='ERROR')\n"
                 "alive = lambda: len([n for n in ray.nodes() if n['Alive']])\nt = time.time()\n"
                 "while alive() < 2 and time.time() - t < 90: time.sleep(0.5)\nprint(alive())")  # fmt: skip
        # On a loaded machine a joining raylet can die waiting for its agent's ports (Ray's own start-up
        # bound); a real operator runs `ray start` again, and so does this test, up to three times.
        for _ in range(3):
            nodes.append(node(f"--address=127.0.0.1:{port}"))
            alive = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True,
                                   timeout=180)  # fmt: skip
            if (alive.stdout.strip().splitlines() or ["0"])[-1] == "2":
                break
            _kill_group(nodes.pop())
        else:
            raise AssertionError(f"the second node did not join in 3 tries: {alive.stderr[-2000:]}")
        spec = _spec(tmp_path / "sweep", demo_dir, seeds=(0, 1), sets=("epochs=3", "n_cycles=8"))
        argv = [sys.executable, "-m", "sagail.cli", "sweep", *_cli(spec), "--address", f"127.0.0.1:{port}"]
        proc = subprocess.run(argv, cwd=ROOT, env=env, capture_output=True, text=True, timeout=240)
        assert proc.returncode == 0, proc.stderr[-2000:]
        record = read_record(spec.out)["trials"]
        assert {r["status"] for r in record.values()} == {"finished"} and len(record) == 4
        assert len({r["attempts"][-1]["node_id"] for r in record.values()}) == 2  # both nodes ran trials
        for name, r in record.items():
            assert len(read_metrics(r["run_dir"])) == 3, name
    finally:
        for p in nodes:
            _kill_group(p)


def _gcs_up(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


def _wait_for(cond, seconds: float, what: str) -> None:
    deadline = time.time() + seconds
    while time.time() < deadline:
        if cond():
            return
        time.sleep(0.3)
    raise AssertionError(f"{what} did not come up in {seconds} s")


def _kill_group(p: subprocess.Popen) -> None:
    """Only what this test started: the `ray start` process group (its raylet, GCS and workers)."""
    try:
        os.killpg(p.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    p.wait(timeout=30)


def test_the_progress_view_shows_every_run_in_flight():
    """On a terminal: a table redrawn in place (trial, attempt, node, epoch, env steps, success, elapsed) of the
    runs in flight; elsewhere a line an event."""
    import io

    from learner.sweep import ProgressView, TrialRecord

    attempt = {"attempt": 0, "node_id": "abcdef123456", "hostname": "h", "pid": 7}
    recs = {"goal-sagail-s0": TrialRecord("d/goal-sagail-s0", "running", 3, 10, 1200, 0.25, attempts=[attempt]),
            "ddpg-her-s0": TrialRecord("d/ddpg-her-s0", "finished", 10, 10),
            "ddpg-her-s1": TrialRecord("d/ddpg-her-s1", "pending", 0, 10)}  # fmt: skip
    out = io.StringIO()
    view = ProgressView(out, tty=True)
    view.render(recs, {"goal-sagail-s0": time.time() - 65})
    view.render(recs, {"goal-sagail-s0": time.time() - 66})
    first, second = out.getvalue().split("\x1b[3F\x1b[J")  # the second drawing replaces the first's 3 lines
    assert first == second.replace("1m06s", "1m05s")
    head, row, foot = first.splitlines()
    assert head.split() == ["trial", "try", "node", "epoch", "env", "steps", "success", "elapsed"]
    assert row.split() == ["goal-sagail-s0", "1", "abcdef12", "3/10", "1200", "0.25", "1m05s"]
    assert foot == "1 finished, 0 skipped, 0 failed, 1 waiting"
    lines = io.StringIO()
    ProgressView(lines, tty=False).event("goal-sagail-s0", recs["goal-sagail-s0"], {"kind": "epoch", "wall_time_s": 61})
    assert lines.getvalue() == "goal-sagail-s0: epoch 3/10 env_steps 1200 success 0.25 (1m01s of training)\n"
