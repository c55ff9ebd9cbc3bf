"""CLI subcommands, discovered by pbfwindow.cli.main (one module per command)."""
