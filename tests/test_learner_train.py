"""Trainer: run-folder contract, seeded determinism, exact resume, bad input, CLI smoke runs."""

from __future__ import annotations

import csv
import dataclasses
import importlib.util
import json

import numpy as np
import pytest
import torch

from learner.config import AUTHORS_OPTIONS, PRESETS, make_config, parse_override
from learner.demos import generate_demos, validate_demos
from learner.runs import PHASE_COLUMNS, TIME_COLUMNS, CheckpointError
from learner.toy_env import scripted_expert
from learner.trainer import Trainer, train
from sagail.cli import main

torch.set_num_threads(1)
ENV = "PointReach-v0"


@pytest.fixture(scope="module")
def demos():
    return generate_demos(ENV, scripted_expert(ENV), 4, seed=3)


def _cfg(tmp_path, name, **kw):
    return make_config("smoke", env_id=ENV, out=str(tmp_path / name), **kw)


def _rows(run_dir):
    with open(run_dir / "metrics.csv", newline="") as f:
        return [{k: v for k, v in r.items() if k not in TIME_COLUMNS} for r in csv.DictReader(f)]


def test_run_folder_contract(tmp_path, demos):
    res = train(_cfg(tmp_path, "run", algo="goal-sagail"), demos=demos)
    run = tmp_path / "run"
    files = {p.name for p in run.iterdir()}
    assert files == {"config.json", "metrics.csv", "checksums.json", "checkpoint.pt", "learning_curve.png", "policies"}
    assert sorted(p.name for p in (run / "policies").iterdir()) == ["epoch-0001.pt", "epoch-0002.pt"]
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["algo"] == "goal-sagail" and cfg["anneal_epochs"] == 2 and cfg["extra"]["n_demos"] == 4
    rows = list(csv.DictReader(open(run / "metrics.csv")))
    assert len(rows) == 2 == len(res.metrics)
    for col in (
        "epoch",
        "env_steps",
        "success_rate",
        "wall_time_s",
        "gail_weight",
        "expert_batch_fraction",
        "expert_buffer_episodes",
        "route_new_goal",
        "route_failed",
        "disc_loss",
    ):
        assert col in rows[0]
    assert [int(r["env_steps"]) for r in rows] == [80, 160]  # 2 cycles x 2 episodes x 20 steps an epoch
    assert [float(r["gail_weight"]) for r in rows] == [0.5, 0.25]  # linear anneal over 2 epochs
    routed = sum(int(rows[0][f"route_{n}"]) for n in ("new_goal", "better", "not_better", "failed"))
    assert routed == 4  # every collected episode's routing is counted
    assert int(rows[0]["expert_buffer_episodes"]) >= 4
    for row in rows:  # where the epoch's time went: the phases are parts of it
        phases = [float(row[c]) for c in PHASE_COLUMNS]
        assert all(t >= 0 for t in phases) and float(row["time_disc_s"]) > 0  # a GAIL run trains D
        # metrics.csv keeps times to the ms: each rounded phase and the rounded total may be 0.5 ms off
        assert sum(phases) <= float(row["epoch_time_s"]) + 5e-4 * (len(phases) + 1) + 1e-9


