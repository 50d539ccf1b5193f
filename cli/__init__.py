"""The `companion` command: one parser gathering every room's subcommands (cli/main.py).

The top of the dependency order: it may import every room, and no room imports it.
"""
