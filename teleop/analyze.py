"""The demo-distribution analysis: how hard were the goals, and how long did the demonstrator hold them.

Why these numbers: Goal-SAGAIL's expert selection compares goal pairs (g_init, g_d), and the paper's point
about human demos is that they cover mostly short goal distances and hold the goal only ~24% of the
time (an RL agent ~85%). So per set we report
  - the density of d(g_init, g_d) over fixed bins (g_init = achieved goal at t = 0, g_d = desired goal),
    so sets of any size compare;
  - per episode: the fraction of steps at the goal (info["is_success"] as recorded), the longest
    continuous hold, the first success step, the length; and the set's means;
  - with a recorder's session.json beside the files: the kept rate (kept / attempted) and, where the
    per-attempt goal distances are known, the kept rate per distance bin.

Goal families, decided per set from the goal dimension, since the same analysis serves the Shadow Hand
demos and demos recorded from RL policies on the Fetch tasks (`learner.evaluate.evaluate_run(record=)`):
  - 7-d rotation goals (position + w,x,y,z): d = rotation angle (`shadowhand_env.goals.rotation_distance`,
    rad); bins `GOAL_DISTANCE_BIN_EDGES`, 12 equal bins of 15° over [0, π]; shown in degrees.
  - 3-d position goals (object xyz, FetchPush / FetchPickAndPlace): d = Euclidean distance (m); bins
    `POSITION_BIN_EDGES`, 12 equal bins of 2.5 cm over [0, 0.30 m]; shown in centimetres. Distances
    beyond 0.30 m are counted in the last bin (clipped): the per-episode rows keep the true value.
A set mixing families (or with any other goal size) is an error naming the file, and so is a call whose
sets are of different families: their distances are not comparable. The last bin is closed (d = π
counts), and distances are clipped into the range, so density = count / (episodes x bin width)
integrates to 1 over it.

summary.json: the top level describes all episodes of all sets together (with one set: that set);
`sets` holds the same keys per set, in the order given; `goal_family` ("rotation" / "position") and
`distance_unit` ("rad" / "m") say how to read the distances. Work is batched over episodes (numpy), so
the cost is the MCAP decoding, which is the reader's.
"""

from __future__ import annotations

import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shadowhand_env.files import atomic_path, atomic_write
from shadowhand_env.goals import position_distance, rotation_distance
from teleop.episodes import Episode
from teleop.session import SESSION_FILE, Session, check_structure

N_BINS = 12
GOAL_DISTANCE_BIN_EDGES = np.linspace(0.0, np.pi, N_BINS + 1)  # rotation: 15° bins over [0, π]
POSITION_BIN_EDGES = np.linspace(0.0, 0.30, N_BINS + 1)  # position: 2.5 cm bins over [0, 0.30 m]
SUMMARY_FORMAT = "goal-sagail-analysis/1"


@dataclass(frozen=True)
class GoalFamily:
    """How one kind of goal is measured, binned and shown."""

    name: str  # summary.json "goal_family"
    goal_dim: int
    unit: str  # of the distances and bin edges in summary.json
    edges: np.ndarray
    distance: Callable[[np.ndarray, np.ndarray], np.ndarray]  # (N, goal_dim) x2 -> (N,)
    shown_unit: str  # in the terminal table and the plot
    shown_scale: float  # unit -> shown_unit
    shown_spec: str  # bin-edge format in the terminal table


ROTATION = GoalFamily("rotation", 7, "rad", GOAL_DISTANCE_BIN_EDGES, rotation_distance, "deg", 180 / math.pi, ".0f")
POSITION = GoalFamily("position", 3, "m", POSITION_BIN_EDGES, position_distance, "cm", 100.0, ".1f")
FAMILIES = {f.goal_dim: f for f in (ROTATION, POSITION)}
FAMILY_BY_NAME = {f.name: f for f in (ROTATION, POSITION)}


