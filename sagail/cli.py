"""`sagail`: one console entry point, a thin layer over the importable API.

Each subcommand lives in its own module (imported lazily, so `sagail --help` does not load torch) with
`add_arguments(parser)` and `run(args) -> int`. Errors the user can fix exit 2 with one line. Ctrl-C (exit
130) and SIGTERM (exit 143: `kill`, a batch scheduler's preemption) stop a command the same way, through
the paths that keep what is stored: the trainer's last checkpoint, the recorder's finished episodes.

One error boundary: the project's errors (`UserError`, and the ValueError family its layers raise) and
OSError (with the path and the cause: no space, read-only, exists) are one line and exit 2; anything else
is a bug, one line saying so and exit 1, with the traceback under `--debug` or SAGAIL_DEBUG=1.
"""

from __future__ import annotations

import argparse
import importlib
import os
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
    "sweep": ("sagail.sweep", "a method x seed x setting grid on Ray (this machine or a cluster)"),
    "demo": ("sagail.demo", "the quickstart: the whole pipeline on embedded defaults"),
    "export": ("sagail.export", "export a demo folder as a Minari dataset"),
}


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C would be: a job started in the background ignores SIGINT (the shell sets
    it so), which leaves `kill` as the way to stop it, and it must not lose more than Ctrl-C does."""


_sigterm = threading.Event()  # set on SIGTERM: a library may re-raise Terminated as a plain KeyboardInterrupt


def _raise_terminated(signum, frame):
    _sigterm.set()
    raise Terminated


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("goal-sagail")
    except PackageNotFoundError:  # a source checkout on sys.path
        return "0+unknown"


def build_parser(argv: list[str]) -> tuple[argparse.ArgumentParser, dict]:
    parser = argparse.ArgumentParser(prog="sagail", description=__doc__.splitlines()[0])
    parser.add_argument("--debug", action="store_true", help="show the traceback of an internal error")
    parser.add_argument("--version", action="version", version=f"sagail {_version()}", help="print the version")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    modules = {}
    wanted = next((a for a in argv if not a.startswith("-")), None)
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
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
    debug = bool(getattr(args, "debug", False)) or os.environ.get("SAGAIL_DEBUG", "") not in ("", "0")
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _raise_terminated) if in_main_thread else None
    _sigterm.clear()
    try:
        return int(modules[args.command].run(args) or 0)
    except KeyboardInterrupt as exc:  # Ray's wait turns the Terminated it catches into a KeyboardInterrupt
        if isinstance(exc, Terminated) or _sigterm.is_set():
            print(f"sagail {args.command}: terminated (SIGTERM)", file=sys.stderr)
            return 143
        print(f"sagail {args.command}: interrupted", file=sys.stderr)
        return 130
    except (UserError, ValueError, OSError) as exc:
        if debug:
            raise
        print(f"sagail {args.command}: error: {error_line(exc)}", file=sys.stderr)
        return 2
    except Exception as exc:
        if debug:
            raise
        why = (str(exc).strip().splitlines() or [""])[0][:200]
        print(f"sagail {args.command}: internal error ({type(exc).__name__}: {why}); rerun with --debug or "
              f"SAGAIL_DEBUG=1 for the traceback", file=sys.stderr)  # fmt: skip
        return 1
    finally:
        if in_main_thread:
            signal.signal(signal.SIGTERM, previous)


def error_line(exc: BaseException) -> str:
    """One line for a user-fixable error; an OSError names its path and its cause (strerror: "No space
    left on device", "Read-only file system", "File exists"), not Python's `[Errno N]` repr."""
    if isinstance(exc, OSError) and exc.strerror:
        paths = " -> ".join(str(p) for p in (exc.filename, exc.filename2) if p is not None)
        return f"{paths}: {exc.strerror}" if paths else exc.strerror
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


if __name__ == "__main__":
    sys.exit(main())
