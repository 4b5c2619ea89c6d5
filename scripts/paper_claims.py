"""The paper's claims for its human-demo experiment, judged seed by seed from run records.

    python scripts/paper_claims.py RUN_DIR [RUN_DIR ...] --budget 1500000 [--z 2]

Runs are grouped into lines as `sagail compare` groups them (algorithm plus the settings in which runs of that
algorithm differ, so a Goal-SAGAIL run with `trivial_return=-4` is its own line) and paired by seed. The budget
is cut into stages: early (0-25%], intermediate (25-75%], late (75-100%], and the final level is the last 20%.
A stage's value is the mean test success of the evaluations logged in it; it is only given when the run logged
through the stage's end. Two runs of one seed are compared by their stage means: "ahead" when the difference is
more than `--z` standard errors of a difference of two binomial rates (each over the stage's test episodes),
"behind" below minus that, "level" otherwise.

The claims, as this script reads them (each Goal-SAGAIL line is judged on its own):
- C1 Goal-SAGAIL accelerates learning at all stages: ahead of DDPG+HER early and intermediate, not behind late;
- C2 it stays well ahead of DDPGfD+HER and Goal-GAIL: ahead of each in every stage;
- C3 DDPGfD+HER and Goal-GAIL are ahead of DDPG+HER in the intermediate stage;
- C4 ... but end below it: behind DDPG+HER at the final level;
- C5 DDPGfD+HER ends lowest: behind every other line at the final level;
- C6 Goal-SAGAIL's final level matches DDPG+HER's: level or ahead at the final level.
A claim holds in a seed when every comparison it needs does; "–" when a run it needs has not logged the stage.
Across seeds a claim is "holds" when it holds in at least `--agree` (0.8) of the seeds judged, "does not hold"
when it fails in that share, and "undecided" otherwise or when fewer than `--min-seeds` (3) are judged: the case
in which the experiment asks for more seeds (five in the paper). With 0.8, three or four seeds must all agree and
five decide with one seed against (4 of 5); a 3-2 split stays undecided. Fix the share before reading
the extra seeds, so that they cannot choose it.

A second table gives success at 25/50/75/100% of the budget (each the mean over the 10% of the budget before
it: ~37 evaluations, not one) and the env steps at which a 10-evaluation running mean first reaches each level,
per run and as mean ± std over a line's seeds (a mean of steps only where every seed got there).

A third table pairs each comparison by seed: the difference of the two lines' stage means in each seed, and its
mean ± standard error over the seeds (the seed-to-seed spread, which the per-seed binomial test leaves out).
"""

from __future__ import annotations

import argparse
import math
from collections import defaultdict

import numpy as np

from learner.compare import line_names, running_mean
from learner.runs import read_config, read_metrics

STAGES = {"early": (0.0, 0.25), "intermediate": (0.25, 0.75), "late": (0.75, 1.0), "final": (0.8, 1.0)}
MARKS = {"25%": (0.15, 0.25), "50%": (0.4, 0.5), "75%": (0.65, 0.75), "100%": (0.9, 1.0)}  # the last 10% before each
LEVELS = (0.2, 0.3, 0.4)
RUNNING = 10  # evaluations in the running mean that decides when a level is reached


class StageMean:
    """Mean test success over a stage and the number of test episodes behind it."""

    def __init__(self, mean: float, episodes: int):
        self.mean, self.episodes = mean, episodes

    def __repr__(self) -> str:
        return f"{self.mean:.2f}"


def stage_means(rows: list[dict], test_episodes: int, budget: int, windows=None) -> dict[str, StageMean | None]:
    steps = np.array([int(r["env_steps"]) for r in rows])
    success = np.array([float(r["success_rate"]) for r in rows])
    out = {}
    for stage, (a, b) in (windows or STAGES).items():
        lo, hi = a * budget, b * budget
        inside = (steps > lo) & (steps <= hi)
        done = len(steps) and steps.max() >= hi
        out[stage] = StageMean(float(success[inside].mean()), int(inside.sum()) * test_episodes) if done else None
    return out


def compare(a: StageMean | None, b: StageMean | None, z: float) -> str | None:
    """ "ahead", "behind" or "level" for a against b; None when either is missing."""
    if a is None or b is None:
        return None
    var = a.mean * (1 - a.mean) / a.episodes + b.mean * (1 - b.mean) / b.episodes
    se = math.sqrt(max(var, 1e-12))
    d = a.mean - b.mean
    return "ahead" if d > z * se else "behind" if d < -z * se else "level"


