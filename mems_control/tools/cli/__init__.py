"""Subcommands of the `mems` command line (`mems_control.tools.cli.main`)."""
