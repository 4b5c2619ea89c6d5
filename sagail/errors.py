"""The one error a subcommand raises for input the user can fix (kept apart from `cli`, which imports the
subcommands, so a subcommand never imports its dispatcher)."""


class UserError(Exception):
    """A problem with the user's input: printed as one line, exit status 2."""
