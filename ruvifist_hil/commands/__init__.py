"""Subcommands of the ruvifist-hil CLI, one module each."""
