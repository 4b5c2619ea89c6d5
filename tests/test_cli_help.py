"""The command line documents itself: every flag of every subcommand has help, `--version`, the training
settings listed from the dataclass, the registries named in --help, and the one-line refusals."""

import argparse
import dataclasses
import importlib

import pytest

from sagail.cli import COMMANDS, main


@pytest.mark.parametrize("name", list(COMMANDS))
def test_every_option_of_every_subcommand_has_help(name):
    p = argparse.ArgumentParser(prog=f"sagail {name}")
    importlib.import_module(COMMANDS[name][0]).add_arguments(p)
    for action in p._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        assert action.help and action.help != argparse.SUPPRESS, f"sagail {name} {action.option_strings or action.dest}"


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.startswith("sagail ")


def test_train_list_settings_names_every_field(capsys):
    from learner.config import TrainConfig, settings

    rows = settings()
    assert [r[0] for r in rows] == [f.name for f in dataclasses.fields(TrainConfig)]
    assert all(meaning for *_, meaning in rows), [r[0] for r in rows if not r[3]]
    assert dict((n, d) for n, _, d, _ in rows)["gamma"] == "0.98"  # defaults as the dataclass has them
    with pytest.raises(SystemExit) as exc:
        main(["train", "--list-settings"])  # no --algo/--env/--out needed
    out = capsys.readouterr().out
    assert exc.value.code == 0 and all(f.name in out for f in dataclasses.fields(TrainConfig))


def test_help_lists_the_registries(capsys):
    from shadowhand_env import ENV_IDS
    from teleop.sources.synthetic import available_generators

    for cmd in ("record", "train"):
        with pytest.raises(SystemExit):
            main([cmd, "--help"])
        text = " ".join(capsys.readouterr().out.split())
        assert all(env_id in text.replace("- ", "-") for env_id in ENV_IDS), cmd
        if cmd == "record":
            assert all(g in text for g in available_generators()) and "leap-replay" in text


def test_synthetic_without_a_generator_is_a_one_line_error(tmp_path, capsys):
    assert main(["record", "--source", "synthetic", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "needs --generator" in err and "teleoperator" in err
    assert not (tmp_path / "r").exists()


def test_record_progress_eta():
    from teleop.record import eta_text

    assert eta_text(2, 8, 10.0) == "; ETA 0m40s"
    assert eta_text(1, 100, 60.0) == "; ETA 1h40m"
    assert eta_text(0, 5, 1.0) == "" and eta_text(3, None, 1.0) == ""
