"""`lmdrepair sim ...` subcommands (virtual cell)."""

import typer

app = typer.Typer(help="Virtual repair cell: synthetic parts, camera renders, ToF scans.", no_args_is_help=True)
