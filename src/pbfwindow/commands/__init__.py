"""CLI subcommands, discovered by pbfwindow.cli (one module per command)."""