def test_a_policy_runs_on_a_sibling_env_of_the_same_sizes_only(tmp_path):
    """`sagail evaluate --env`: a policy records demos on another env with the same sizes (the EggRotate
    expert on BlockRotateXYZ); the files and session name the env they ran on and the one it was trained on.
    An env of other sizes is refused in one line, before anything is written."""
    import gymnasium as gym

    from learner.demos import load_demo_dir
    from learner.evaluate import evaluate_run

    if "PointReachSlow-v0" not in gym.registry:
        gym.register("PointReachSlow-v0", entry_point="learner.toy_env:PointReachEnv", max_episode_steps=20,
                     kwargs={"horizon": 20, "step": 0.02})  # fmt: skip
    train(_cfg(tmp_path, "run", algo="ddpg-her", epochs=1))
    res = evaluate_run(tmp_path / "run", episodes=6, record=tmp_path / "set", env_id="PointReachSlow-v0")
    session = json.loads((tmp_path / "set" / "session.json").read_text())
    assert session["settings"]["env_id"] == "PointReachSlow-v0" and res.episodes == 6
    assert session["settings"]["source"].endswith(":trained-on-PointReach-v0")
    assert {ep.metadata["env_id"] for ep in load_demo_dir(tmp_path / "set")} == {"PointReachSlow-v0"}
    same = evaluate_run(tmp_path / "run", episodes=6, seed=5, env_id=ENV)
    assert same == evaluate_run(tmp_path / "run", episodes=6, seed=5)  # its own env: the plain evaluation
    with pytest.raises(ValueError, match=r"trained on PointReach-v0 \(observation 3, goal 3.*ToyRotate-v0 has"):
        evaluate_run(tmp_path / "run", episodes=2, record=tmp_path / "refused", env_id="ToyRotate-v0")
    assert not (tmp_path / "refused").exists()
    assert main(["evaluate", str(tmp_path / "run"), "--episodes", "2", "--env", "ToyRotate-v0"]) != 0


def test_policy_snapshots_and_expert_demos_from_an_epoch(tmp_path, demos):
    """An expert is taken at the epoch whose success is middling: the snapshot after epoch 1 acts as the
    policy did then, and `evaluate --epoch 1 --record --keep N` stops at N kept, with a session.json."""
    from learner.evaluate import evaluate_run
    from learner.runs import build_policy

    train(_cfg(tmp_path, "run", algo="ddpg-her", epochs=1))
    _, info, then = build_policy(tmp_path / "run")
    rng = np.random.default_rng(0)
    o, g = rng.standard_normal((5, info.obs_dim)), rng.standard_normal((5, info.goal_dim))
    train(_cfg(tmp_path, "run", algo="ddpg-her", epochs=2), resume=True)
    first, latest = build_policy(tmp_path / "run", epoch=1)[2], build_policy(tmp_path / "run")[2]
    assert np.array_equal(first.act(o, g), then.act(o, g))  # the policy as it was after epoch 1
    assert not np.allclose(first.act(o, g), latest.act(o, g))
    with pytest.raises(CheckpointError, match="no policy snapshot for epoch 7"):
        build_policy(tmp_path / "run", epoch=7)
    stamp = "2026-01-01T00:00:00"
    res = evaluate_run(tmp_path / "run", episodes=40, record=tmp_path / "set", epoch=1, keep=2, created=stamp)
    assert len(res.recorded) == 2 and res.episodes <= 40
    session = json.loads((tmp_path / "set" / "session.json").read_text())
    assert session["kept"] == 2 and session["attempted"] == res.episodes == len(session["episodes"])
    assert all("goal_distance" in a for a in session["episodes"])
    again = evaluate_run(tmp_path / "run", episodes=40, record=tmp_path / "set2", epoch=1, keep=2, created=stamp)
    assert again.success_rate == res.success_rate and again.episodes == res.episodes  # seeded
    for a, b in zip(res.recorded, again.recorded, strict=True):
        assert a.read_bytes() == b.read_bytes()  # the same demo files


def test_same_seed_gives_identical_metrics(tmp_path, demos):
    for name in ("a", "b"):
        train(_cfg(tmp_path, name, algo="goal-sagail", seed=7), demos=demos)
    train(_cfg(tmp_path, "c", algo="goal-sagail", seed=8), demos=demos)
    assert _rows(tmp_path / "a") == _rows(tmp_path / "b")
    assert _rows(tmp_path / "a") != _rows(tmp_path / "c")


