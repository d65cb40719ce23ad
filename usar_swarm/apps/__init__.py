"""The applications a user runs, on top of the base and the process packages: the CLI, the
launcher and run watcher, evals, experiments, the benchmark and the PettingZoo env.
"""