def goal_family(episodes: Sequence[Episode], name: str = "demos") -> GoalFamily | None:
    """The one family of a set's episodes (None for no episodes); ValueError (one line, naming the file)
    for an episode without steps, with an unknown goal size, or of another family than the first."""
    first: tuple[GoalFamily, str] | None = None
    for i, ep in enumerate(episodes):
        where = ep.path or f"{name}[{i}]"
        dim, dim_d = ep.achieved_goals.shape[-1], ep.desired_goals.shape[-1]
        if len(ep) == 0:
            raise ValueError(f"{where}: an episode without steps")
        if dim != dim_d or dim not in FAMILIES:
            raise ValueError(
                f"{where}: {dim}-d achieved / {dim_d}-d desired goals; "
                "analyze knows 7-d rotation goals and 3-d position goals"
            )
        fam = FAMILIES[dim]
        if first is None:
            first = (fam, where)
        elif fam is not first[0]:
            raise ValueError(
                f"{where}: {dim}-d {fam.name} goals in a set of {first[0].goal_dim}-d {first[0].name} goals "
                f"(as {first[1]}); analyse the two families separately"
            )
    return None if first is None else first[0]


@dataclass
class SetAnalysis:
    """One demo set: per-episode arrays (index i = episode i of `files`) and the set's aggregates."""

    name: str
    source: str
    files: list[str]
    goal_distance: np.ndarray  # (N,) d(g_init, g_d) in family.unit
    length: np.ndarray  # (N,) control steps
    success_steps: np.ndarray  # (N,)
    longest_hold: np.ndarray  # (N,) longest run of consecutive successes
    first_success_step: np.ndarray  # (N,) -1 where never reached
    errors: list[tuple[str, str]] = field(default_factory=list)
    session: dict[str, Any] | None = None  # kept-rate report from session.json, where present
    family: GoalFamily = ROTATION  # for an empty set: the call's family

    @property
    def n(self) -> int:
        return int(self.goal_distance.size)

    @property
    def time_at_goal_fraction(self) -> np.ndarray:
        return self.success_steps / np.maximum(self.length, 1)


def goal_distance_density(distances, edges: np.ndarray = GOAL_DISTANCE_BIN_EDGES) -> np.ndarray:
    """Probability density of the distances over the bins, clipped into their range (zeros for none)."""
    d = np.asarray(distances, dtype=np.float64).reshape(-1)
    counts, _ = np.histogram(np.clip(d, edges[0], edges[-1]), bins=edges)
    if d.size == 0:
        return np.zeros(len(edges) - 1)
    return counts / (d.size * np.diff(edges))


