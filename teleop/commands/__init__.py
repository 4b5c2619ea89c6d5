"""One module per `sagail` subcommand: each has `add_arguments(parser)` and `run(args) -> int`."""
