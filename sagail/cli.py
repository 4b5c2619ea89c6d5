"""`sagail`: one console entry point, a thin layer over the importable API.

Each subcommand lives in its own module (imported lazily, so `sagail --help` does not load torch) with
`add_arguments(parser)` and `run(args) -> int`. Errors the user can fix exit 2 with one line. Ctrl-C (exit
130) and SIGTERM (exit 143: `kill`, a batch scheduler's preemption) stop a command the same way, through
the paths that keep what is stored: the trainer's last checkpoint, the recorder's finished episodes.
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
import threading

from sagail.errors import UserError

COMMANDS: dict[str, tuple[str, str]] = {
    "record": ("sagail.record", "record demos from a hand source into MCAP files"),
    "retarget": ("sagail.retarget", "turn a hand recording into a joint-stream file"),
    "replay": ("sagail.replay", "replay demos in rerun"),
    "analyze": ("sagail.analyze", "the demo-distribution analysis"),
    "train": ("sagail.train", "train DDPG+HER, DDPGfD+HER, Goal-GAIL or Goal-SAGAIL"),
    "evaluate": ("sagail.evaluate", "evaluate a trained run"),
    "compare": ("sagail.compare", "compare runs: learning curves and a table"),
    "demo": ("sagail.demo", "the quickstart: the whole pipeline on embedded defaults"),
}


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C would be: a job started in the background ignores SIGINT (the shell sets
    it so), which leaves `kill` as the way to stop it, and it must not lose more than Ctrl-C does."""


def _raise_terminated(signum, frame):
    raise Terminated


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
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _raise_terminated) if in_main_thread else None
    try:
        return int(modules[args.command].run(args) or 0)
    except Terminated:
        print(f"sagail {args.command}: terminated (SIGTERM)", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print(f"sagail {args.command}: interrupted", file=sys.stderr)
        return 130
    except (UserError, FileNotFoundError, ValueError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"sagail {args.command}: error: {msg}", file=sys.stderr)
        return 2
    finally:
        if in_main_thread:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