def hold_arrays(successes: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Length, success count, longest run of successes and first success (-1: never), batched.

    Same definitions as `teleop.hold.hold_stats` (a test checks they agree), computed on one padded
    (N, T_max) matrix: the running-hold counter is a loop over T, each step a vector op over episodes.
    """
    n = len(successes)
    lengths = np.fromiter((len(s) for s in successes), np.int64, n)
    t_max = int(lengths.max()) if n else 0
    S = np.zeros((n, t_max), dtype=bool)
    for i, s in enumerate(successes):
        S[i, : lengths[i]] = s
    counts = S.sum(axis=1)
    run = np.zeros(n, np.int64)
    best = np.zeros(n, np.int64)
    for t in range(t_max):
        run = (run + 1) * S[:, t]
        np.maximum(best, run, out=best)
    any_success = S.any(axis=1)
    first = np.where(any_success, np.argmax(S, axis=1) if t_max else 0, -1)
    return lengths, counts.astype(np.int64), best, first.astype(np.int64)


def analyze_episodes(
    episodes: Sequence[Episode], name: str = "demos", source: str = "", errors=None, family: GoalFamily | None = None
) -> SetAnalysis:
    """Per-episode numbers of one set of Episodes (what `load_episodes` returned).

    The goal family comes from the episodes' goal size (`goal_family`, which raises on a mixed set);
    `family` is only the fallback for an empty set (default rotation).
    """
    eps = list(episodes)
    fam = goal_family(eps, name) or family or ROTATION
    if eps:
        g_init = np.stack([ep.achieved_goals[0] for ep in eps])
        g_d = np.stack([ep.desired_goals[0] for ep in eps])
        dist = fam.distance(g_init, g_d)
    else:
        dist = np.zeros(0)
    lengths, counts, best, first = hold_arrays([np.asarray(ep.successes, bool) for ep in eps])
    return SetAnalysis(
        name=name,
        source=source,
        files=[ep.path or f"{name}[{i}]" for i, ep in enumerate(eps)],
        goal_distance=np.asarray(dist, dtype=np.float64),
        length=lengths,
        success_steps=counts,
        longest_hold=best,
        first_success_step=first,
        errors=list(errors or []),
        family=fam,
    )


def _mean(x) -> float | None:
    x = np.asarray(x, dtype=np.float64)
    return float(x.mean()) if x.size else None


def set_summary(a: SetAnalysis) -> dict[str, Any]:
    """The aggregate keys of one set (also the top level of summary.json)."""
    reached = a.first_success_step >= 0
    edges = a.family.edges
    return {
        "episodes": a.n,
        "goal_family": a.family.name,
        "distance_unit": a.family.unit,
        "goal_distance_bin_edges": edges.tolist(),
        "goal_distance_density": goal_distance_density(a.goal_distance, edges).tolist(),
        "goal_distance_counts": np.histogram(np.clip(a.goal_distance, edges[0], edges[-1]), bins=edges)[0].tolist(),
        "mean_goal_distance": _mean(a.goal_distance),
        "mean_time_at_goal_fraction": _mean(a.time_at_goal_fraction),
        "mean_longest_hold": _mean(a.longest_hold),
        "mean_first_success_step": _mean(a.first_success_step[reached]),  # over episodes that got there
        "mean_length": _mean(a.length),
        "reached_fraction": _mean(reached),
    }


def episode_rows(a: SetAnalysis) -> list[dict[str, Any]]:
    frac = a.time_at_goal_fraction
    return [
        {
            "file": a.files[i],
            "goal_distance": float(a.goal_distance[i]),
            "length": int(a.length[i]),
            "time_at_goal_fraction": float(frac[i]),
            "longest_hold": int(a.longest_hold[i]),
            "first_success_step": None if a.first_success_step[i] < 0 else int(a.first_success_step[i]),
        }
        for i in range(a.n)
    ]


def combine(sets: Sequence[SetAnalysis], name: str = "all") -> SetAnalysis:
    """All episodes of several sets (of one goal family) as one (the top level of summary.json)."""
    families = {s.family.name for s in sets}
    if len(families) > 1:
        raise ValueError(f"cannot combine sets of different goal families ({', '.join(sorted(families))})")
    cat = lambda key, dtype: np.concatenate([getattr(s, key) for s in sets]).astype(dtype)  # noqa: E731
    return SetAnalysis(
        name=name,
        source=", ".join(s.source for s in sets),
        files=[f for s in sets for f in s.files],
        goal_distance=cat("goal_distance", np.float64),
        length=cat("length", np.int64),
        success_steps=cat("success_steps", np.int64),
        longest_hold=cat("longest_hold", np.int64),
        first_success_step=cat("first_success_step", np.int64),
        errors=[e for s in sets for e in s.errors],
        family=sets[0].family,
    )


# ------------------------------------------------------------------------------------------- session


def session_report(session: Session | dict, a: SetAnalysis) -> dict[str, Any]:
    """Kept rate from the recorder's session.json; per distance bin where attempts carry a distance.

    The recorder lists every attempt in session["episodes"] (kept flag, file name). An attempt's goal
    distance is its `goal_distance` entry if the recorder wrote one, else, for kept attempts, the distance
    measured on its file (in the set's family unit, rad or m). Per-bin rates are given only when every
    attempt has a distance (rates over the kept attempts alone would all be 1).
    """
    s = session if isinstance(session, Session) else Session.from_dict(session)
    attempts = s.episodes
    attempted, kept = int(s.attempted), int(s.kept)
    by_file = {Path(f).name: float(d) for f, d in zip(a.files, a.goal_distance, strict=True)}
    dists, kept_flags = [], []
    for e in attempts:
        d = e.goal_distance
        if d is None and e.kept and e.file:
            d = by_file.get(Path(e.file).name)
        dists.append(d)
        kept_flags.append(bool(e.kept))
    out: dict[str, Any] = {
        "attempted": attempted,
        "kept": kept,
        "rejected": int(s.rejected),
        "kept_rate": kept / attempted if attempted else None,
        "rejection_reasons": dict(s.rejection_reasons),
    }
    if attempts and all(d is not None for d in dists):
        edges = a.family.edges
        n_bins = len(edges) - 1
        d = np.clip(np.asarray(dists, dtype=np.float64), edges[0], edges[-1])
        k = np.asarray(kept_flags)
        idx = np.clip(np.searchsorted(edges, d, side="right") - 1, 0, n_bins - 1)
        att = np.bincount(idx, minlength=n_bins)
        kb = np.bincount(idx, weights=k, minlength=n_bins)
        out["attempted_per_bin"] = att.tolist()
        out["kept_per_bin"] = kb.astype(int).tolist()
        out["kept_rate_per_bin"] = [None if n == 0 else float(m / n) for m, n in zip(kb, att, strict=True)]
    else:
        out["kept_rate_per_bin"] = None
        out["note"] = "session.json has no goal distance for the rejected attempts: kept rate overall only"
    return out


def _load_session(folder: Path) -> Session | None:
    path = folder / SESSION_FILE
    if not path.is_file():
        return None
    try:
        stored = json.loads(path.read_text())
        check_structure(path, stored, need_format=False)
        return Session.from_dict(stored)
    except (OSError, ValueError, RecursionError) as exc:
        print(f"analyze: {path}: unreadable session file ({exc}); ignored", file=sys.stderr)
        return None


# -------------------------------------------------------------------------------------------- driver


def load_set(target: str | os.PathLike) -> SetAnalysis:
    """Load and analyse one folder (or file); bad files are listed in `.errors`, the rest analysed.

    Raises ValueError (one line, naming the file) when the episodes mix goal families (`goal_family`).
    """
    from teleop.mcap_io import load_episodes

    path = Path(target)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file or folder")
    loaded = load_episodes(path)
    good, errors = [], list(loaded.errors)
    for ep in loaded.episodes:  # one empty episode must not sink the set (the reader gives none)
        if len(ep) > 0:
            good.append(ep)
        else:
            errors.append((ep.path or str(path), "an episode without steps"))
    name = path.name or str(path)
    a = analyze_episodes(good, name=name, source=str(path), errors=errors)
    if path.is_dir():
        session = _load_session(path)
        if session is not None:
            a.session = session_report(session, a)
    return a


def analyze(targets: Sequence[str | os.PathLike], out_dir: str | os.PathLike, *, plot: bool = True) -> dict:
    """Analyse each target as one set, write OUT/summary.json and OUT/distribution.png -> the summary.

    Raises ValueError (one line) when no target holds a single readable episode, when a set mixes goal
    families, or when the sets are of different families (their distances are not comparable).
    """
    if not targets:
        raise ValueError("no demo folder given")
    sets = [load_set(t) for t in targets]
    for s in sets:
        for path, why in s.errors:
            print(f"analyze: skipped {path}: {why}", file=sys.stderr)
        if s.n == 0:
            print(f"analyze: {s.source}: no readable demo files (*.mcap)", file=sys.stderr)
    if all(s.n == 0 for s in sets):
        names = ", ".join(s.source for s in sets)
        raise ValueError(f"no readable demo files (*.mcap) in {names}")
    by_family: dict[str, list[str]] = {}
    for s in sets:
        if s.n:
            by_family.setdefault(s.family.name, []).append(s.source)
    if len(by_family) > 1:
        kinds = "; ".join(f"{fam}: {', '.join(srcs)}" for fam, srcs in by_family.items())
        raise ValueError(f"sets of different goal families are not comparable, analyse them separately ({kinds})")
    family = FAMILY_BY_NAME[next(iter(by_family))]
    for s in sets:
        if s.n == 0:
            s.family = family
    total = combine([s for s in sets if s.n], name="all") if len(sets) > 1 else sets[0]
    summary: dict[str, Any] = {"format": SUMMARY_FORMAT, **set_summary(total)}
    summary["top_level"] = "all sets combined" if len(sets) > 1 else "the one set"
    summary["sets"] = []
    for s in sets:
        entry = {"name": s.name, "source": s.source, **set_summary(s)}
        if s.session is not None:
            entry["session"] = s.session
        entry["episode_stats"] = episode_rows(s)
        entry["errors"] = [{"file": p, "reason": why} for p, why in s.errors]
        summary["sets"].append(entry)
    if len(sets) == 1 and sets[0].session is not None:
        summary["session"] = sets[0].session
    summary["errors"] = [{"file": p, "reason": why} for s in sets for p, why in s.errors]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / "summary.json", json.dumps(summary, indent=1, allow_nan=False) + "\n")
    if plot:
        plot_distribution(sets, out / "distribution.png")
    return summary


def plot_distribution(sets: Sequence[SetAnalysis], path: Path) -> Path:
    """Goal-distance density (one step curve per set) beside the time-at-goal distribution.

    Rotation in rad (ticks at multiples of π/6); position in cm, the density per cm so that the curve
    drawn integrates to 1 over the axis shown.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    family = next((s.family for s in sets if s.n), ROTATION)
    x_scale = 1.0 if family is ROTATION else family.shown_scale
    edges = family.edges * x_scale
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4), dpi=100)
    frac_edges = np.arange(11) / 10  # exact tenths, so 0.7 falls in [0.7, 0.8)
    for s in sets:
        if s.n == 0:
            continue
        dens = goal_distance_density(s.goal_distance, family.edges) / x_scale
        ax1.stairs(dens, edges, label=f"{s.name} (n={s.n})", linewidth=1.8)
        frac = s.time_at_goal_fraction
        fd, _ = np.histogram(frac, bins=frac_edges)
        ax2.stairs(fd / s.n, frac_edges, label=f"{s.name}: mean {frac.mean():.0%}", linewidth=1.8)
    if family is ROTATION:
        ax1.set_xlim(0, np.pi)
        ax1.set_xticks(np.linspace(0, np.pi, 7), ["0", "π/6", "π/3", "π/2", "2π/3", "5π/6", "π"])
        ax1.set_xlabel("goal distance d(g_init, g_d) [rad]")
        ax1.set_ylabel("probability density [1/rad]")
    else:
        ax1.set_xlim(edges[0], edges[-1])
        ax1.set_xlabel(f"goal distance d(g_init, g_d) [{family.shown_unit}] (last bin: and beyond)")
        ax1.set_ylabel(f"probability density [1/{family.shown_unit}]")
    ax1.set_title("initial goal distance")
    ax2.set_xlim(0, 1)
    ax2.set_xlabel("fraction of the episode at the goal")
    ax2.set_ylabel("fraction of episodes")
    ax2.set_title("time at the goal")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path


