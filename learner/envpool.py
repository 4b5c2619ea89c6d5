"""The env instances a run collects with: in this process, or split over worker processes.

Collection steps every instance once per control step. In one process that runs on one core while the
other idles (the policy forward is tiny); a run that has the machine to itself collects ~2x faster with the
instances in two workers. `env_workers=auto` (the default) takes one worker per core the run may use
(learner.cores); with runs side by side the cores are busy anyway: give them one thread each, which keeps
them in process. Both groups give the same episodes for the same seeds (tested), so the setting is not a
learning one.

A group is what `rollout.rollout_episodes` steps: the `EnvGroup` protocol.
"""

from __future__ import annotations

import multiprocessing as mp
import time
from collections.abc import Sequence
from typing import Protocol

import gymnasium as gym
import numpy as np

# One instance's step: (observation dict, reward, info["is_success"] or None where the env has none).
StepResult = tuple[dict[str, np.ndarray], float, bool | None]


class EnvGroup(Protocol):
    """Env instances stepped together, in this process or in workers."""

    @property
    def first(self) -> gym.Env:
        """A local instance to read spaces and goal rules from."""
        ...

    def __len__(self) -> int: ...

    def __getitem__(self, index: slice) -> EnvGroup:
        """The first k instances (`group[:k]`)."""
        ...

    def reset_batch(self, seeds: Sequence[int] | np.ndarray) -> list[dict[str, np.ndarray]]: ...

    def step_batch(self, actions: np.ndarray) -> list[StepResult]: ...

    def close(self) -> None: ...


def _step(env: gym.Env, action) -> StepResult:
    ob, r, _term, _trunc, info = env.step(np.asarray(action).astype(env.action_space.dtype))
    return ob, float(r), (bool(info["is_success"]) if "is_success" in info else None)


class LocalEnvs:
    """Instances in this process (the default)."""

    def __init__(self, envs: Sequence[gym.Env]):
        self.envs = list(envs)

    @property
    def first(self) -> gym.Env:
        return self.envs[0]

    def __len__(self) -> int:
        return len(self.envs)

    def __iter__(self):
        return iter(self.envs)

    def __getitem__(self, index: slice) -> LocalEnvs:
        return LocalEnvs(self.envs[index])

    def reset_batch(self, seeds) -> list[dict[str, np.ndarray]]:
        return [env.reset(seed=int(s))[0] for env, s in zip(self.envs, seeds, strict=True)]

    def step_batch(self, actions) -> list[StepResult]:
        return [_step(env, a) for env, a in zip(self.envs, actions, strict=True)]

    def close(self) -> None:
        for env in self.envs:
            env.close()


def _worker(conn, env_id: str, count: int) -> None:
    """Owns `count` instances; answers ("ok", result) or ("error", one line) to each command, which names
    the first len(arg) of them."""
    group = LocalEnvs([])
    try:
        from learner.envs import make_env

        group = LocalEnvs([make_env(env_id) for _ in range(count)])
        conn.send(("ok", None))
        while True:
            cmd, arg = conn.recv()
            if cmd == "close":
                break
            try:
                part = group[: len(arg)]
                conn.send(("ok", part.reset_batch(arg) if cmd == "reset" else part.step_batch(arg)))
            except Exception as exc:  # report, keep serving: the caller decides
                conn.send(("error", f"{type(exc).__name__}: {exc}"))
    except (EOFError, KeyboardInterrupt):
        pass
    except Exception as exc:
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        group.close()


class EnvWorkerError(OSError):
    """A worker process died (killed: out of memory, a signal) or failed to start: one line, exit 2 at the CLI
    (the machine's doing, not a bug of the run), never a hang on a pipe nobody writes to any more."""


class EnvPool:
    """`n` instances of `env_id` in `workers` spawned processes, contiguous blocks of them per worker."""

    def __init__(self, env_id: str, n: int, workers: int):
        from learner.envs import make_env

        if not 1 <= workers <= n:
            raise ValueError(f"env_workers={workers} needs 1 to {n} (the run's num_envs)")
        self.env_id, self.n = env_id, n
        self.first = make_env(env_id)  # for spaces and goal rules; never stepped
        sizes = [len(b) for b in np.array_split(np.arange(n), workers)]
        self.offsets = np.cumsum([0, *sizes])
        ctx = mp.get_context("spawn")  # no inherited torch threads or simulator state
        self.conns, self.procs = [], []
        try:
            for size in sizes:
                parent, child = ctx.Pipe()
                proc = ctx.Process(target=_worker, args=(child, env_id, size), daemon=True)
                proc.start()
                child.close()
                self.conns.append(parent)
                self.procs.append(proc)
            for w in range(workers):
                self._receive(w, "starting")
        except BaseException:
            self.close()
            raise
        self._active = n

    def __len__(self) -> int:
        return self._active

    def __getitem__(self, index: slice) -> EnvPool:
        k = len(range(*index.indices(self.n)))
        if index.start not in (None, 0) or index.step not in (None, 1):
            raise ValueError("an env pool hands out its first k instances only")
        view = object.__new__(EnvPool)
        view.__dict__.update(self.__dict__)
        view._active = k
        return view

    def _died(self, w: int, doing: str) -> EnvWorkerError:
        proc = self.procs[w]
        proc.join(timeout=1)
        code = proc.exitcode
        how = f"killed by signal {-code}" if code is not None and code < 0 else f"exit status {code}"
        return EnvWorkerError(f"env worker {w} ({self.env_id}) died while {doing} ({how})")

    def _receive(self, w: int, doing: str):
        conn, proc = self.conns[w], self.procs[w]
        try:
            while not conn.poll(1.0):  # a dead worker whose pipe stays open (a child holding it) must not hang us
                if not proc.is_alive():
                    raise self._died(w, doing)
            status, payload = conn.recv()
        except (EOFError, ConnectionError) as exc:
            raise self._died(w, doing) from exc
        if status != "ok":
            raise RuntimeError(f"env worker {w} ({self.env_id}) failed while {doing}: {payload}")
        return payload

    def _scatter(self, cmd: str, values) -> list:
        """Send each worker its share of the first len(self) instances, then gather in order."""
        busy = []
        for w, conn in enumerate(self.conns):
            lo, hi = self.offsets[w], min(self.offsets[w + 1], self._active)
            if hi > lo:
                try:
                    conn.send((cmd, list(values[lo:hi])))
                except OSError as exc:  # BrokenPipeError: the worker is gone
                    raise self._died(w, cmd) from exc
                busy.append(w)
        return [item for w in busy for item in self._receive(w, cmd)]

    def reset_batch(self, seeds) -> list[dict[str, np.ndarray]]:
        return self._scatter("reset", seeds)

    def step_batch(self, actions) -> list[StepResult]:
        return self._scatter("step", np.asarray(actions))

    def close(self) -> None:
        for conn in getattr(self, "conns", []):
            try:
                conn.send(("close", None))
            except OSError:
                pass
        for proc in getattr(self, "procs", []):
            proc.join(timeout=5)
            if proc.is_alive():
                proc.terminate()
        for conn in getattr(self, "conns", []):
            conn.close()
        self.conns, self.procs = [], []
        if getattr(self, "first", None) is not None:
            self.first.close()
            self.first = None


