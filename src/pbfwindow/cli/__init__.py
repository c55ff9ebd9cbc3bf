"""The `pbfwindow` command line (main.py) and its subcommands (commands/)."""