# ------------------------------------------------------------------------------------------ terminal


def _fmt(v, spec: str = ".2f") -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return format(v, spec)


def format_report(summary: dict, per_episode: bool = False) -> str:
    """The terminal tables: one row per set, then the density per bin, then kept rates if known."""
    lines = []
    cols = ("episodes", "at goal", "longest", "1st succ", "length", "reached")
    head = f"{'set':<24} " + " ".join(f"{c:>8}" for c in cols)
    lines += [head, "-" * len(head)]
    rows = summary["sets"] + ([{"name": "all", **summary}] if len(summary["sets"]) > 1 else [])
    for s in rows:
        lines.append(
            f"{s['name'][:24]:<24} {s['episodes']:>8d} {_fmt(s['mean_time_at_goal_fraction'], '.1%'):>8} "
            f"{_fmt(s['mean_longest_hold'], '.1f'):>8} {_fmt(s['mean_first_success_step'], '.1f'):>8} "
            f"{_fmt(s['mean_length'], '.1f'):>8} {_fmt(s['reached_fraction'], '.0%'):>8}"
        )
    family = FAMILY_BY_NAME[summary.get("goal_family", ROTATION.name)]
    shown, spec, scale = family.shown_unit, family.shown_spec, family.shown_scale
    edges = summary["goal_distance_bin_edges"]
    n_bins = len(edges) - 1

    def bin_label(b: int) -> str:
        hi = f"{edges[b + 1] * scale:3{spec}}" + ("+" if b == n_bins - 1 and family is not ROTATION else "")
        return f"{edges[b] * scale:5{spec}} - {hi}"

    lines.append("")
    names = [s["name"][:10] for s in summary["sets"]]
    head = f"goal distance [{shown}]"
    lines.append(f"{head:<20} " + " ".join(f"{n:>10}" for n in names) + f"   (density, 1/{family.unit})")
    for b in range(n_bins):
        vals = " ".join(f"{s['goal_distance_density'][b]:>10.3f}" for s in summary["sets"])
        lines.append(f"{bin_label(b):<20} {vals}")
    for s in summary["sets"]:
        sess = s.get("session")
        if not sess:
            continue
        lines.append("")
        lines.append(f"{s['name']}: session kept {sess['kept']}/{sess['attempted']} ({_fmt(sess['kept_rate'], '.0%')})")
        if sess.get("kept_rate_per_bin"):
            for b, r in enumerate(sess["kept_rate_per_bin"]):
                if sess["attempted_per_bin"][b]:
                    lines.append(
                        f"  {bin_label(b)} {shown}: kept {sess['kept_per_bin'][b]}/"
                        f"{sess['attempted_per_bin'][b]} ({r:.0%})"
                    )
        elif sess.get("note"):
            lines.append(f"  ({sess['note']})")
    if per_episode:
        d_head, d_scale = ("d [rad]", 1.0) if family is ROTATION else (f"d [{shown}]", scale)  # rad as ever
        for s in summary["sets"]:
            lines.append("")
            lines.append(f"{s['name']}: {'file':<40} {d_head:>8} {'at goal':>8} {'longest':>8} {'1st':>5}")
            for r in s["episode_stats"]:
                first = "-" if r["first_success_step"] is None else str(r["first_success_step"])
                lines.append(
                    f"  {Path(r['file']).name[:40]:<40} {r['goal_distance'] * d_scale:>8.3f} "
                    f"{r['time_at_goal_fraction']:>8.1%} {r['longest_hold']:>8d} {first:>5}"
                )
    return "\n".join(lines)


__all__ = [
    "FAMILIES",
    "GOAL_DISTANCE_BIN_EDGES",
    "N_BINS",
    "POSITION",
    "POSITION_BIN_EDGES",
    "ROTATION",
    "GoalFamily",
    "SetAnalysis",
    "analyze",
    "analyze_episodes",
    "combine",
    "episode_rows",
    "format_report",
    "goal_distance_density",
    "goal_family",
    "hold_arrays",
    "load_set",
    "plot_distribution",
    "session_report",
    "set_summary",
]