def claims(lines: dict[str, dict[int, dict]]) -> dict[str, list[tuple[str, str, str, set[str]]]]:
    """Each claim as the comparisons it needs: (line a, line b, stage, verdicts of a against b that hold)."""
    base, fd, gail = "DDPG+HER", "DDPGfD+HER", "Goal-GAIL"
    out = {}
    for s in [n for n in lines if n.startswith("Goal-SAGAIL")]:  # each Goal-SAGAIL line on its own
        out[f"C1 {s} accelerates learning at all stages (vs {base})"] = [
            (s, base, "early", {"ahead"}),
            (s, base, "intermediate", {"ahead"}),
            (s, base, "late", {"ahead", "level"}),
        ]
        for other in (fd, gail):
            out[f"C2 {s} stays well ahead of {other}"] = [
                (s, other, st, {"ahead"}) for st in ("early", "intermediate", "late")
            ]
        out[f"C6 {s}'s final level matches {base}'s"] = [(s, base, "final", {"level", "ahead"})]
    for other in (fd, gail):
        out[f"C3 {other} ahead of {base} in the intermediate stage"] = [(other, base, "intermediate", {"ahead"})]
        out[f"C4 {other} ends below {base}"] = [(other, base, "final", {"behind"})]
    out[f"C5 {fd} ends lowest"] = [(fd, other, "final", {"behind"}) for other in lines if other != fd]
    return dict(sorted(out.items(), key=lambda kv: kv[0][:2]))  # claim order, each line's in turn


def judge(lines: dict[str, dict[int, dict]], z: float) -> list[tuple[str, dict[int, tuple[bool | None, str]]]]:
    """[(claim, {seed: (holds, evidence)})]; holds is None where a run the claim needs lacks the stage."""
    seeds = sorted(set().union(*(set(v) for v in lines.values())))

    def check(pairs: list[tuple[str, str, str, set[str]]], seed: int) -> tuple[bool | None, str]:
        verdicts, evidence = [], []
        for a, b, stage, ok in pairs:
            va, vb = (lines.get(n, {}).get(seed, {}).get(stage) for n in (a, b))
            v = compare(va, vb, z)
            if v is None:
                return None, "–"
            verdicts.append(v in ok)
            evidence.append(f"{stage} {va!r} vs {vb!r}: {v}")
        return all(verdicts), "; ".join(evidence)

    return [(claim, {seed: check(pairs, seed) for seed in seeds}) for claim, pairs in claims(lines).items()]


def across_seeds(per_seed: dict[int, tuple[bool | None, str]], min_seeds: int, agree: float = 0.8) -> str:
    """One claim's verdict over the seeds that could judge it (see the module docstring)."""
    known = [v for v, _ in per_seed.values() if v is not None]
    if len(known) < min_seeds:
        return "undecided"
    share = sum(known) / len(known)
    if share >= agree:
        return "holds"
    if 1 - share >= agree:
        return "does not hold"
    return "undecided"


def paired(lines: dict[str, dict[int, dict]]) -> list[tuple[str, str, str, dict[int, float]]]:
    """[(line a, line b, stage, {seed: a's stage mean minus b's})] for each comparison a claim makes, once each,
    over the seeds in which both lines logged the stage."""
    out, seen = [], set()
    for pairs in claims(lines).values():
        for a, b, stage, _ in pairs:
            if (a, b, stage) in seen:
                continue
            seen.add((a, b, stage))
            got = {}
            for seed, means in lines.get(a, {}).items():
                va, vb = means.get(stage), lines.get(b, {}).get(seed, {}).get(stage)
                if va is not None and vb is not None:
                    got[seed] = va.mean - vb.mean
            out.append((a, b, stage, dict(sorted(got.items()))))
    return out


def steps_to_level(rows: list[dict], level: float, running: int = RUNNING) -> int | None:
    """First env-step count at which the mean of the last `running` evaluations reaches `level`."""
    success = np.array([float(r["success_rate"]) for r in rows])
    if len(success) < running:
        return None
    means = running_mean(success, running)[running - 1 :]  # full windows only
    hit = np.flatnonzero(means >= level - 1e-9)
    return int(rows[hit[0] + running - 1]["env_steps"]) if len(hit) else None


def read_runs(run_dirs) -> list[tuple[str, object, list[dict]]]:
    """(line name, config, metrics rows) of each run, read once; one seed of a line given twice is refused."""
    configs = [read_config(d) for d in run_dirs]
    seen: set[tuple[str, int]] = set()
    runs = []
    for d, cfg, name in zip(run_dirs, configs, line_names(configs), strict=True):
        if (name, cfg.seed) in seen:
            raise SystemExit(f"paper_claims: two runs of {name} with seed {cfg.seed} ({d})")
        seen.add((name, cfg.seed))
        runs.append((name, cfg, read_metrics(d)))
    return runs


