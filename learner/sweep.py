"""Method x seed x setting grids on Ray: each trial the run `sagail train` makes, on one machine or a cluster.

    spec (algos x seeds x grid)  ->  plan: one Trial a run folder, DIR/<algo>[-<field><value>...]-s<seed>
                                 ->  skip finished folders, refuse mismatching ones (before Ray starts)
                                 ->  a Ray task a trial: learner.trainer.train(cfg, resume=<checkpoint.pt>)
                                 ->  per-epoch rows to a board actor -> the progress view, DIR/sweep.json
                                 ->  a worker that dies: the trial again from its checkpoint.pt (bounded)
                                 ->  learner.compare over the grid into DIR/compare

Ray core, not Ray Tune: a trial must write exactly the folder `sagail train` writes and resume from that
folder's checkpoint.pt, which the trainer already makes exact (a resumed run equals an uninterrupted one).
Tune would bring its own trial directories, checkpoint copies, experiment state and restore logic alongside
ours; with core tasks the run folder is the only state, a retry is "submit again; the task resumes if
checkpoint.pt is there", and re-running the command after Ctrl-C or a reboot is the same path. Each trial
runs in a fresh worker process (`max_calls=1`), as a `sagail train` process would: no state carried between
runs, a run's memory returned when it ends.

The settings of a trial come from `learner.runs.train_config`, the function `sagail train` uses, so
`train_commands` prints command lines that make the same folders.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import re
import shlex
import signal
import socket
import sys
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from learner.config import ALGOS, Algo, TrainConfig, parse_override
from learner.runs import CHECKPOINT, last_epoch, read_config, train_config
from shadowhand_env.files import atomic_write

RECORD = "sweep.json"
NOT_GRIDDED = ("algo", "seed", "env_id", "out", "demos", "preset")  # flags of their own
_SAFE = re.compile(r"[^A-Za-z0-9._+-]")


@dataclass(frozen=True)
class SweepSpec:
    """A sweep: the cross product algos x seeds x grid, every run with the same `sets` (FIELD=VALUE texts,
    as `sagail train --set`). `grid` maps a field to its values, in order."""

    algos: tuple[str, ...]
    seeds: tuple[int, ...]
    out: str
    env_id: str = "ShadowHandBlockRotateZ-v0"
    demos: str | None = None
    preset: str = "paper"
    epochs: int | None = None
    sets: tuple[str, ...] = ()
    grid: tuple[tuple[str, tuple[str, ...]], ...] = ()
    authors_options: bool = False
    address: str | None = None  # None: a local Ray on this machine's cores
    cpus_per_run: int = 1  # Ray CPUs a trial holds, and its torch threads
    gpus_per_run: float = 0.0
    max_concurrent: int | None = None  # None: as many as the cluster's resources hold
    max_retries: int = 2  # restarts of a trial whose worker died

    def validate(self) -> SweepSpec:
        if not self.algos or not self.seeds:
            raise ValueError("a sweep needs at least one --algos and one --seeds value")
        for algo in self.algos:
            if algo not in ALGOS:
                raise ValueError(f"unknown algo {algo!r}; available: {', '.join(ALGOS)}")
        if self.demos is None and any(Algo(a).imitation for a in self.algos):
            raise ValueError(f"{next(a for a in self.algos if Algo(a).imitation)} learns from demonstrations: "
                             "pass --demos DIR")  # fmt: skip
        if self.demos is not None and not Path(self.demos).is_dir():
            raise ValueError(f"demo folder {self.demos} does not exist")
        if self.cpus_per_run < 1 or self.gpus_per_run < 0 or self.max_retries < 0:
            raise ValueError("--cpus-per-run must be >= 1, --gpus-per-run and --max-retries >= 0")
        if self.max_concurrent is not None and self.max_concurrent < 1:
            raise ValueError("--max-concurrent must be >= 1")
        set_fields = {parse_override(s)[0] for s in self.sets}
        for name, values in self.grid:
            if name in NOT_GRIDDED:
                raise ValueError(f"--grid {name}=...: {name} has its own flag (--algos, --seeds, --env, ...)")
            if name in set_fields:
                raise ValueError(f"{name} is both in --set and --grid; give it in one")
            if not values:
                raise ValueError(f"--grid {name}= needs at least one value")
            for v in values:
                parse_override(f"{name}={v}")  # an unknown field or a bad value fails here, in one line
        return self


def parse_grid(texts) -> tuple[tuple[str, tuple[str, ...]], ...]:
    """`--grid F=V1,V2` texts -> ((field, (V1, V2)), ...); a field named twice is refused."""
    grid: dict[str, tuple[str, ...]] = {}
    for text in texts:
        if "=" not in text:
            raise ValueError(f"--grid needs FIELD=V1,V2,..., got {text!r}")
        name, raw = text.split("=", 1)
        name = name.strip().replace("-", "_")
        if name in grid:
            raise ValueError(f"--grid names {name} twice")
        grid[name] = tuple(v.strip() for v in raw.split(",") if v.strip())
    return tuple(grid.items())


@dataclass(frozen=True)
class Trial:
    """One run of the sweep: its folder name says its algo, grid point and seed."""

    name: str
    algo: str
    seed: int
    grid_sets: tuple[str, ...]  # this grid point's FIELD=VALUE texts
    run_dir: str


def plan(spec: SweepSpec) -> list[Trial]:
    """The trials in the order they start: seed by seed, so the first seed of every setting comes first."""
    names = [n for n, _ in spec.grid]
    points = list(itertools.product(*(values for _, values in spec.grid)))
    trials, seen = [], {}
    for seed in spec.seeds:
        for point in points:
            for algo in spec.algos:
                tag = "".join(f"-{n}{_SAFE.sub('_', v)}" for n, v in zip(names, point, strict=True))
                name = f"{algo}{tag}-s{seed}"
                sets = tuple(f"{n}={v}" for n, v in zip(names, point, strict=True))
                if name in seen and seen[name] != sets:
                    raise ValueError(f"grid values {seen[name]} and {sets} both make the folder name {name}")
                seen[name] = sets
                trials.append(Trial(name, algo, int(seed), sets, str(Path(spec.out) / name)))
    return list({t.name: t for t in trials}.values())  # a seed or value given twice runs once


def trial_config(spec: SweepSpec, trial: Trial) -> tuple[TrainConfig, frozenset[str], bool]:
    """(config, explicit fields, resume) of a trial: `sagail train` with the sweep's flags; it resumes when
    its folder holds a checkpoint (decided where it runs, so a restarted trial continues)."""
    resume = (Path(trial.run_dir) / CHECKPOINT).exists()
    cfg, explicit = train_config(
        trial.algo, spec.env_id, trial.run_dir, preset=spec.preset, seed=trial.seed,
        demos=spec.demos if Algo(trial.algo).imitation else None, epochs=spec.epochs,
        sets=(*spec.sets, *trial.grid_sets), authors_options=spec.authors_options, threads=spec.cpus_per_run,
        quiet=True, resume=resume,
    )  # fmt: skip
    return cfg, explicit, resume


def train_command(spec: SweepSpec, trial: Trial) -> list[str]:
    """The `sagail train` command line that makes this trial's folder (with --resume where it has a
    checkpoint): for SLURM arrays or GNU parallel instead of Ray."""
    cmd = ["sagail", "train", "--algo", trial.algo, "--env", spec.env_id]
    if Algo(trial.algo).imitation:
        cmd += ["--demos", spec.demos]
    cmd += ["--preset", spec.preset, "--seed", str(trial.seed), "--out", trial.run_dir]
    if spec.epochs is not None:
        cmd += ["--epochs", str(spec.epochs)]
    if spec.authors_options:
        cmd.append("--authors-options")
    for s in (*spec.sets, *trial.grid_sets):
        cmd += ["--set", s]
    cmd += ["--threads", str(spec.cpus_per_run), "--quiet"]
    if (Path(trial.run_dir) / CHECKPOINT).exists():
        cmd.append("--resume")
    return cmd


def train_commands(spec: SweepSpec) -> tuple[list[str], list[Trial]]:
    """(a shell line per unfinished trial, the finished trials left out)."""
    todo, finished = triage(spec.validate())
    return [shlex.join(train_command(spec, t)) for t in todo], finished


def triage(spec: SweepSpec) -> tuple[list[Trial], list[Trial]]:
    """(trials to run, trials already finished). A folder that holds a run, from this sweep or a plain
    `sagail train`, must have been trained with the trial's settings: one that differs is refused here, in
    one line naming the folder, before any trial starts."""
    todo, finished = [], []
    for trial in plan(spec):
        cfg, explicit, _ = trial_config(spec, trial)
        run_dir = Path(trial.run_dir)
        if (run_dir / "config.json").exists():
            from learner.trainer import check_resumable

            saved = read_config(run_dir)
            check_resumable(run_dir, cfg, saved, explicit)
            if last_epoch(run_dir) >= cfg.epochs:
                finished.append(trial)
                continue
            if (run_dir / "metrics.csv").exists() and not (run_dir / CHECKPOINT).exists():
                raise ValueError(f"{run_dir} holds a run without {CHECKPOINT}: it cannot be continued; move it away")
            # config.json alone: a run stopped before its first epoch; it starts again from scratch
        elif (run_dir / CHECKPOINT).exists() or (run_dir / "metrics.csv").exists():
            raise ValueError(f"{run_dir} holds part of a run but no config.json; move it away")
        todo.append(trial)
    return todo, finished


# -- running on Ray -------------------------------------------------------------------------------------


def _run_trial(spec: SweepSpec, trial: Trial, attempt: int, board) -> dict:
    """A Ray task: one training run into its folder, progress rows to the board; stdout/stderr (and the
    traceback of a failure) appended to DIR/<trial>.log, beside the run folder, which stays what `sagail
    train` writes."""
    import contextlib

    import ray

    from learner.trainer import train

    where = {"node_id": ray.get_runtime_context().get_node_id(), "hostname": socket.gethostname(),
             "pid": os.getpid()}  # fmt: skip
    board.post.remote({"kind": "start", "trial": trial.name, "attempt": attempt, **where})
    cfg, explicit, resume = trial_config(spec, trial)
    keep = ("epoch", "env_steps", "success_rate", "wall_time_s")

    def on_epoch(row: dict) -> None:
        board.post.remote({"kind": "epoch", "trial": trial.name, "attempt": attempt, "epochs": cfg.epochs,
                           **{k: row[k] for k in keep}})  # fmt: skip

    Path(spec.out).mkdir(parents=True, exist_ok=True)
    with open(Path(spec.out) / f"{trial.name}.log", "a") as log:
        with contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
            try:
                result = train(cfg, resume=resume, explicit=explicit, on_epoch=on_epoch)
            except Exception:  # the sweep reports one line; the log keeps the whole story
                traceback.print_exc(file=log)
                raise
    last = result.metrics[-1] if result.metrics else {}
    return {**where, **{k: last.get(k) for k in keep}, "epochs": cfg.epochs}


class _Board:
    """A Ray actor the trials post their events to (start, each epoch); the driver drains it. Events from
    one trial arrive in the order it posted them."""

    def __init__(self):
        self.events: list[dict] = []

    def post(self, event: dict) -> None:
        self.events.append(event)

    def drain(self) -> list[dict]:
        out, self.events = self.events, []
        return out


@dataclass
class TrialRecord:
    """A trial's line in DIR/sweep.json: where each attempt ran and how it ended."""

    run_dir: str
    status: str = "pending"  # pending | running | finished | skipped | failed | interrupted
    epoch: int = 0
    epochs: int = 0
    env_steps: int | None = None
    success_rate: float | None = None
    error: str | None = None
    attempts: list[dict] = field(default_factory=list)  # {attempt, node_id, hostname, pid, first_epoch, ...}
    earlier: list[dict] = field(default_factory=list)  # the attempts of earlier runs of the command, oldest first


