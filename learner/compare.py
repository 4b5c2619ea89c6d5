"""Comparing runs: success against env steps, mean and spread over seeds, one line per configuration.

Runs are grouped by env id, algorithm and whatever else of their config.json differs between runs of that
algorithm (a Goal-SAGAIL run with `trivial_return=-2` is its own line, labelled so, not a third seed of the
default), leaving out what does not change the learning: the seed, folder, thread count, the epoch budget,
and, for DDPG+HER, which anneals nothing and reads no demos, the cycles an epoch (its logging interval;
annealing runs read their schedules per epoch, so for them it is a setting) and every demo-side setting.
The seeds of a group are put on one env-step grid (np.interp): every step any of them logged, over the span
all of them cover, so seeds logged at different intervals still line up and no seed's curve is carried past
its last evaluation.
"""

from __future__ import annotations

import csv
import io
import os
from collections import defaultdict
from pathlib import Path

import numpy as np

from learner.plots import save_figure, steps_axis
from learner.runs import read_config, read_metrics
from shadowhand_env.files import atomic_write

# config fields that say how a run was run, not what it learns; compared runs may differ in them freely
RUN_ONLY = frozenset({
    "out", "seed", "epochs", "preset", "torch_threads", "env_workers", "phase_threads", "progress", "device", "extra",
})  # fmt: skip
SCHEDULE_ONLY = frozenset({"n_cycles", "anneal_epochs"})  # for a run that anneals nothing: when it evaluates
# what only the demo-using methods read (demos, R_E, D, the BC term, δ and the expert share)
DEMO_ONLY = frozenset({
    "demos", "disc_batches", "disc_batch_size", "lr_disc", "ddpgfd_mode", "prm_loss_weight", "aux_loss_weight",
    "gail_mix", "delta_schedule", "delta_start", "delta_end", "expert_fraction_schedule", "expert_fraction_start",
    "expert_fraction_end", "expert_fraction_floor", "c_comb", "expert_cap_factor", "expert_cap",
    "require_final_success", "trivial_return",
})  # fmt: skip


def variant_settings(configs: list) -> list[str]:
    """Each run's "(k=v, ...)": the settings in which runs of its env and algorithm differ ("" when none)."""
    dicts = [c.to_dict() for c in configs]
    out = []
    for c, d in zip(configs, dicts, strict=True):
        same = [e for e, o in zip(dicts, configs, strict=True) if (o.env_id, o.algo) == (c.env_id, c.algo)]
        ignore = RUN_ONLY | (frozenset() if c.algorithm.imitation else SCHEDULE_ONLY | DEMO_ONLY)
        differ = sorted(k for k in d if k not in ignore and any(e[k] != d[k] for e in same))
        out.append(f"({', '.join(f'{k}={d[k]}' for k in differ)})" if differ else "")
    return out


def variant_labels(configs: list) -> list[str]:
    """Each run's line label: its algorithm plus the settings in which runs of that algorithm differ."""
    return [f"{c.algo} {v}".strip() for c, v in zip(configs, variant_settings(configs), strict=True)]


DISPLAY_NAMES = {"ddpg-her": "DDPG+HER", "ddpgfd-her": "DDPGfD+HER", "goal-gail": "Goal-GAIL",
                 "goal-sagail": "Goal-SAGAIL"}  # fmt: skip


def line_names(configs: list) -> list[str]:
    """`variant_labels` as the tables print them: "Goal-SAGAIL (trivial_return=-4.0)"."""
    return [f"{DISPLAY_NAMES.get(c.algo, c.algo)} {v}".strip()
            for c, v in zip(configs, variant_settings(configs), strict=True)]  # fmt: skip


def running_mean(y: np.ndarray, k: int) -> np.ndarray:
    """Mean of the last k values at each point (fewer at the start): a few-episode evaluation's noise spread
    over k of them, nothing shifted forward in time."""
    if k <= 1:
        return y
    c = np.cumsum(np.concatenate([[0.0], y]))
    i = np.arange(1, len(y) + 1)
    lo = np.maximum(0, i - k)
    return (c[i] - c[lo]) / (i - lo)


def load_groups(run_dirs, smooth: int = 1) -> dict[tuple[str, str], list[tuple[int, np.ndarray, np.ndarray]]]:
    """(env id, line label) -> [(seed, env steps, success, wall time)] over the given run folders; with
    `smooth` > 1 each run's success is its running mean over that many evaluations."""
    groups, seen = defaultdict(list), {}
    configs = [read_config(d) for d in run_dirs]
    for d, cfg, label in zip(run_dirs, configs, variant_labels(configs), strict=True):
        if not (Path(d) / "metrics.csv").exists():
            raise FileNotFoundError(f"{d} has no metrics.csv (has it finished an epoch?)")
        rows = read_metrics(d)
        if not rows:
            raise ValueError(f"{d}/metrics.csv has no epochs yet")
        steps = np.array([float(r["env_steps"]) for r in rows])
        success = running_mean(np.array([float(r["success_rate"]) for r in rows]), smooth)
        wall = float(rows[-1].get("wall_time_s") or "nan")
        first = seen.setdefault((cfg.env_id, label, cfg.seed), d)
        if first is not d:  # a record and its live folder, say: one seed counted twice would halve the spread
            if os.path.realpath(d) == os.path.realpath(first):
                raise ValueError(f"run {d} is named twice (also as {first}); name each run once")
            raise ValueError(f"{d} and {first} are both {label} seed {cfg.seed} on {cfg.env_id}; give one of them")
        groups[(cfg.env_id, label)].append((cfg.seed, steps, success, wall))
    return dict(groups)