def mark_rows(runs, budget: int) -> list[list[str]]:
    """Per run, then per line (mean ± std over its seeds): success over the 10% of the budget before each
    mark, and env steps to each level (a 10-evaluation running mean)."""
    per_line: dict[str, list[tuple[list, list]]] = defaultdict(list)
    out = []
    for name, cfg, rows in runs:
        marks = [m.mean if m else None for m in stage_means(rows, cfg.n_test_episodes, budget, MARKS).values()]
        reach = [steps_to_level(rows, lv) for lv in LEVELS]
        per_line[name].append((marks, reach))
        out.append([name, str(cfg.seed), f"{int(rows[-1]['env_steps']):,}" if rows else "0"]
                   + ["–" if m is None else f"{m:.2f}" for m in marks]
                   + ["–" if r is None else f"{r:,}" for r in reach])  # fmt: skip
    for name, line in per_line.items():
        if len(line) < 2:
            continue
        cells = [f"{name} (mean ± std)", f"{len(line)} seeds", ""]
        for k in range(len(MARKS)):
            vals = [m[k] for m, _ in line]
            cells.append("–" if None in vals else f"{np.mean(vals):.2f} ± {np.std(vals):.2f}")
        for k in range(len(LEVELS)):
            vals = [r[k] for _, r in line]
            cells.append("–" if None in vals else f"{np.mean(vals):,.0f}")
        out.append(cells)
    return out


def load_lines(runs, budget: int) -> dict[str, dict[int, dict]]:
    """{line: {seed: stage means}} of `read_runs`' runs."""
    lines: dict[str, dict[int, dict]] = defaultdict(dict)
    for name, cfg, rows in runs:
        lines[name][cfg.seed] = stage_means(rows, cfg.n_test_episodes, budget)
    return dict(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--budget", type=int, required=True, help="env steps of the whole run (the stages' 100%%)")
    ap.add_argument("--z", type=float, default=2.0, help="standard errors a difference needs to count")
    ap.add_argument("--min-seeds", type=int, default=3, help="seeds a claim needs before it is decided")
    ap.add_argument("--agree", type=float, default=0.8, help="share of the judged seeds that decides a claim")
    args = ap.parse_args(argv)
    runs = read_runs(args.runs)
    lines = load_lines(runs, args.budget)

    print("| line | seed | " + " | ".join(f"{k} ({a:.0%}-{b:.0%}]" for k, (a, b) in STAGES.items()) + " |")
    print("|---|---|" + "---|" * len(STAGES))
    for name, seeds in lines.items():
        for seed, means in sorted(seeds.items()):
            cells = ["–" if m is None else f"{m.mean:.3f}" for m in means.values()]
            print(f"| {name} | {seed} | " + " | ".join(cells) + " |")
    print()
    head = ["line", "seed", "env steps"] + [f"@{k}" for k in MARKS] + [f"steps to {lv:g}" for lv in LEVELS]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for cells in mark_rows(runs, args.budget):
        print("| " + " | ".join(cells) + " |")
    print()
    print("| claim | holds in | across seeds | per seed |")
    print("|---|---|---|---|")
    for claim, per_seed in judge(lines, args.z):
        known = {s: v for s, v in per_seed.items() if v[0] is not None}
        holds = sum(v[0] for v in known.values())
        text = "; ".join(f"s{s}: {'yes' if v[0] else 'no'} ({v[1]})" for s, v in known.items()) or "–"
        count = f"{holds} of {len(known)} seeds" if known else "no seed yet"
        print(f"| {claim} | {count} | {across_seeds(per_seed, args.min_seeds, args.agree)} | {text} |")
    print()
    print("| a − b | stage | seeds | mean ± s.e. over seeds | per seed |")
    print("|---|---|---|---|---|")
    for a, b, stage, diffs in paired(lines):
        d = np.array(list(diffs.values()))
        se = f" ± {d.std(ddof=1) / math.sqrt(len(d)):.3f}" if len(d) > 1 else ""
        mean = f"{d.mean():+.3f}{se}" if len(d) else "–"
        text = "; ".join(f"s{s}: {v:+.3f}" for s, v in diffs.items()) or "–"
        print(f"| {a} − {b} | {stage} | {len(d)} | {mean} | {text} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