@dataclass
class SweepResult:
    out: Path
    trials: dict[str, TrialRecord]
    compare_table: list | None = None

    @property
    def failed(self) -> list[str]:
        return [n for n, r in self.trials.items() if r.status == "failed"]


def run_sweep(spec: SweepSpec, on_event: Callable[[dict], None] | None = None, progress=None) -> SweepResult:
    """Run every unfinished trial of `spec` on Ray (joining `spec.address`, or the Ray this process already
    holds, or a local one started here), then compare the grid into DIR/compare. Ctrl-C / SIGTERM stop
    every trial (each keeps its last finished epoch) and propagate; running again continues them.
    `on_event(event)` sees each board event in the driver (tests use it to kill a worker)."""
    import ray

    spec = spec.validate()
    if spec.address:  # another node's worker starts in another folder: name the shared paths absolutely
        spec = dataclasses.replace(spec, out=os.path.abspath(spec.out),
                                   demos=spec.demos and os.path.abspath(spec.demos))  # fmt: skip
    todo, finished = triage(spec)
    out = Path(spec.out)
    out.mkdir(parents=True, exist_ok=True)
    records = {}
    history = _earlier_attempts(out)
    for t in plan(spec):
        rec = records[t.name] = TrialRecord(t.run_dir, epoch=last_epoch(t.run_dir), earlier=history.get(t.name, []))
        rec.epochs = trial_config(spec, t)[0].epochs
    for t in finished:
        records[t.name].status = "skipped"
    view = progress if progress is not None else ProgressView(sys.stderr)
    sweep = _Driver(spec, records, view, on_event)
    started_ray = False
    if todo:
        started_ray = _connect(spec)
    try:
        if todo:
            sweep.run(todo)
    except BaseException:
        sweep.stop()
        raise
    finally:
        sweep.write()
        if started_ray:
            ray.shutdown()
    result = SweepResult(out, records)
    runs = [r.run_dir for r in records.values() if (Path(r.run_dir) / "metrics.csv").exists()]
    if runs:
        from learner.compare import compare_runs

        result.compare_table, _ = compare_runs(runs, out / "compare")
    return result


