"""scripts/paper_claims.py: each claim of the paper's hand experiment judged per seed from the records."""

from __future__ import annotations

from pathlib import Path

from learner.config import TrainConfig


def run(root: Path, algo: str, seed: int, stages: list[float], trivial: float | None = None, per_stage=10) -> str:
    """A run of 20 epochs of 1,000 env steps whose test success is constant within each quarter of the budget
    (the final 20% are epochs 17-20, inside the last quarter)."""
    folder = root / f"{algo}{'' if trivial is None else '-t'}-s{seed}"
    folder.mkdir()
    cfg = TrainConfig(algo=algo, seed=seed, out=str(folder), n_test_episodes=per_stage, trivial_return=trivial)
    folder.joinpath("config.json").write_text(cfg.to_json())
    ys = [stages[min(i * len(stages) // 20, len(stages) - 1)] for i in range(20)]
    lines = ["epoch,env_steps,success_rate"] + [f"{i + 1},{(i + 1) * 1000},{y}" for i, y in enumerate(ys)]
    folder.joinpath("metrics.csv").write_text("\n".join(lines) + "\n")
    return str(folder)


def verdicts(mod, runs) -> dict[str, dict[int, bool | None]]:
    lines = mod.load_lines(mod.read_runs(runs), 20_000)
    return {claim: {s: v[0] for s, v in per_seed.items()} for claim, per_seed in mod.judge(lines, 2.0)}


def test_stage_means_and_the_claims_they_decide(tmp_path, paper_claims):
    # seed 0 as the paper says; seed 1 with Goal-SAGAIL behind DDPG+HER late and DDPGfD+HER not lowest
    runs = [
        run(tmp_path, "ddpg-her", 0, [0.0, 0.2, 0.6, 0.9]),
        run(tmp_path, "ddpgfd-her", 0, [0.2, 0.7, 0.7, 0.3]),
        run(tmp_path, "goal-gail", 0, [0.3, 0.6, 0.7, 0.6]),
        run(tmp_path, "goal-sagail", 0, [0.6, 0.9, 0.9, 0.9]),
        run(tmp_path, "ddpg-her", 1, [0.0, 0.2, 0.6, 0.9]),
        run(tmp_path, "ddpgfd-her", 1, [0.2, 0.7, 0.7, 0.7]),
        run(tmp_path, "goal-gail", 1, [0.3, 0.6, 0.7, 0.6]),
        run(tmp_path, "goal-sagail", 1, [0.6, 0.9, 0.8, 0.5]),
    ]
    lines = paper_claims.load_lines(paper_claims.read_runs(runs), 20_000)
    m = lines["DDPG+HER"][0]
    assert [round(m[k].mean, 3) for k in ("early", "intermediate", "late", "final")] == [0.0, 0.4, 0.9, 0.9]
    assert m["intermediate"].episodes == 10 * 10
    v = verdicts(paper_claims, runs)
    sagail = "Goal-SAGAIL"
    assert v[f"C1 {sagail} accelerates learning at all stages (vs DDPG+HER)"] == {0: True, 1: False}
    assert v[f"C2 {sagail} stays well ahead of DDPGfD+HER"] == {0: True, 1: False}  # s1: behind it late
    assert v["C3 DDPGfD+HER ahead of DDPG+HER in the intermediate stage"] == {0: True, 1: True}
    assert v["C4 Goal-GAIL ends below DDPG+HER"] == {0: True, 1: True}
    assert v["C5 DDPGfD+HER ends lowest"] == {0: True, 1: False}
    assert v[f"C6 {sagail}'s final level matches DDPG+HER's"] == {0: True, 1: False}


def test_a_stage_not_yet_logged_leaves_the_claim_open_and_variants_are_own_lines(tmp_path, paper_claims, capsys):
    runs = [
        run(tmp_path, "ddpg-her", 0, [0.0, 0.2, 0.6, 0.9]),
        run(tmp_path, "goal-sagail", 0, [0.6, 0.9, 0.9, 0.9]),
        run(tmp_path, "goal-sagail", 0, [0.6, 0.9, 0.9, 0.9], trivial=-4.0),
    ]
    short = Path(runs[0]) / "metrics.csv"  # DDPG+HER stops at 60% of the budget
    short.write_text("\n".join(short.read_text().splitlines()[:13]) + "\n")
    v = verdicts(paper_claims, runs)
    for line in ("Goal-SAGAIL (trivial_return=None)", "Goal-SAGAIL (trivial_return=-4.0)"):
        assert v[f"C1 {line} accelerates learning at all stages (vs DDPG+HER)"] == {0: None}
        assert v[f"C2 {line} stays well ahead of Goal-GAIL"] == {0: None}  # no Goal-GAIL run at all
    assert paper_claims.main([*runs, "--budget", "20000"]) == 0
    out = capsys.readouterr().out
    assert "| DDPG+HER | 0 | 0.000 | – | – | – |" in out and "no seed yet" in out


def test_marks_and_steps_to_levels(tmp_path, paper_claims):
    runs = [run(tmp_path, "ddpg-her", 0, [0.0, 0.2, 0.6, 0.9]), run(tmp_path, "ddpg-her", 1, [0.0, 0.2, 0.6, 0.7])]
    rows = paper_claims.mark_rows(paper_claims.read_runs(runs), 20_000)
    # marks: the mean over the 10% before 25/50/75/100%; levels: a 10-evaluation running mean
    # (epochs 3-12 average 0.22, 5-14 0.34, 6-15 0.40)
    assert rows[0] == ["DDPG+HER", "0", "20,000", "0.00", "0.20", "0.60", "0.90", "12,000", "14,000", "15,000"]
    assert rows[1][3:7] == ["0.00", "0.20", "0.60", "0.70"]
    assert rows[2][:2] == ["DDPG+HER (mean ± std)", "2 seeds"] and rows[2][6] == "0.80 ± 0.10"
    assert rows[2][7:] == ["12,000", "14,000", "15,000"]


def test_across_seeds_a_claim_is_decided_only_when_enough_seeds_agree(tmp_path, paper_claims, capsys):
    runs = [run(tmp_path, "ddpg-her", s, [0.0, 0.2, 0.6, 0.9]) for s in range(3)]
    runs += [run(tmp_path, "goal-gail", s, [0.3, 0.6 + 0.05 * s, 0.7, y]) for s, y in enumerate([0.6, 0.6, 0.9])]
    lines = paper_claims.load_lines(paper_claims.read_runs(runs), 20_000)
    judged = dict(paper_claims.judge(lines, 2.0))
    c3, c4 = "C3 Goal-GAIL ahead of DDPG+HER in the intermediate stage", "C4 Goal-GAIL ends below DDPG+HER"
    assert paper_claims.across_seeds(judged[c3], 3) == "holds"  # ahead in every seed
    assert paper_claims.across_seeds(judged[c3], 4) == "undecided"  # too few seeds
    assert paper_claims.across_seeds(judged[c4], 3) == "undecided"  # s2 ends level: the seeds disagree
    assert paper_claims.across_seeds({0: (False, ""), 1: (False, ""), 2: (False, ""), 3: (None, "–")}, 3) == (
        "does not hold"
    )
    five = {seed: (seed != 2, "") for seed in range(5)}  # one seed of five against: decided (4 of 5)
    assert paper_claims.across_seeds(five, 3) == "holds"
    assert paper_claims.across_seeds({**five, 3: (False, "")}, 3) == "undecided"  # 3-2
    assert paper_claims.across_seeds({s: (not v, t) for s, (v, t) in five.items()}, 3) == "does not hold"
    assert paper_claims.across_seeds({0: (True, ""), 1: (True, ""), 2: (True, ""), 3: (False, "")}, 3) == (
        "undecided"  # 3 of 4 is below 0.8
    )
    diffs = {(a, b, st): d for a, b, st, d in paper_claims.paired(lines)}
    mid = diffs[("Goal-GAIL", "DDPG+HER", "intermediate")]  # (0.6 + 0.05 s + 0.7) / 2 against 0.4
    assert [round(v, 3) for v in mid.values()] == [0.25, 0.275, 0.3] and list(mid) == [0, 1, 2]
    assert paper_claims.main([*runs, "--budget", "20000"]) == 0
    out = capsys.readouterr().out
    assert "| Goal-GAIL − DDPG+HER | intermediate | 3 | +0.275 ± 0.014 | s0: +0.250; s1: +0.275; s2: +0.300 |" in out
