"""The training loop of Goal-SAGAIL and its baselines, in the order of the paper's Algorithm 1.

    for epoch:                                     delta, expert share from their schedules
      for cycle (50):
        collect 40 episodes with exploration       (pi + N(0, 0.2), random action w.p. 0.3)
        route each episode to R_E or R_B           (Goal-SAGAIL's selection rule; others: all to R_B)
        update the obs/goal normalisers
        train D on R_E vs R_B (40 x 512)           (Goal-GAIL / Goal-SAGAIL)
        update the policy with HER (40 x 5120)     (reward (1 - delta) r + delta D; BC for DDPGfD)
        soft-update the target networks
      evaluate (100 episodes, no noise), log a metrics row, checkpoint

`train(config)` is the entry point; `sagail train` is a thin layer over it. The four algorithms differ
only in where demos go and which terms are on, so they share this one loop:
  ddpg-her     R_B only.
  ddpgfd-her   demos in R_E; a share of each batch from R_E with a Q-filtered BC loss; or
               ddpgfd_mode="preload": demos only pre-loaded into R_B (the authors' baseline).
  goal-gail    demos in R_E (fixed); D(s, g, a) trained R_E vs R_B; GAIL reward; batch share from R_E.
  goal-sagail  goal-gail + successful episodes routed into R_E by the selection rule; R_E FIFO-capped.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from learner.buffer import EpisodeBuffer
from learner.config import Algo, TrainConfig
from learner.cores import PhaseThreads, resolve_device, resolve_env_workers
from learner.ddpg import DDPG, DDPGParams
from learner.demos import load_demo_dir, validate_demos
from learner.discriminator import Discriminator, gail_reward
from learner.envpool import make_env_group
from learner.envs import C_COMB_DEFAULT, env_info
from learner.her import concat, future_p, gather, her_indices, sample_her
from learner.plots import plot_learning_curve
from learner.rollout import EpisodeBatch, concat_batches, seeded_batches
from learner.runs import (
    CHECKPOINT,
    CONFIG,
    FORMAT,
    METRICS,
    PHASE_COLUMNS,
    ROUTE_COLUMNS,
    SNAPSHOTS,
    CheckpointError,
    metrics_csv,
    read_checkpoint,
    save_state,
    write_record,
)
from learner.schedules import Schedule, expert_fraction
from learner.selection import Route, select_for_expert
from shadowhand_env.files import FolderLock

# what a resumed run takes from the caller; every other setting comes from its checkpoint. `demos` is not
# compared: the checkpoint holds the demos, and the same folder may be named by another path
RESUME_MAY_CHANGE = frozenset({"epochs", "torch_threads", "env_workers", "phase_threads", "progress", "out", "demos"})
_STAT_COLUMNS = {
    "critic_loss": "train/critic_loss", "actor_loss": "train/actor_loss", "q_mean": "train/q_mean",
    "bc_loss": "train/bc_loss", "q_filter_pass": "train/q_filter_pass", "disc_loss": "disc/loss",
    "disc_expert_acc": "disc/expert_acc", "disc_agent_acc": "disc/agent_acc",
}  # fmt: skip


@dataclass
class TrainResult:
    run_dir: Path
    metrics: list[dict]

    @property
    def final_success(self) -> float:
        return float(self.metrics[-1]["success_rate"]) if self.metrics else float("nan")


def train(
    config: TrainConfig, demos=None, resume: bool = False, stop_after_epoch: int | None = None, explicit=(),
    on_epoch: Callable[[dict], None] | None = None,
):  # fmt: skip
    """Run (or resume) a training run into config.out; `demos` may be a list of Episodes instead of
    config.demos (a folder). `stop_after_epoch` ends the call early, as an interruption would. On resume
    the saved settings win; `explicit` names the fields the caller set on purpose (the command line's
    --set, --seed), and one of those that differs from the saved run is refused rather than ignored.
    `on_epoch(row)` sees each metrics row once its epoch is stored (checkpoint and metrics.csv written), so a
    caller that reports progress (`sagail sweep`) never shows an epoch a restart would lose."""
    return Trainer(config, demos=demos, resume=resume, explicit=explicit).run(stop_after_epoch, on_epoch)


def check_resumable(run_dir, given: TrainConfig, saved: TrainConfig, explicit=()) -> None:
    """Refuse to continue `saved` (a run folder's settings) with `given` where a field the caller set on
    purpose differs: the trainer on resume, and `sagail sweep` before it starts anything."""
    for name in ("algo", "env_id", *sorted(set(explicit) - RESUME_MAY_CHANGE)):
        if getattr(given, name) != getattr(saved, name):
            raise ValueError(
                f"cannot resume {run_dir}: it was trained with {name}={getattr(saved, name)!r}, "
                f"not {getattr(given, name)!r} (a resumed run keeps its settings; start a new --out)"
            )


def _cpu_has_bf16() -> bool:
    """AVX512-BF16 or AMX; torch only has private probes for it, so assume yes where they are missing."""
    probes = [getattr(torch.cpu, n, None) for n in ("_is_avx512_bf16_supported", "_is_amx_tile_supported")]
    found = [p() for p in probes if p is not None]
    return any(found) or not found


class Trainer:
    def __init__(self, config: TrainConfig, demos=None, resume: bool = False, explicit=()):
        self.run_dir = Path(config.out)
        self.state = None
        if resume:
            self.state = read_checkpoint(self.run_dir)
            config = self._resumed_config(config, self.state["config"], explicit)
        elif (self.run_dir / CHECKPOINT).exists() or (self.run_dir / METRICS).exists():
            raise ValueError(f"{self.run_dir} already holds a run; pass --resume or choose another --out")
        cfg = self.cfg = config.validate()
        if cfg.torch_threads:
            torch.set_num_threads(cfg.torch_threads)
        device = self.device = resolve_device(cfg.device)
        if cfg.precision == "bf16" and device == "cpu" and not _cpu_has_bf16():
            print("warning: precision=bf16 on a CPU without AMX or AVX512-BF16 runs several times slower than fp32 "
                  "(14x on an AVX2 EPYC: benchmarks/precision.py)", file=sys.stderr)  # fmt: skip
        torch.manual_seed(cfg.seed)
        self.rng = np.random.default_rng(cfg.seed)

        # how the run uses the machine (never what it computes): env worker processes, threads per phase
        self.env_workers = resolve_env_workers(cfg.env_workers, cfg.num_envs, cfg.env_id, cfg.torch_threads)
        adaptive = cfg.phase_threads == "auto" and cfg.precision == "fp32" and device == "cpu"
        self.threads = PhaseThreads(torch.get_num_threads(), adaptive)
        self.envs = make_env_group(cfg.env_id, cfg.num_envs, self.env_workers, adaptive=cfg.phase_threads == "auto")
        try:
            self._setup(cfg, demos, device)
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        self.envs.close()

    def _setup(self, cfg: TrainConfig, demos, device: str) -> None:
        info = self.info = env_info(self.envs.first, cfg.env_id)
        self.family = info.family
        self.c_comb = cfg.c_comb if cfg.c_comb is not None else C_COMB_DEFAULT[self.family.kind]
        self.p_future = future_p(cfg.replay_k)
        algo = cfg.algorithm
        self.gail = algo.gail
        self.preload = algo is Algo.DDPGFD_HER and cfg.ddpgfd_mode == "preload"

        # the run's resolved settings (what config.json and the checkpoint store) go into a copy of the
        # frozen config
        resolved: dict = {}
        if self.state is None:
            demo_eps, resolved["demos"] = self._demos(demos) if algo.imitation else ([], cfg.demos)
            n_demos = len(demo_eps)
            resolved["extra"] = {**cfg.extra, "n_demos": n_demos}
            if cfg.anneal_epochs is None:
                resolved["anneal_epochs"] = cfg.epochs
        else:
            demo_eps, n_demos = [], int(cfg.extra.get("n_demos", 0))
        demo_len = max([len(e) for e in demo_eps], default=0)
        expert_horizon = int(cfg.extra.get("expert_horizon", max(info.horizon, demo_len)))
        resolved["extra"] = {**resolved.get("extra", cfg.extra), "expert_horizon": expert_horizon}
        cfg = self.cfg = dataclasses.replace(cfg, **resolved)

        dims = (info.obs_dim, info.goal_dim, info.act_dim)
        rb_horizon = expert_horizon if self.preload else info.horizon
        self.R_B = EpisodeBuffer(max(1, cfg.buffer_size // info.horizon), rb_horizon, *dims)
        self.R_E = None
        if algo.imitation and not self.preload:
            cap = n_demos
            if algo.self_adaptive:
                cap = cfg.expert_cap or cfg.expert_cap_factor * n_demos
            self.R_E = EpisodeBuffer(max(1, cap), expert_horizon, *dims)

        delta_max = max(cfg.delta_start, cfg.delta_end) if self.gail else 0.0
        q_hi = delta_max / (1.0 - cfg.gamma) if cfg.q_clip == "auto" else 0.0
        bc = algo is Algo.DDPGFD_HER and cfg.ddpgfd_mode == "bc"
        params = DDPGParams.from_config(cfg, q_hi=q_hi, bc_loss=bc)
        self.agent = DDPG(*dims, info.max_u, params, device)
        self.disc = (
            Discriminator(*dims, info.max_u, cfg.hidden, cfg.layers, cfg.lr_disc, device, cfg.precision)
            if self.gail else None
        )  # fmt: skip
        anneal = cfg.anneal_epochs or cfg.epochs
        self.delta_schedule = Schedule(cfg.delta_schedule, cfg.delta_start, cfg.delta_end, anneal)
        self.fraction_schedule = Schedule(
            cfg.expert_fraction_schedule, cfg.expert_fraction_start, cfg.expert_fraction_end, anneal
        )

        self.epoch, self.env_steps, self.last_success, self.wall_time = 0, 0, 0.0, 0.0
        self.metrics: list[dict] = []
        if self.state is not None:
            self._restore(self.state)
        else:
            self._add_demos(demo_eps)

    # -- setup ---------------------------------------------------------------------------------------
    def _resumed_config(self, given: TrainConfig, saved: dict, explicit=()) -> TrainConfig:
        cfg = TrainConfig.from_dict(saved)
        check_resumable(self.run_dir, given, cfg, explicit)
        return dataclasses.replace(
            cfg, epochs=max(given.epochs, 1), progress=given.progress,
            torch_threads=given.torch_threads or cfg.torch_threads, env_workers=given.env_workers,
            phase_threads=given.phase_threads,
        )  # fmt: skip

    def _demos(self, demos) -> tuple[list, str | None]:
        """The validated demos, and the run's `demos` setting (a note when they were passed in memory)."""
        cfg, setting = self.cfg, self.cfg.demos
        if demos is None:
            if not cfg.demos:
                raise ValueError(f"{cfg.algo} learns from demonstrations: pass --demos DIR")
            demos = load_demo_dir(cfg.demos)
            where = cfg.demos
        else:
            demos = list(demos)
            where = "the given demo list"
            if not cfg.demos:
                setting = f"<{len(demos)} episodes passed in memory>"
        if not demos:
            raise ValueError(f"{cfg.algo} learns from demonstrations, but {where} holds no episodes")
        info = env_info(self.envs.first, cfg.env_id)
        validate_demos(demos, cfg.env_id, info.obs_dim, info.goal_dim, info.act_dim)
        return demos, setting

    def _add_demos(self, demo_eps) -> None:
        if not demo_eps:
            return
        target = self.R_B if self.preload else self.R_E
        target.add_episode_list(demo_eps)
        # normalise with the demos' statistics from the start (HER-sampled, like every later update)
        n = sum(len(e) for e in demo_eps)
        self._update_normalizers(target, n)

    # -- Algorithm 1 ---------------------------------------------------------------------------------
    def run(self, stop_after_epoch: int | None = None, on_epoch: Callable[[dict], None] | None = None) -> TrainResult:
        cfg = self.cfg
        try:
            lock = FolderLock(self.run_dir).acquire()  # one trainer per run folder
        except BaseException:
            self.close()
            raise
        session_start, session_epochs = time.perf_counter(), 0
        try:
            write_record(self.run_dir, CONFIG, cfg.to_json() + "\n")
            while self.epoch < cfg.epochs:
                t0 = time.perf_counter()
                row = self._epoch(session_start, session_epochs)
                self.wall_time += time.perf_counter() - t0
                row["wall_time_s"], row["epoch_time_s"] = (
                    round(self.wall_time, 3),
                    round(time.perf_counter() - t0, 3),
                )
                self.metrics.append(row)
                self.epoch += 1
                session_epochs += 1
                self._save()
                self._log_epoch(row)
                if on_epoch is not None:
                    on_epoch(dict(row))
                if stop_after_epoch is not None and self.epoch >= stop_after_epoch:
                    break
        finally:
            torch.set_num_threads(self.threads.most)  # a phase may have left its own count
            self.close()
            lock.release()
        return TrainResult(self.run_dir, self.metrics)

    def _epoch(self, session_start: float, session_epochs: int) -> dict:
        cfg, epoch = self.cfg, self.epoch
        # schedules: delta_GAIL and the expert share of the policy batch, once per epoch
        delta = self.delta_schedule.value(epoch, self.last_success) if self.gail else 0.0
        uses_expert = self.R_E is not None
        fraction = self.fraction_schedule.value(epoch, self.last_success) if uses_expert else 0.0
        routes = np.zeros(len(Route), np.int64)
        stats: dict[str, list[float]] = {}
        train_success, used_fractions = [], []
        clock = _PhaseClock()
        for cycle in range(cfg.n_cycles):
            # 1. collect episodes_per_cycle episodes with the exploring policy
            with clock("time_collect_s"):
                batch = self._collect(cfg.episodes_per_cycle, explore=True)
            self.env_steps += batch.n * self.info.horizon
            train_success.append(batch.successes[:, -1])
            with clock("time_store_s"):
                # 2. route each episode to R_E or R_B
                to_expert = self._route(batch, routes)
                self._store(batch, to_expert)
                # 3. normalisers from HER samples of the new episodes
                self._update_normalizers(batch, batch.n * self.info.horizon)
            # 4. discriminator: R_E (expert) vs R_B (agent) transitions, both HER-relabelled
            if self.gail and len(self.R_B) and len(self.R_E):
                with clock("time_disc_s"):
                    for threads in self.threads.plan("disc", cfg.disc_batches):
                        with self.threads.call("disc", threads):
                            half = max(1, cfg.disc_batch_size // 2)
                            expert = sample_her(self.R_E, half, self.rng, self.family.reward, self.p_future)
                            agent = sample_her(self.R_B, half, self.rng, self.family.reward, self.p_future)
                            _push(stats, self.disc.update(expert, agent, self.agent.o_norm, self.agent.g_norm))
            # 5. policy updates with HER on R_B u R_E
            frac_eff = self._expert_fraction(fraction)
            used_fractions.append(frac_eff)
            with clock("time_policy_s"):
                for threads in self.threads.plan("policy", cfg.n_batches):
                    with self.threads.call("policy", threads):
                        _push(stats, self._policy_update(delta, frac_eff))
                    if cfg.target_update == "batch":
                        self.agent.update_targets()
                # 6. target networks
                if cfg.target_update == "cycle":
                    self.agent.update_targets()
            self._progress(cycle, session_start, session_epochs)
        # 7. evaluate the deterministic policy
        with clock("time_eval_s"):
            success, mean_return = self.evaluate(cfg.n_test_episodes)
        self.last_success = success
        row = {
            "epoch": epoch + 1, "env_steps": self.env_steps, "success_rate": success,
            "mean_return": mean_return, "train_success_rate": float(np.mean(np.concatenate(train_success))),
            "gail_weight": delta, "expert_batch_fraction": float(np.mean(used_fractions)),
            "expert_buffer_episodes": len(self.R_E) if self.R_E is not None else 0,
            "agent_buffer_episodes": len(self.R_B),
        }  # fmt: skip
        row.update({col: int(c) for col, c in zip(ROUTE_COLUMNS, routes, strict=True)})
        for col, key in _STAT_COLUMNS.items():
            row[col] = float(np.mean(stats[key])) if key in stats else ""
        row.update({col: round(clock.seconds.get(col, 0.0), 3) for col in PHASE_COLUMNS})
        return row

    def _collect(self, n_episodes: int, explore: bool) -> EpisodeBatch:
        cfg = self.cfg
        if explore:
            policy = lambda o, ag, g: self.agent.act(o, g, self.rng, cfg.noise_eps, cfg.random_eps)  # noqa: E731
        else:
            policy = lambda o, ag, g: self.agent.act(o, g)  # noqa: E731
        batches = seeded_batches(self.envs, self.info.horizon, policy, self.rng, n_episodes, self.family.success)
        return concat_batches([batch for batch, _ in batches])

    def _route(self, batch: EpisodeBatch, routes: np.ndarray) -> np.ndarray:
        """Goal-SAGAIL's self-adaptive expert buffer: which new episodes join R_E (others: R_B)."""
        if not self.cfg.algorithm.self_adaptive:
            return np.zeros(batch.n, bool)
        n = len(self.R_E)
        gp = np.stack([batch.ag[:, 0], batch.g[:, 0]], axis=1)
        sel = select_for_expert(
            gp, batch.returns, batch.successes.any(axis=1), batch.successes[:, -1],
            self.R_E.goal_pair[:n], self.R_E.returns[:n], self.family.distance, self.c_comb,
            self.cfg.require_final_success, self.cfg.trivial_return,
        )  # fmt: skip
        routes += np.bincount(sel.route, minlength=len(Route))
        return sel.to_expert

    def _store(self, batch: EpisodeBatch, to_expert: np.ndarray) -> None:
        for buffer, keep in ((self.R_E, to_expert), (self.R_B, ~to_expert)):
            if keep.any():
                buffer.add(batch.obs[keep], batch.ag[keep], batch.g[keep], batch.u[keep], batch.returns[keep])

    def _update_normalizers(self, source: EpisodeBuffer | EpisodeBatch, n_samples: int) -> None:
        lengths = getattr(source, "lengths", None)
        lengths = lengths[: len(source)] if lengths is not None else np.full(source.n, self.info.horizon)
        idx = her_indices(self.rng, lengths, n_samples, self.p_future)
        tr = gather(source, idx, self.family.reward)
        self.agent.o_norm.update(tr.o)
        self.agent.g_norm.update(tr.g)

    def _expert_fraction(self, scheduled: float) -> float:
        return expert_fraction(
            scheduled, self.cfg.expert_fraction_start, self.cfg.expert_fraction_floor,
            0 if self.R_E is None else self.R_E.n_transitions, self.R_B.n_transitions,
        )  # fmt: skip

    def _policy_update(self, delta: float, fraction: float) -> dict:
        cfg, B = self.cfg, self.cfg.batch_size
        n_e = int(round(fraction * B)) if self.R_E is not None and len(self.R_E) else 0
        if len(self.R_B) == 0:
            n_e = B
        parts = []
        if n_e:
            parts.append(sample_her(self.R_E, n_e, self.rng, self.family.reward, self.p_future))
        if B - n_e:
            parts.append(sample_her(self.R_B, B - n_e, self.rng, self.family.reward, self.p_future))
        batch = concat(parts)
        is_demo = np.arange(B) < n_e
        reward = batch.r
        if self.gail and delta > 0:  # r = (1 - delta) r_env + delta D(s, g, a)  (paper's reward mix)
            d = self.disc.prob_expert(batch, self.agent.o_norm, self.agent.g_norm)
            reward = gail_reward(batch.r, d, delta, cfg.gail_mix).astype(np.float32)
        return self.agent.update(batch, reward, is_demo)

    def evaluate(self, n_episodes: int) -> tuple[float, float]:
        batch = self._collect(n_episodes, explore=False)
        return float(np.mean(batch.successes[:, -1])), float(np.mean(batch.returns))

    # -- persistence ---------------------------------------------------------------------------------
    def _save(self) -> None:
        state = {
            "format": FORMAT, "config": self.cfg.to_dict(), "epoch": self.epoch, "env_steps": self.env_steps,
            "last_success": self.last_success, "wall_time": self.wall_time, "metrics": self.metrics,
            "rng": self.rng.bit_generator.state, "torch_rng": torch.get_rng_state(),
            "agent": self.agent.state_dict(), "disc": self.disc.state_dict() if self.disc else None,
            "R_B": self.R_B.state_dict(), "R_E": self.R_E.state_dict() if self.R_E is not None else None,
        }  # fmt: skip
        save_state(state, self.run_dir / CHECKPOINT)
        (self.run_dir / SNAPSHOTS).mkdir(exist_ok=True)
        snap = {"format": FORMAT, "config": self.cfg.to_dict(), "epoch": self.epoch,
                "success_rate": self.last_success, "agent": self.agent.policy_state_dict()}  # fmt: skip
        save_state(snap, self.run_dir / SNAPSHOTS / f"epoch-{self.epoch:04d}.pt")
        write_record(self.run_dir, METRICS, metrics_csv(self.metrics))
        try:
            plot_learning_curve(self.metrics, self.run_dir / "learning_curve.png", self.cfg.algo)
        except Exception as exc:  # a plot must never kill a run
            print(f"warning: could not draw the learning curve: {exc}", file=sys.stderr)

    def _restore(self, state: dict) -> None:
        try:
            self.epoch, self.env_steps = int(state["epoch"]), int(state["env_steps"])
            self.last_success, self.wall_time = float(state["last_success"]), float(state["wall_time"])
            self.metrics = [dict(r) for r in state["metrics"]]
            self.rng.bit_generator.state = state["rng"]
            torch.set_rng_state(state["torch_rng"])
            self.agent.load_state_dict(state["agent"])
            if self.disc is not None:
                self.disc.load_state_dict(state["disc"])
            self.R_B.load_state_dict(state["R_B"])
            if self.R_E is not None:
                self.R_E.load_state_dict(state["R_E"])
        except (KeyError, TypeError, ValueError, RuntimeError) as exc:
            raise CheckpointError(f"cannot resume from {self.run_dir / CHECKPOINT}: {exc}") from exc

    # -- output --------------------------------------------------------------------------------------
    def _progress(self, cycle: int, session_start: float, session_epochs: int) -> None:
        if not self.cfg.progress or not sys.stderr.isatty():
            return
        cfg = self.cfg
        done = session_epochs * cfg.n_cycles + cycle + 1
        left = (cfg.epochs - self.epoch - 1) * cfg.n_cycles + (cfg.n_cycles - cycle - 1)
        eta = (time.perf_counter() - session_start) / done * left
        sys.stderr.write(
            f"\r{cfg.algo} epoch {self.epoch + 1}/{cfg.epochs} cycle {cycle + 1}/{cfg.n_cycles} "
            f"success {self.last_success:.2f} ETA {_hms(eta)}   "
        )
        sys.stderr.flush()

    def _log_epoch(self, row: dict) -> None:
        if not self.cfg.progress:
            return
        lead = "\r" if sys.stderr.isatty() else ""
        print(
            f"{lead}{self.cfg.algo} epoch {row['epoch']}/{self.cfg.epochs} steps {row['env_steps']} "
            f"success {row['success_rate']:.2f} return {row['mean_return']:.1f} "
            f"R_E {row['expert_buffer_episodes']} ({row['wall_time_s']:.0f}s)",
            file=sys.stderr,
        )


class _PhaseClock:
    """Accumulates wall time per named phase: `with clock("time_policy_s"): ...`."""

    def __init__(self):
        self.seconds: dict[str, float] = {}
        self._name, self._t0 = "", 0.0

    def __call__(self, name: str) -> _PhaseClock:
        self._name = name
        return self

    def __enter__(self) -> None:
        self._t0 = time.perf_counter()

    def __exit__(self, *exc) -> None:
        self.seconds[self._name] = self.seconds.get(self._name, 0.0) + time.perf_counter() - self._t0


def _push(stats: dict, values: dict) -> None:
    for k, v in values.items():
        stats.setdefault(k, []).append(v)


def _hms(seconds: float) -> str:
    s = int(seconds)
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"