class AdaptiveEnvs:
    """The same instances twice, in this process and in workers: each batch of episodes runs on the side whose
    batches took less env time lately (the sum of its reset and step calls, per instance). Every `reprobe`
    batches one batch runs in process and the next in the workers, and the faster side takes the batches
    until the next probe. An episode depends only on its reset seed (the pool's episodes are the local ones,
    tested), so where a batch ran never changes what it holds. Under another process's load the workers'
    lock-step pipes can be slower than stepping in process; on an idle machine they are ~2x faster."""

    def __init__(self, local: LocalEnvs, pool: EnvPool, reprobe: int = 20):
        self.local, self.pool, self.reprobe = local, pool, reprobe
        self.batches, self.best = 0, pool
        self.chose: dict[str, int] = {"local": 0, "pool": 0}  # batches run on each side (for reports)
        self._group, self._spent, self._k = pool, 0.0, 0
        self._probe: dict[int, float] = {}

    @property
    def first(self) -> gym.Env:
        return self.local.first

    def __len__(self) -> int:
        return len(self.local)

    def __getitem__(self, index: slice) -> _AdaptiveView:
        return _AdaptiveView(self, len(range(*index.indices(len(self.local)))))

    def _start(self, k: int) -> EnvGroup:
        if self._k:  # the batch before this one is over: its env time per instance
            per = self._spent / self._k
            if self.batches % self.reprobe in (1, 2):
                self._probe[id(self._group)] = per
                if len(self._probe) == 2:
                    self.best = min((self.local, self.pool), key=lambda g: self._probe[id(g)])
                    self._probe = {}
        phase = self.batches % self.reprobe
        self._group = self.local if phase == 0 else self.pool if phase == 1 else self.best
        self.chose["local" if self._group is self.local else "pool"] += 1
        self.batches += 1
        self._spent, self._k = 0.0, k
        return self._group

    def _timed(self, fn, *args):
        t0 = time.perf_counter()
        try:
            return fn(*args)
        finally:
            self._spent += time.perf_counter() - t0

    def reset_batch(self, seeds) -> list[dict[str, np.ndarray]]:
        return self[: len(seeds)].reset_batch(seeds)

    def step_batch(self, actions) -> list[StepResult]:
        return self[: len(actions)].step_batch(actions)

    def close(self) -> None:
        self.pool.close()
        self.local.close()


class _AdaptiveView:
    """The first k instances of an AdaptiveEnvs: a batch starts at its reset."""

    def __init__(self, parent: AdaptiveEnvs, k: int):
        self.parent, self.k = parent, k

    @property
    def first(self) -> gym.Env:
        return self.parent.first

    def __len__(self) -> int:
        return self.k

    def __getitem__(self, index: slice) -> _AdaptiveView:
        return _AdaptiveView(self.parent, len(range(*index.indices(self.k))))

    def reset_batch(self, seeds) -> list[dict[str, np.ndarray]]:
        group = self.parent._start(len(seeds))
        return self.parent._timed(group[: self.k].reset_batch, seeds)

    def step_batch(self, actions) -> list[StepResult]:
        return self.parent._timed(self.parent._group[: self.k].step_batch, actions)

    def close(self) -> None:
        self.parent.close()


def make_env_group(env_id: str, n: int, workers: int = 0, adaptive: bool = False) -> EnvGroup:
    """`n` instances, in this process (workers=0) or in `workers` processes; `adaptive`: in both, each batch
    where batches ran faster lately (AdaptiveEnvs)."""
    from learner.envs import make_env

    if not workers:
        return LocalEnvs([make_env(env_id) for _ in range(n)])
    pool = EnvPool(env_id, n, workers)
    if not adaptive:
        return pool
    try:
        return AdaptiveEnvs(LocalEnvs([make_env(env_id) for _ in range(n)]), pool)
    except BaseException:
        pool.close()
        raise