def test_bf16_runs_are_seeded_and_differ_from_fp32(tmp_path, demos):
    for name in ("a", "b"):
        train(_cfg(tmp_path, name, algo="goal-gail", seed=7, precision="bf16"), demos=demos)
    train(_cfg(tmp_path, "fp32", algo="goal-gail", seed=7), demos=demos)
    assert _rows(tmp_path / "a") == _rows(tmp_path / "b")
    assert _rows(tmp_path / "a") != _rows(tmp_path / "fp32")


def test_bf16_warns_on_a_cpu_without_bf16(tmp_path, monkeypatch, capsys):
    import learner.trainer

    monkeypatch.setattr(learner.trainer, "_cpu_has_bf16", lambda: False)
    Trainer(_cfg(tmp_path, "w", algo="ddpg-her", precision="bf16")).close()
    assert "warning: precision=bf16 on a CPU without AMX or AVX512-BF16" in capsys.readouterr().err


@pytest.mark.parametrize("algo", ["goal-sagail", "ddpgfd-her"])
def test_resume_matches_uninterrupted(tmp_path, demos, algo):
    train(_cfg(tmp_path, "full", algo=algo, epochs=3), demos=demos)
    train(_cfg(tmp_path, "cut", algo=algo, epochs=3), demos=demos, stop_after_epoch=2)
    assert len(_rows(tmp_path / "cut")) == 2
    train(_cfg(tmp_path, "cut", algo=algo, epochs=3), resume=True)  # demos come from the checkpoint
    assert _rows(tmp_path / "cut") == _rows(tmp_path / "full")


