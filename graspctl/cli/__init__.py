"""The typer command-line interface; one module per subcommand, no algorithms."""
