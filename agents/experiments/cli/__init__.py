"""Command lines that run agents: evaluate, train, the RL study, the digital twin.

Each module has ``main(argv)``, which raises on bad input, and ``cli(argv)``, the entry
point, which turns a user error into one line and exit status 2
(:func:`suction_gym.cli.run`). ``python scripts/<name>.py`` calls the same ``cli``.
"""