def common_grid(step_arrays) -> np.ndarray:
    """The union of the runs' logged steps within [latest first step, earliest last step]."""
    lo, hi = max(s[0] for s in step_arrays), min(s[-1] for s in step_arrays)
    grid = np.unique(np.concatenate(step_arrays))
    return grid[(grid >= lo) & (grid <= hi)]


def summarize(groups) -> list[dict]:
    table = []
    for (env_id, algo), runs in sorted(groups.items()):
        grid = common_grid([r[1] for r in runs])
        curves = np.stack([np.interp(grid, s, y) for _, s, y, _ in runs])
        mean = curves.mean(axis=0)
        reach = np.flatnonzero(mean >= 0.5)
        table.append({
            "env_id": env_id, "algo": algo, "seeds": len(runs), "env_steps": int(grid[-1]),
            "final_mean": float(mean[-1]), "final_std": float(curves[:, -1].std()),
            "best_mean": float(mean.max()), "steps_to_0.5": int(grid[reach[0]]) if len(reach) else None,
            "at_25%": float(np.interp(0.25 * grid[-1], grid, mean)),
            "at_50%": float(np.interp(0.5 * grid[-1], grid, mean)),
            "at_75%": float(np.interp(0.75 * grid[-1], grid, mean)),
            "wall_time_s": float(np.nanmean([r[3] for r in runs])),
            "grid": grid, "mean": mean, "std": curves.std(axis=0),
        })  # fmt: skip
    return table


def steps_to_reach(entry: dict, level: float) -> int | None:
    """First env-step count on the grid where the mean success reaches `level` (None: never)."""
    hit = np.flatnonzero(entry["mean"] >= level - 1e-12)
    return int(entry["grid"][hit[0]]) if len(hit) else None


def format_table(table: list[dict]) -> str:
    lines = [f"{'env':<28} {'algo':<12} {'seeds':>5} {'env steps':>10} {'@25%':>6} {'@50%':>6} {'@75%':>6} "
             f"{'final success':>15} {'best':>6} {'steps to 0.5':>12} {'wall s':>8}"]  # fmt: skip
    for t in table:
        reach = "-" if t["steps_to_0.5"] is None else str(t["steps_to_0.5"])
        lines.append(
            f"{t['env_id']:<28} {t['algo']:<12} {t['seeds']:>5} {t['env_steps']:>10} {t['at_25%']:>6.3f} "
            f"{t['at_50%']:>6.3f} {t['at_75%']:>6.3f} {t['final_mean']:>8.3f} ± {t['final_std']:<4.2f} "
            f"{t['best_mean']:>6.3f} {reach:>12} {t['wall_time_s']:>8.0f}"
        )
    return "\n".join(lines)


def demo_level(demos) -> float:
    """The demos' own success: the share whose last step is a success, as a test episode is scored."""
    from learner.demos import load_demo_dir

    episodes = load_demo_dir(demos)
    if not episodes:
        raise ValueError(f"no demo episodes in {demos}")
    return float(np.mean([bool(ep.successes[-1]) for ep in episodes]))


def compare_runs(run_dirs, out: str | Path, demos: str | Path | None = None,
                 smooth: int = 1) -> tuple[list[dict], Path]:  # fmt: skip
    """summary.csv and compare.png (one panel per env; mean ± std over seeds; with `demos`, their success
    level as a dashed line, as the paper draws its expert; with `smooth`, curves and table from each run's
    running mean over that many evaluations)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    table = summarize(load_groups(run_dirs, smooth))
    level = demo_level(demos) if demos is not None else None
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    envs = sorted({t["env_id"] for t in table})
    fig, axes = plt.subplots(1, len(envs), figsize=(5.5 * len(envs), 3.6), dpi=100, squeeze=False)
    for ax, env_id in zip(axes[0], envs, strict=True):
        for t in (t for t in table if t["env_id"] == env_id):
            line = ax.plot(t["grid"], t["mean"], label=f"{t['algo']} (n={t['seeds']})")[0]
            lo, hi = np.clip(t["mean"] - t["std"], 0, 1), np.clip(t["mean"] + t["std"], 0, 1)
            ax.fill_between(t["grid"], lo, hi, color=line.get_color(), alpha=0.2)
        if level is not None:
            ax.axhline(level, color="0.3", linestyle="--", linewidth=1, label=f"demos ({level:.2f})")
        ax.set(title=env_id, ylabel="success rate", ylim=(-0.02, 1.02))
        steps_axis(ax)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    plot = out / "compare.png"
    save_figure(fig, plot)
    keys = ["env_id", "algo", "seeds", "env_steps", "final_mean", "final_std", "best_mean", "steps_to_0.5",
            "at_25%", "at_50%", "at_75%", "wall_time_s"]  # fmt: skip
    text = io.StringIO()
    w = csv.DictWriter(text, fieldnames=keys, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    w.writerows(table)
    atomic_write(out / "summary.csv", text.getvalue().encode())
    return table, plot