def test_corrupt_or_missing_checkpoint_is_reported(tmp_path, demos):
    cfg = _cfg(tmp_path, "run", algo="ddpg-her")
    with pytest.raises(CheckpointError, match="no checkpoint.pt"):
        train(cfg, resume=True)
    train(cfg)
    with pytest.raises(ValueError, match="already holds a run"):
        train(cfg)
    with pytest.raises(ValueError, match="algo='ddpg-her'"):
        train(dataclasses.replace(cfg, algo="goal-gail"), resume=True)
    (tmp_path / "run" / "checkpoint.pt").write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError, match="unreadable"):
        train(cfg, resume=True)
    data = (tmp_path / "run" / "metrics.csv").read_bytes()
    train(dataclasses.replace(cfg, out=str(tmp_path / "run2")))
    ckpt = tmp_path / "run2" / "checkpoint.pt"
    ckpt.write_bytes(ckpt.read_bytes()[: len(ckpt.read_bytes()) // 2])  # truncated, as by a crash
    with pytest.raises(CheckpointError, match="unreadable"):
        train(dataclasses.replace(cfg, out=str(tmp_path / "run2")), resume=True)
    assert (tmp_path / "run" / "metrics.csv").read_bytes() == data  # nothing restarted or overwritten


def test_bad_demo_sets_are_refused_with_the_reason(tmp_path, demos):
    other = [dataclasses.replace(d, metadata={**d.metadata, "env_id": "ToyRotate-v0"}) for d in demos]
    with pytest.raises(ValueError, match="recorded on env 'ToyRotate-v0', not 'PointReach-v0'"):
        train(_cfg(tmp_path, "a", algo="goal-gail"), demos=other)
    wide = [dataclasses.replace(d, observations=np.zeros((len(d) + 1, 5))) for d in demos]
    msg = r"observations has shape \(21, 5\), the env PointReach-v0 needs \(21, 3\)"
    with pytest.raises(ValueError, match=msg):
        train(_cfg(tmp_path, "b", algo="goal-sagail"), demos=wide)
    acts = [dataclasses.replace(d, actions=np.zeros((len(d), 4))) for d in demos]
    with pytest.raises(ValueError, match="actions has shape"):
        validate_demos(acts, ENV, 3, 3, 3)
    with pytest.raises(ValueError, match="holds no episodes"):
        train(_cfg(tmp_path, "c", algo="ddpgfd-her"), demos=[])
    with pytest.raises(ValueError, match="pass --demos"):
        train(_cfg(tmp_path, "d", algo="goal-sagail"))
    assert not (tmp_path / "a").exists()  # nothing written for a refused run


def test_expert_buffer_cap_and_ddpgfd_preload(tmp_path, demos):
    t = Trainer(_cfg(tmp_path, "a", algo="goal-sagail"), demos=demos)
    assert t.R_E.capacity == 20 * 4 and len(t.R_E) == 4 and len(t.R_B) == 0
    t = Trainer(_cfg(tmp_path, "b", algo="goal-sagail", expert_cap=6), demos=demos)
    assert t.R_E.capacity == 6
    t = Trainer(_cfg(tmp_path, "c", algo="goal-gail"), demos=demos)
    assert t.R_E.capacity == 4  # Goal-GAIL: R_E is the demos, fixed
    t = Trainer(_cfg(tmp_path, "d", algo="ddpgfd-her", ddpgfd_mode="preload"), demos=demos)
    assert t.R_E is None and len(t.R_B) == 4 and not t.agent.p.bc_loss
    t = Trainer(_cfg(tmp_path, "e", algo="ddpgfd-her"), demos=demos)
    assert t.agent.p.bc_loss and len(t.R_E) == 4
    assert t.agent.p.q_lo == pytest.approx(-50.0) and t.agent.p.q_hi == 0.0
    t = Trainer(_cfg(tmp_path, "f", algo="goal-gail"), demos=demos)
    assert t.agent.p.q_hi == pytest.approx(25.0)  # GAIL rewards reach delta_max: auto clip widens


def test_success_schedule_and_rotation_env(tmp_path):
    rot = "ToyRotate-v0"
    rdemos = generate_demos(rot, scripted_expert(rot), 3, seed=0)
    assert len(rdemos) == 3 and all(d.successes[-1] for d in rdemos)
    cfg = make_config("smoke", env_id=rot, out=str(tmp_path / "r"), algo="goal-sagail", **AUTHORS_OPTIONS)
    cfg = dataclasses.replace(cfg, hidden=16, layers=2)
    rows = train(cfg, demos=rdemos).metrics
    assert rows[0]["gail_weight"] == 0.5  # success schedule, no evaluation yet: 0.5 (1 - 0)
    assert rows[1]["gail_weight"] == pytest.approx(0.5 * (1 - rows[0]["success_rate"]))
    assert json.loads((tmp_path / "r" / "config.json").read_text())["trivial_return"] == -2.0


def test_config_presets_and_overrides():
    assert set(PRESETS) == {"paper", "cpu", "smoke"}
    paper = make_config("paper")
    assert (paper.n_cycles, paper.episodes_per_cycle, paper.n_batches, paper.batch_size) == (50, 40, 40, 5120)
    assert (paper.disc_batches, paper.disc_batch_size, paper.n_test_episodes, paper.layers) == (
        40,
        512,
        100,
        4,
    )
    assert parse_override("gail_mix=add") == ("gail_mix", "add")
    assert parse_override("c-comb=0.3") == ("c_comb", 0.3)
    assert parse_override("require_final_success=true") == ("require_final_success", True)
    with pytest.raises(ValueError, match="unknown config field"):
        parse_override("nope=1")
    with pytest.raises(ValueError, match="not one of"):
        make_config("smoke", gail_mix="mul")
    assert parse_override("precision=bf16") == ("precision", "bf16")
    with pytest.raises(ValueError, match="precision='fp16' is not one of fp32, bf16"):
        make_config("smoke", precision="fp16")
    assert parse_override("q_filter_precision=fp32") == ("q_filter_precision", "fp32")
    assert make_config("smoke").q_filter_precision is None  # the filter as the nets, unless asked
    with pytest.raises(ValueError, match="q_filter_precision='fp16' is not one of fp32, bf16"):
        make_config("smoke", q_filter_precision="fp16")


# -- CLI ------------------------------------------------------------------------------------------------
def test_cli_train_evaluate_compare(tmp_path, capsys):
    def train(out, *extra):
        return main(["train", "--algo", "ddpg-her", "--env", ENV, "--out", str(out), "--preset", "smoke",
                     *extra, "--quiet"])  # fmt: skip

    runs = []
    for seed in (0, 1):
        out = tmp_path / f"ddpg-{seed}"
        assert train(out, "--seed", str(seed), "--epochs", "1") == 0 and (out / "checkpoint.pt").exists()
        runs.append(str(out))
    rc = train(runs[0], "--epochs", "2", "--resume")
    assert rc == 0 and len(list(csv.DictReader(open(tmp_path / "ddpg-0" / "metrics.csv")))) == 2
    rc = main(["train", "--algo", "ddpg-her", "--env", ENV, "--out", runs[0], "--resume", "--quiet"])
    assert rc == 0 and len(list(csv.DictReader(open(tmp_path / "ddpg-0" / "metrics.csv")))) == 2  # finished
    capsys.readouterr()
    # a learning setting or seed given on resume that differs from the run's own is refused, not ignored
    for changed, msg in ((["--set", "gamma=0.9"], "gamma=0.98, not 0.9"), (["--seed", "3"], "seed=0, not 3")):
        assert train(runs[0], "--epochs", "3", "--resume", *changed) == 2
        err = capsys.readouterr().err
        assert msg in err and "keeps its settings" in err and len(err.strip().splitlines()) == 1
    assert len(list(csv.DictReader(open(tmp_path / "ddpg-0" / "metrics.csv")))) == 2  # nothing trained
    # ... while the same settings, a longer budget and other run-only settings resume
    rc = train(runs[0], "--epochs", "3", "--resume", "--seed", "0", "--set", "gamma=0.98", "--threads", "1",
               "--set", "env_workers=1")  # fmt: skip
    assert rc == 0 and len(list(csv.DictReader(open(tmp_path / "ddpg-0" / "metrics.csv")))) == 3
    capsys.readouterr()
    assert main(["evaluate", runs[0], "--episodes", "3"]) == 0
    assert "success_rate" in capsys.readouterr().out
    assert main(["compare", *runs, "--out", str(tmp_path / "cmp")]) == 0
    out = capsys.readouterr().out
    assert "ddpg-her" in out and "2" in out and (tmp_path / "cmp" / "compare.png").exists()
    assert (tmp_path / "cmp" / "summary.csv").exists()


def test_cli_errors_are_one_line(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["train", "--algo", "goal-sagail", "--env", ENV, "--out", str(out), "--preset", "smoke"])
    assert rc == 2 and "pass --demos" in capsys.readouterr().err
    rc = main(["train", "--algo", "ddpg-her", "--env", "Nope-v0", "--out", str(out), "--preset", "smoke"])
    assert rc == 2 and "unknown env id 'Nope-v0'" in capsys.readouterr().err
    out.mkdir()
    (out / "checkpoint.pt").write_bytes(b"\x00garbage")
    rc = main(["train", "--algo", "ddpg-her", "--env", ENV, "--out", str(out), "--preset", "smoke", "--resume"])
    err = capsys.readouterr().err
    assert rc == 2 and "unreadable" in err and len(err.strip().splitlines()) == 1
    assert main(["evaluate", str(tmp_path / "none")]) == 2


def test_record_then_train_from_mcap_demos(tmp_path):
    from teleop.mcap_io import write_episode

    demo_dir = tmp_path / "demos"
    demo_dir.mkdir()
    for k, ep in enumerate(generate_demos(ENV, scripted_expert(ENV), 3, seed=1)):
        write_episode(demo_dir / f"episode_{k:06d}.mcap", ep)
    out = tmp_path / "run"
    assert (
        main(
            [
                "train",
                "--algo",
                "goal-sagail",
                "--env",
                ENV,
                "--demos",
                str(demo_dir),
                "--out",
                str(out),
                "--preset",
                "smoke",
                "--quiet",
            ]
        )
        == 0
    )
    assert main(["evaluate", str(out), "--episodes", "2", "--record", str(tmp_path / "rec")]) == 0
    assert len(list((tmp_path / "rec").glob("*.mcap"))) == 2


def test_generate_demos_keeps_only_successful_episodes():
    kept = generate_demos(ENV, scripted_expert(ENV), 3, seed=0, min_hold_steps=5)
    assert len(kept) == 3
    for ep in kept:
        assert ep.successes[-1] and ep.metadata["max_hold_steps"] > 5 and ep.metadata["env_id"] == ENV
        assert ep.observations.shape == (21, 3) and ep.desired_goals.shape == (20, 3)
    still = generate_demos(ENV, lambda o, ag, g: np.zeros((len(o), 3)), 3, seed=0, max_attempts=6)
    assert len(still) <= 1  # a policy that never moves succeeds only where the goal starts within reach


@pytest.mark.skipif(importlib.util.find_spec("gymnasium_robotics") is None, reason="gymrobotics extra absent")
@pytest.mark.parametrize("env_id", ["FetchReach-v4", "HandManipulateBlockRotateZ-v1"])
def test_gymnasium_robotics_envs_train_by_id(tmp_path, env_id):
    import warnings

    from learner.envs import env_info, make_env
    from learner.rollout import rollout_episodes

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = make_env(env_id)
    info = env_info(env, env_id)
    assert info.family.kind == ("position" if env_id.startswith("Fetch") else "rotation")
    rng = np.random.default_rng(0)
    batch = rollout_episodes([env], info.horizon, lambda o, ag, g: rng.uniform(-1, 1, (1, info.act_dim)), [1])
    env.close()
    cfg = make_config("smoke", algo="goal-sagail", env_id=env_id, out=str(tmp_path / "r"), epochs=1)
    rows = train(cfg, demos=[batch.to_episode(0, env_id, 1)]).metrics
    assert rows[-1]["env_steps"] == 4 * info.horizon


def test_a_validated_config_is_frozen():
    cfg = make_config("smoke")
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.epochs = 3
    assert dataclasses.replace(cfg, epochs=3).epochs == 3 and cfg.epochs == 2


def test_on_epoch_sees_each_row_once_it_is_stored(tmp_path):
    """The hook `sagail sweep` reports progress through: one call an epoch, after checkpoint and metrics.csv
    hold that epoch, with the row metrics.csv gets; a resumed run calls it for its new epochs only."""
    from learner.runs import read_checkpoint, read_metrics

    seen = []

    def on_epoch(row):
        assert read_checkpoint(tmp_path / "run")["epoch"] == row["epoch"] == len(read_metrics(tmp_path / "run"))
        seen.append(row)

    res = train(_cfg(tmp_path, "run", algo="ddpg-her", epochs=1), on_epoch=on_epoch)
    train(_cfg(tmp_path, "run", algo="ddpg-her", epochs=2), resume=True, on_epoch=on_epoch)
    assert [r["epoch"] for r in seen] == [1, 2] and seen[0] == res.metrics[0]


def test_resume_takes_its_length_from_epochs_or_set_epochs_else_keeps_its_own(tmp_path):
    """`--resume` without a length keeps the run's own; `--epochs N` and `--set epochs=N` both extend it."""
    out = str(tmp_path / "run")
    base = ["train", "--algo", "ddpg-her", "--env", ENV, "--preset", "smoke", "--out", out, "--quiet"]
    assert main([*base, "--epochs", "1"]) == 0
    assert main([*base, "--resume"]) == 0 and len(_rows(tmp_path / "run")) == 1
    assert main([*base, "--resume", "--set", "epochs=2"]) == 0 and len(_rows(tmp_path / "run")) == 2
    assert main([*base, "--resume", "--epochs", "3"]) == 0 and len(_rows(tmp_path / "run")) == 3
