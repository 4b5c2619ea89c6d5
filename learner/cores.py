"""Which cores a run may use, and how many threads each of its phases gets.

    setting                 resolved to
    ----------------------  -------------------------------------------------------------------------------
    env_workers = "auto"    min(num_envs, cores the run may use); 0 (in this process) where that is 1 core,
                            and for the learner's own toy envs (a numpy step is cheaper than a worker's pipe)
    env_workers = N         N worker processes (0: in this process)
    phase_threads = "auto"  each timed phase (discriminator updates, policy updates) probes 1 thread against
                            all the run's threads on its first block and every `reprobe` blocks after, and
                            runs the rest at the faster count; fp32 on the CPU only (bf16 and cuda: "fixed")
    phase_threads = "fixed" every phase at the run's threads
    device = "auto"         "cuda" where torch sees a GPU, else "cpu" (the networks and their optimisers live
                            there; batches are sampled and normalised in numpy and moved per update)

"The cores the run may use" are `torch_threads` where it is set, else the process's CPU affinity.

Why per phase: on a 2-core machine shared with another busy process, a 2-thread OpenMP update waits at every
barrier for the thread the scheduler parked, and a policy update at batch 5,120 took 2.6 s at 2 threads
against 0.47 s at 1 (benchmarks/phase_threads.py; the issue saw the discriminator go from 11 to 160 ms the same way).
The thread count does not change the numbers (fp32: the same weights at 1 and 2 threads, tested), so the
choice is free to follow the machine's load; episodes are the same in workers and in process (tested).
"""

from __future__ import annotations

import contextlib
import os
import statistics
import time
from collections.abc import Iterator

import torch


def usable_cores(torch_threads: int | None = None) -> int:
    """The cores a run may use: its `torch_threads`, else the CPUs this process may run on."""
    if torch_threads:
        return int(torch_threads)
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not Linux
        return os.cpu_count() or 1


def resolve_device(setting: str) -> str:
    """`device`: "auto" is CUDA where torch sees a GPU, else the CPU; "cuda" without one is refused."""
    cuda = torch.cuda.is_available()
    if setting == "auto":
        return "cuda" if cuda else "cpu"
    if setting == "cuda" and not cuda:
        raise ValueError("device=cuda but torch sees no CUDA device; use device=cpu or auto")
    return setting


def resolve_env_workers(setting: int | str, num_envs: int, env_id: str, torch_threads: int | None = None) -> int:
    """The worker-process count `env_workers` means for this run (0: collect in this process)."""
    if setting != "auto":
        return int(setting)
    from learner.toy_env import TOY_ENV_IDS  # cheaper stepped in process than over a pipe

    if env_id in TOY_ENV_IDS:
        return 0
    workers = min(num_envs, usable_cores(torch_threads))
    return workers if workers > 1 else 0


class PhaseThreads:
    """Per named phase, the thread count its calls run at: `for n in chooser.plan(phase, calls)` then
    `with chooser.call(phase, n): ...` around each call. With one candidate it only sets the count."""

    def __init__(self, most: int, adaptive: bool = True, reprobe: int = 10, probe_calls: int = 2):
        self.most = max(1, int(most))
        self.candidates = sorted({1, self.most}) if adaptive else [self.most]
        self.reprobe, self.probe_calls = reprobe, probe_calls
        self.best: dict[str, int] = {}
        self.blocks: dict[str, int] = {}
        self._probe: dict[str, dict[int, list[float]]] = {}

    def plan(self, phase: str, calls: int) -> list[int | None]:
        """Thread counts for a block of `calls` calls; None: the best count once the block's probe is done."""
        block = self.blocks.get(phase, 0)
        self.blocks[phase] = block + 1
        probes = [c for c in self.candidates for _ in range(self.probe_calls)]
        if len(self.candidates) == 1 or block % self.reprobe or calls < len(probes) + 1:
            return [self.best.get(phase, self.most)] * calls
        self._probe[phase] = {c: [] for c in self.candidates}
        return [*probes, *[None] * (calls - len(probes))]

    @contextlib.contextmanager
    def call(self, phase: str, threads: int | None) -> Iterator[None]:
        probe = self._probe.get(phase)
        if threads is None:
            if probe:  # the probe just ended: keep the count whose calls were faster
                self.best[phase] = min(probe, key=lambda c: (statistics.median(probe[c]), -c))
                self._probe.pop(phase)
            threads = self.best.get(phase, self.most)
        if torch.get_num_threads() != threads:
            torch.set_num_threads(threads)
        t0 = time.perf_counter()
        try:
            yield
        finally:
            if probe is not None and threads in probe and phase in self._probe:
                probe[threads].append(time.perf_counter() - t0)
