"""`lmdrepair detect ...` subcommands (defect detection)."""

import typer

app = typer.Typer(help="Defect detection: datasets, training, validation, prediction, export.", no_args_is_help=True)