def _connect(spec: SweepSpec) -> bool:
    """Join the cluster at spec.address, or start a local Ray; True when this call started it. Ray's own
    SIGTERM handler (an exit) is put back to the caller's, so `kill` still stops the sweep through the
    command line's path (exit 143, trials stopped)."""
    import logging

    import ray

    if ray.is_initialized():
        return False
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.getsignal(signal.SIGTERM) if main_thread else None
    kwargs = dict(include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING)
    if spec.address:
        ray.init(address=spec.address, **kwargs)
    else:
        ray.init(address="local", num_cpus=os.cpu_count() or 1, **kwargs)  # never another cluster on this host
    if main_thread and previous is not None:
        signal.signal(signal.SIGTERM, previous)
    return True


class _Driver:
    """The loop on the machine that runs the command: submit, watch, retry, record."""

    def __init__(self, spec: SweepSpec, records: dict[str, TrialRecord], view, on_event):
        self.spec, self.records, self.view, self.on_event = spec, records, view, on_event
        self.inflight: dict = {}  # ObjectRef -> (trial, attempt)
        self.board = None
        self.started: dict[str, float] = {}
        self.t0 = time.time()

    def run(self, todo: list[Trial]) -> None:
        import ray

        self.board = ray.remote(num_cpus=0)(_Board).remote()
        task = ray.remote(max_calls=1)(_run_trial).options(
            num_cpus=self.spec.cpus_per_run, num_gpus=self.spec.gpus_per_run, max_retries=0,
            scheduling_strategy="SPREAD",  # a cluster's runs over its nodes, not packed on the head
        )  # fmt: skip
        queue = [(t, 0) for t in todo]
        limit = self.spec.max_concurrent or len(queue)
        last_write = 0.0
        while queue or self.inflight:
            while queue and len(self.inflight) < limit:
                trial, attempt = queue.pop(0)
                self.inflight[task.remote(self.spec, trial, attempt, self.board)] = (trial, attempt)
                self.records[trial.name].status = "pending"
            done, _ = ray.wait(list(self.inflight), num_returns=1, timeout=0.5)
            self._drain()
            for ref in done:
                trial, attempt = self.inflight.pop(ref)
                retry = self._finish(trial, attempt, ref)
                if retry:
                    queue.insert(0, (trial, attempt + 1))
            self.view.render(self.records, self.started)
            if done or time.time() - last_write > 5:
                self.write()
                last_write = time.time()
        self._drain()

    def _drain(self) -> None:
        import ray

        for ev in ray.get(self.board.drain.remote()):
            rec = self.records[ev["trial"]]
            if ev["kind"] == "start":
                rec.status = "running"
                self.started[ev["trial"]] = time.time()
                rec.attempts.append({k: ev[k] for k in ("attempt", "node_id", "hostname", "pid")})
            elif ev["kind"] == "epoch":
                rec.epoch, rec.epochs = int(ev["epoch"]), int(ev["epochs"])
                rec.env_steps, rec.success_rate = int(ev["env_steps"]), float(ev["success_rate"])
                if rec.attempts:
                    rec.attempts[-1].setdefault("first_epoch", rec.epoch)
                    rec.attempts[-1]["last_epoch"] = rec.epoch
            self.view.event(ev["trial"], rec, ev)
            if self.on_event is not None:
                self.on_event(ev)

    def _finish(self, trial: Trial, attempt: int, ref) -> bool:
        """Record how a task ended; True to submit it again (its worker died, retries left)."""
        import ray
        from ray.exceptions import RayTaskError

        rec = self.records[trial.name]
        self.started.pop(trial.name, None)
        try:
            res = ray.get(ref)
        except RayTaskError as exc:  # the training raised: a settings or data problem, not retried
            rec.status, rec.error = "failed", f"{trial.run_dir}: {_cause_line(exc)}"
            self._outcome(rec, f"error: {rec.error}")
        except ray.exceptions.RayError as exc:  # the worker or its node died
            why = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:200]
            self._outcome(rec, f"worker died ({type(exc).__name__}): {why}")
            if attempt < self.spec.max_retries:
                rec.status = "pending"
                self.view.note(f"{trial.name}: worker died; restarting from its last checkpoint "
                               f"(retry {attempt + 1} of {self.spec.max_retries})")  # fmt: skip
                return True
            rec.status, rec.error = "failed", f"{trial.run_dir}: worker died {attempt + 1} times ({why})"
        else:
            rec.status = "finished"
            rec.epoch, rec.epochs = int(res["epoch"] or 0), int(res["epochs"])
            rec.env_steps, rec.success_rate = res["env_steps"], res["success_rate"]
            self._outcome(rec, "finished")
        self.view.event(trial.name, rec, {"kind": rec.status})
        return False

    @staticmethod
    def _outcome(rec: TrialRecord, text: str) -> None:
        if rec.attempts:
            rec.attempts[-1]["outcome"] = text
        else:  # died before it could say where it ran
            rec.attempts.append({"outcome": text})

    def stop(self) -> None:
        """Ctrl-C / SIGTERM: cancel every trial in flight (each loses only the epoch in progress)."""
        import ray

        if self.board is not None:
            try:  # the epochs the trials finished since the last look belong in the record
                self._drain()
            except Exception:
                pass
        for ref, (trial, _) in list(self.inflight.items()):
            try:
                ray.cancel(ref, force=True)
            except Exception:  # already ended
                pass
            rec = self.records[trial.name]
            rec.status = "interrupted"
            if rec.attempts and "outcome" not in rec.attempts[-1]:
                rec.attempts[-1]["outcome"] = "interrupted"
        self.inflight.clear()

    def write(self) -> None:
        doc = {
            "spec": dataclasses.asdict(self.spec), "updated": time.strftime("%Y-%m-%dT%H:%M:%S"),
            "trials": {n: dataclasses.asdict(r) for n, r in self.records.items()},
        }  # fmt: skip
        atomic_write(Path(self.spec.out) / RECORD, (json.dumps(doc, indent=2) + "\n").encode())


