"""`sagail`: one console entry point, a thin layer over the importable API.

Each subcommand lives in its own module (imported lazily, so `sagail --help` does not load torch) with
`add_arguments(parser)` and `run(args) -> int`. Errors the user can fix exit 2 with one line.
"""

from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS: dict[str, tuple[str, str]] = {
    "record": ("teleop.commands.record", "record demos from a hand source into MCAP files"),
    "retarget": ("teleop.commands.retarget", "turn a hand recording into a joint-stream file"),
    "replay": ("teleop.commands.replay", "replay demos in rerun"),
    "analyze": ("teleop.commands.analyze", "the demo-distribution analysis"),
    "train": ("learner.commands.train", "train DDPG+HER, DDPGfD+HER, Goal-GAIL or Goal-SAGAIL"),
    "evaluate": ("learner.commands.evaluate", "evaluate a trained run"),
    "compare": ("learner.commands.compare", "compare runs: learning curves and a table"),
    "demo": ("teleop.commands.demo", "the quickstart: the whole pipeline on embedded defaults"),
}


class UserError(Exception):
    """A problem with the user's input: printed as one line, exit status 2."""


def build_parser(argv: list[str]) -> tuple[argparse.ArgumentParser, dict]:
    parser = argparse.ArgumentParser(prog="sagail", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    modules = {}
    wanted = next((a for a in argv if not a.startswith("-")), None)
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name == wanted:  # import only the module that will run
            mod = importlib.import_module(module)
            mod.add_arguments(p)
            modules[name] = mod
    return parser, modules


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser, modules = build_parser(argv)
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return int(modules[args.command].run(args) or 0)
    except KeyboardInterrupt:
        print(f"sagail {args.command}: interrupted", file=sys.stderr)
        return 130
    except (UserError, FileNotFoundError, ValueError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"sagail {args.command}: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
