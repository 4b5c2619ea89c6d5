"""The demo-distribution analysis: exact numbers on crafted sets, the files it writes, bad input."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from sagail.cli import main
from shadowhand_env.rotations import from_axis_angle
from teleop.analyze import (
    GOAL_DISTANCE_BIN_EDGES,
    POSITION,
    POSITION_BIN_EDGES,
    analyze,
    analyze_episodes,
    format_report,
    goal_distance_density,
    hold_arrays,
    session_report,
)
from teleop.episodes import Episode
from teleop.hold import hold_stats
from teleop.mcap_io import write_episode

WIDTHS = np.diff(GOAL_DISTANCE_BIN_EDGES)
DEG = math.pi / 180


def crafted(theta: float, successes, axis=(0.0, 0.0, 1.0)) -> Episode:
    """An episode whose block starts `theta` rad from its goal (about `axis`), with the given successes."""
    q0 = from_axis_angle(np.asarray(axis, float), theta)
    goal = np.array([0.0, 0.0, 0.05, 1.0, 0.0, 0.0, 0.0])
    return constant_goal_episode(np.r_[0.0, 0.0, 0.05, q0], goal, successes, "ShadowHandBlockRotateZ-v0", 61, 54, 20)


def constant_goal_episode(ag0, goal, successes, env_id: str, obs_dim: int, ag_at: int, act_dim: int) -> Episode:
    """An episode that sits at achieved goal `ag0` (also written into the observation at `ag_at`)."""
    s = np.asarray(successes, dtype=bool)
    T = len(s)
    ag = np.tile(ag0, (T + 1, 1))
    obs = np.zeros((T + 1, obs_dim))
    obs[:, ag_at : ag_at + ag.shape[1]] = ag
    return Episode(
        observations=obs,
        achieved_goals=ag,
        desired_goals=np.tile(goal, (T, 1)),
        actions=np.zeros((T, act_dim)),
        rewards=s.astype(float) - 1.0,
        successes=s,
        metadata={"env_id": env_id, "seed": 0},
    )


# theta (deg, at bin centres or inside a bin), success pattern -> known numbers
SET_A = [
    (7.5, [0, 1, 1, 0, 1, 1, 1, 0, 0, 0]),  # bin 0; at goal 5/10, longest 3, first 1
    (7.5, [0] * 10),  # bin 0; never
    (22.5, [1] * 5),  # bin 1; 5/5, longest 5, first 0
    (100.0, [0, 0, 0, 1]),  # bin 6 (90-105); 1/4, longest 1, first 3
]
SET_B = [(170.0, [0, 1, 0, 1, 1, 1, 1, 1, 1, 0]), (179.0, [1, 1, 0, 0])]  # bin 11 twice


def episodes(spec):
    return [crafted(d * DEG, s) for d, s in spec]


def write_set(folder, spec):
    return write_episodes(folder, episodes(spec))


def write_episodes(folder, eps, start=0):
    folder.mkdir(parents=True, exist_ok=True)
    for i, ep in enumerate(eps, start):
        write_episode(folder / f"episode_{i:04d}.mcap", ep, {"created": "2025-01-01T00:00:00Z"})
    return folder


def test_density_and_per_episode_numbers_are_exact():
    a = analyze_episodes(episodes(SET_A), name="a")
    np.testing.assert_allclose(a.goal_distance, np.array([7.5, 7.5, 22.5, 100.0]) * DEG, atol=1e-12)
    counts = np.zeros(12)
    counts[[0, 1, 6]] = [2, 1, 1]
    np.testing.assert_allclose(goal_distance_density(a.goal_distance), counts / (4 * WIDTHS), rtol=1e-13)
    assert np.sum(goal_distance_density(a.goal_distance) * WIDTHS) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(a.time_at_goal_fraction, [0.5, 0.0, 1.0, 0.25])
    assert a.longest_hold.tolist() == [3, 0, 5, 1]
    assert a.first_success_step.tolist() == [1, -1, 0, 3]
    assert a.length.tolist() == [10, 10, 5, 4]


def test_bin_edges_are_fixed_and_pi_counts():
    assert len(GOAL_DISTANCE_BIN_EDGES) == 13
    assert GOAL_DISTANCE_BIN_EDGES[0] == 0.0 and GOAL_DISTANCE_BIN_EDGES[-1] == pytest.approx(math.pi)
    np.testing.assert_allclose(WIDTHS, math.pi / 12)
    dens = goal_distance_density([math.pi, 0.0])
    assert dens[0] == 1 / (2 * WIDTHS[0]) and dens[-1] == 1 / (2 * WIDTHS[-1])
    assert dens[1:-1].tolist() == [0.0] * 10
    assert goal_distance_density([]).tolist() == [0.0] * 12


def test_hold_arrays_agree_with_the_hold_filter():
    rng = np.random.default_rng(0)
    seqs = [rng.random(int(n)) < p for n, p in zip(rng.integers(0, 40, 200), rng.random(200), strict=True)]
    lengths, counts, longest, first = hold_arrays(seqs)
    for i, s in enumerate(seqs):
        st = hold_stats(s)
        assert (lengths[i], counts[i], longest[i]) == (st.length, st.success_steps, st.max_hold_steps)
        assert first[i] == (-1 if st.first_success_step is None else st.first_success_step)


def test_analyze_writes_summary_and_png(tmp_path, capsys):
    a = write_set(tmp_path / "human", SET_A)
    b = write_set(tmp_path / "agent", SET_B)
    out = tmp_path / "out"
    assert main(["analyze", str(a), str(b), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "human" in text and "agent" in text and "6 episodes" in text
    summary = json.loads((out / "summary.json").read_text())
    assert (out / "distribution.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # top level: all sets combined; per set under "sets", in the order given
    assert summary["episodes"] == 6
    assert summary["goal_distance_bin_edges"] == pytest.approx(GOAL_DISTANCE_BIN_EDGES.tolist())
    assert summary["goal_distance_counts"] == [2, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 2]
    assert summary["mean_time_at_goal_fraction"] == pytest.approx((0.5 + 0 + 1 + 0.25 + 0.7 + 0.5) / 6)
    human, agent = summary["sets"]
    assert human["name"] == "human" and human["episodes"] == 4
    counts = np.array([2, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(human["goal_distance_density"], counts / (4 * WIDTHS), rtol=1e-13)
    assert human["mean_time_at_goal_fraction"] == pytest.approx(1.75 / 4)
    assert human["mean_longest_hold"] == pytest.approx(9 / 4)
    assert human["mean_first_success_step"] == pytest.approx(4 / 3)  # over the 3 that reached it
    assert human["mean_length"] == pytest.approx(29 / 4)
    assert human["reached_fraction"] == pytest.approx(0.75)
    assert agent["mean_time_at_goal_fraction"] == pytest.approx(0.6)
    assert agent["mean_longest_hold"] == pytest.approx(4.0)
    rows = human["episode_stats"]
    assert [r["first_success_step"] for r in rows] == [1, None, 0, 3]
    assert [r["longest_hold"] for r in rows] == [3, 0, 5, 1]
    assert summary["errors"] == []


def test_single_set_top_level_is_that_set(tmp_path):
    a = write_set(tmp_path / "human", SET_A)
    summary = analyze([a], tmp_path / "out", plot=False)
    assert summary["episodes"] == 4 and summary["top_level"] == "the one set"
    assert summary["mean_time_at_goal_fraction"] == pytest.approx(1.75 / 4)
    assert summary["goal_distance_density"] == summary["sets"][0]["goal_distance_density"]


def test_session_kept_rate_per_bin(tmp_path):
    folder = write_set(tmp_path / "rec", SET_A)
    attempts = [
        {"attempt": 0, "kept": True, "file": "episode_0000.mcap"},  # bin 0 (from the file)
        {"attempt": 1, "kept": False, "file": None, "goal_distance": 10 * DEG},  # bin 0
        {"attempt": 2, "kept": True, "file": "episode_0001.mcap"},  # bin 0
        {"attempt": 3, "kept": False, "file": None, "goal_distance": 20 * DEG},  # bin 1
        {"attempt": 4, "kept": True, "file": "episode_0002.mcap"},  # bin 1
        {"attempt": 5, "kept": True, "file": "episode_0003.mcap"},  # bin 6
        {"attempt": 6, "kept": False, "file": None, "goal_distance": 3.0},  # bin 11
    ]
    session = {"attempted": 7, "kept": 4, "rejected": 3, "episodes": attempts, "rejection_reasons": {"x": 3}}
    (folder / "session.json").write_text(json.dumps(session))
    summary = analyze([folder], tmp_path / "out", plot=False)
    s = summary["session"]
    assert s["kept_rate"] == pytest.approx(4 / 7)
    assert s["attempted_per_bin"] == [3, 2, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]
    assert s["kept_per_bin"] == [2, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0]
    rates = s["kept_rate_per_bin"]
    assert rates[0] == pytest.approx(2 / 3) and rates[1] == 0.5 and rates[6] == 1.0 and rates[11] == 0.0
    assert rates[2] is None
    assert "kept 4/7" in format_report(summary)
    # without distances for the rejected attempts: the overall rate only, and a note saying why
    a = analyze_episodes(episodes(SET_A))
    plain = session_report({"attempted": 2, "kept": 1, "episodes": [{"kept": False}, {"kept": True}]}, a)
    assert plain["kept_rate"] == 0.5 and plain["kept_rate_per_bin"] is None and "note" in plain


def test_empty_folder_is_a_one_line_error(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["analyze", str(tmp_path / "empty"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("sagail analyze: error: no readable demo files")
    assert not (tmp_path / "o" / "summary.json").exists()


def test_damaged_file_is_named_and_the_rest_analysed(tmp_path, capsys):
    folder = write_set(tmp_path / "mixed", SET_A)
    good = (folder / "episode_0001.mcap").read_bytes()
    (folder / "episode_0001.mcap").write_bytes(good[: len(good) // 2])  # cut short
    (folder / "episode_0009.mcap").write_text("this is not an MCAP file\n")
    assert main(["analyze", str(folder), "--out", str(tmp_path / "o")]) == 0
    captured = capsys.readouterr()
    lines = [ln for ln in captured.err.splitlines() if "skipped" in ln]
    assert len(lines) == 2
    assert any("episode_0001.mcap" in ln for ln in lines)
    assert any("episode_0009.mcap" in ln and "not an MCAP file" in ln for ln in lines)
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["episodes"] == 3
    assert {e["file"].rsplit("/", 1)[-1] for e in summary["errors"]} == {
        "episode_0001.mcap",
        "episode_0009.mcap",
    }
    assert [r["longest_hold"] for r in summary["sets"][0]["episode_stats"]] == [3, 5, 1]


def test_non_mcap_file_is_a_one_line_error(tmp_path, capsys):
    bad = tmp_path / "notes.mcap"
    bad.write_text("hello")
    assert main(["analyze", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert any("not an MCAP file" in ln for ln in err)
    assert err[-1].startswith("sagail analyze: error:") and "\n" not in err[-1]


def test_missing_folder_is_a_one_line_error(tmp_path, capsys):
    assert main(["analyze", str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2
    assert "no such file or folder" in capsys.readouterr().err


# ------------------------------------------------------------------------------ position goals (Fetch)

POS_WIDTHS = np.diff(POSITION_BIN_EDGES)
FETCH_GOAL = np.array([1.3, 0.75, 0.42])

# d (m, inside a bin), success pattern -> known numbers
POS_SET = [
    (0.010, [0, 1, 1, 0, 1, 1, 1, 0, 0, 0]),  # bin 0 (0-2.5 cm); at goal 5/10, longest 3, first 1
    (0.030, [0] * 10),  # bin 1 (2.5-5 cm); never
    (0.040, [1] * 5),  # bin 1; 5/5, longest 5, first 0
    (0.130, [0, 0, 0, 1]),  # bin 5 (12.5-15 cm); 1/4, longest 1, first 3
    (0.500, [1, 1, 0, 0]),  # beyond 30 cm: counted in bin 11; 2/4, longest 2, first 0
]
POS_COUNTS = [1, 2, 0, 0, 0, 1, 0, 0, 0, 0, 0, 1]


def crafted_position(d: float, successes, direction=(0.6, 0.8, 0.0)) -> Episode:
    """A FetchPush-like episode whose object starts `d` m from its 3-d goal, with the given successes."""
    start = FETCH_GOAL + d * np.asarray(direction)
    return constant_goal_episode(start, FETCH_GOAL, successes, "FetchPush-v4", 25, 3, 4)


def write_position_set(folder, spec, start=0):
    return write_episodes(folder, [crafted_position(d, s) for d, s in spec], start)


def test_position_goals_land_in_their_bins_and_hold_numbers_are_exact():
    a = analyze_episodes([crafted_position(d, s) for d, s in POS_SET], name="fetch")
    assert a.family is POSITION
    np.testing.assert_allclose(a.goal_distance, [d for d, _ in POS_SET], atol=1e-12)  # true value, unclipped
    assert len(POSITION_BIN_EDGES) == 13 and POSITION_BIN_EDGES[-1] == pytest.approx(0.30)
    np.testing.assert_allclose(POS_WIDTHS, 0.025)
    dens = goal_distance_density(a.goal_distance, POSITION_BIN_EDGES)
    np.testing.assert_allclose(dens, np.array(POS_COUNTS) / (5 * POS_WIDTHS), rtol=1e-13)
    assert np.sum(dens * POS_WIDTHS) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(a.time_at_goal_fraction, [0.5, 0.0, 1.0, 0.25, 0.5])
    assert a.longest_hold.tolist() == [3, 0, 5, 1, 2]
    assert a.first_success_step.tolist() == [1, -1, 0, 3, 0]
    assert a.length.tolist() == [10, 10, 5, 4, 4]


def test_position_cli_writes_summary_and_png(tmp_path, capsys):
    folder = write_position_set(tmp_path / "fetch-push", POS_SET)
    out = tmp_path / "out"
    assert main(["analyze", str(folder), "--out", str(out), "--per-episode"]) == 0
    text = capsys.readouterr().out
    assert "goal distance [cm]" in text and "(density, 1/m)" in text and "27.5 - 30.0+" in text
    assert "d [cm]" in text and "50.000" in text  # per-episode rows: the true distance, in cm
    assert (out / "distribution.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["goal_family"] == "position" and summary["distance_unit"] == "m"
    assert summary["sets"][0]["goal_family"] == "position"
    assert summary["goal_distance_bin_edges"] == pytest.approx(POSITION_BIN_EDGES.tolist())
    assert summary["goal_distance_counts"] == POS_COUNTS
    assert sum(np.multiply(summary["goal_distance_density"], POS_WIDTHS)) == pytest.approx(1.0)
    assert summary["mean_time_at_goal_fraction"] == pytest.approx(2.25 / 5)
    assert summary["mean_longest_hold"] == pytest.approx(11 / 5)
    assert summary["mean_first_success_step"] == pytest.approx(4 / 4)  # over the 4 that reached it
    assert summary["reached_fraction"] == pytest.approx(0.8)
    rows = summary["sets"][0]["episode_stats"]
    assert [r["goal_distance"] for r in rows] == pytest.approx([d for d, _ in POS_SET])


def test_position_session_kept_rate_per_bin(tmp_path):
    folder = write_position_set(tmp_path / "rec", POS_SET[:2])
    attempts = [
        {"kept": True, "file": "episode_0000.mcap"},  # 1 cm: bin 0 (from the file)
        {"kept": True, "file": "episode_0001.mcap"},  # 3 cm: bin 1
        {"kept": False, "file": None, "goal_distance": 0.02},  # bin 0
        {"kept": False, "file": None, "goal_distance": 0.9},  # clipped: bin 11
    ]
    (folder / "session.json").write_text(json.dumps({"attempted": 4, "kept": 2, "episodes": attempts}))
    summary = analyze([folder], tmp_path / "out", plot=False)
    s = summary["session"]
    assert s["attempted_per_bin"] == [2, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1]
    assert s["kept_per_bin"] == [1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
    assert s["kept_rate_per_bin"][0] == 0.5 and s["kept_rate_per_bin"][11] == 0.0
    assert "  0.0 - 2.5 cm: kept 1/2 (50%)" in format_report(summary)


def test_rotation_summary_names_its_family(tmp_path):
    summary = analyze([write_set(tmp_path / "human", SET_A)], tmp_path / "out", plot=False)
    assert (summary["goal_family"], summary["distance_unit"]) == ("rotation", "rad")


def test_mixed_goal_dimensions_are_a_one_line_error(tmp_path, capsys):
    folder = write_set(tmp_path / "mixed", SET_A[:2])  # episode_0000, episode_0001: 7-d
    write_position_set(folder, POS_SET[:1], start=2)  # episode_0002: 3-d
    assert main(["analyze", str(folder), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("sagail analyze: error:") and "episode_0002.mcap" in err[-1]
    assert "3-d position goals in a set of 7-d rotation goals" in err[-1]
    assert not (tmp_path / "o" / "summary.json").exists()
    # another goal size: named too
    ep = crafted_position(0.01, [1, 0])
    odd = Episode(ep.observations, np.zeros((3, 5)), np.zeros((2, 5)), ep.actions, ep.rewards, ep.successes)
    with pytest.raises(ValueError, match=r"odd\[1\]: 5-d achieved / 5-d desired goals"):
        analyze_episodes([ep, odd], name="odd")


def test_sets_of_different_families_are_refused(tmp_path, capsys):
    rot = write_set(tmp_path / "hand", SET_A)
    pos = write_position_set(tmp_path / "fetch", POS_SET)
    assert main(["analyze", str(rot), str(pos), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("sagail analyze: error: sets of different goal families are not comparable")
    assert str(rot) in err[-1] and str(pos) in err[-1]
    assert not (tmp_path / "o" / "summary.json").exists()