def _cause_line(exc) -> str:
    cause = getattr(exc, "cause", None)
    text = str(cause if cause is not None else exc).strip()
    return text.splitlines()[0][:300] if text else type(cause or exc).__name__


def read_record(out) -> dict:
    return json.loads((Path(out) / RECORD).read_text())


def _earlier_attempts(out: Path) -> dict[str, list[dict]]:
    """Each trial's attempts in the sweep.json an earlier run of the command left (none if it is unreadable:
    the history is a record, never a reason not to run)."""
    try:
        trials = read_record(out)["trials"]
        return {name: [*t.get("earlier", []), *t.get("attempts", [])] for name, t in trials.items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return {}


class ProgressView:
    """Trials in flight as a table redrawn in place on a terminal (trial, attempt, node, epoch, env steps,
    success, elapsed), or a line per event where the output is a file or a pipe."""

    def __init__(self, stream, tty: bool | None = None):
        self.stream = stream
        self.tty = stream.isatty() if tty is None else tty
        self.lines = 0

    def event(self, name: str, rec: TrialRecord, ev: dict) -> None:
        if self.tty:
            return
        kind = ev["kind"]
        if kind == "start":
            text = f"started (attempt {ev['attempt'] + 1}) on {ev['hostname']} pid {ev['pid']} node {ev['node_id'][:8]}"
        elif kind == "epoch":
            text = (f"epoch {rec.epoch}/{rec.epochs} env_steps {rec.env_steps} success {rec.success_rate:.2f} "
                    f"({_hms(ev['wall_time_s'])} of training)")  # fmt: skip
        elif kind == "failed":
            text = f"FAILED: {rec.error}"
        else:
            text = kind
        self._line(f"{name}: {text}")

    def note(self, text: str) -> None:
        self._clear()
        self._line(text)

    def _line(self, text: str) -> None:
        self.stream.write(text + "\n")
        self.stream.flush()

    def _clear(self) -> None:
        if self.tty and self.lines:
            self.stream.write(f"\x1b[{self.lines}F\x1b[J")
            self.lines = 0

    def render(self, records: dict[str, TrialRecord], started: dict[str, float]) -> None:
        if not self.tty:
            return
        now = time.time()
        counts = {s: sum(r.status == s for r in records.values()) for s in ("finished", "skipped", "failed")}
        rows = [f"{'trial':<36} {'try':>3} {'node':<8} {'epoch':>9} {'env steps':>10} {'success':>7} {'elapsed':>8}"]
        for name, rec in records.items():
            if rec.status != "running":
                continue
            node = (rec.attempts[-1].get("node_id") or "")[:8] if rec.attempts else ""
            success = f"{rec.success_rate:.2f}" if rec.success_rate is not None else "-"
            steps = rec.env_steps if rec.env_steps is not None else "-"
            elapsed = _hms(now - started.get(name, now))
            rows.append(f"{name[:36]:<36} {len(rec.attempts):>3} {node:<8} {f'{rec.epoch}/{rec.epochs}':>9} "
                        f"{steps:>10} {success:>7} {elapsed:>8}")  # fmt: skip
        pending = sum(r.status == "pending" for r in records.values())
        rows.append(f"{counts['finished']} finished, {counts['skipped']} skipped, {counts['failed']} failed, "
                    f"{pending} waiting")  # fmt: skip
        self._clear()
        self.stream.write("\n".join(rows) + "\n")
        self.stream.flush()
        self.lines = len(rows)


def _hms(seconds: float) -> str:
    s = int(seconds)
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"
