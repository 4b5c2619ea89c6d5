"""The app: the `sagail` command line, one module per subcommand, above `teleop/` and `learner/`.

Neither wing imports anything from here, so a subcommand may use both (`demo` records and trains) without
either wing knowing the other's commands.
"""
