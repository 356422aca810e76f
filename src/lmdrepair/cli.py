"""The `lmdrepair` command line. Every stage is a subcommand that reads and writes files."""

from __future__ import annotations

import sys

import typer

from lmdrepair.detect.cli import app as detect_app
from lmdrepair.errors import LmdError
from lmdrepair.inspect.cli import app as inspect_app
from lmdrepair.plan.cli import register as register_plan
from lmdrepair.sim.cli import app as sim_app

app = typer.Typer(
    help="lmdrepair: laser metal deposition repair of revolving parts (mm, degrees, part frame Z = rotation axis).",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
app.add_typer(sim_app, name="sim")
app.add_typer(detect_app, name="detect")
app.add_typer(inspect_app, name="inspect")
register_plan(app)


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the CLI; a :class:`LmdError` becomes one line on stderr and exit 2."""
    try:
        app(args=argv, standalone_mode=False)
    except LmdError as exc:
        typer.echo(f"error: {exc}", err=True)
        return 2
    except typer.Exit as exc:
        return int(exc.exit_code or 0)
    except typer.Abort:
        typer.echo("aborted", err=True)
        return 130
    except Exception as exc:
        # usage errors (typer's bundled click, or click itself in older typer)
        if hasattr(exc, "show") and hasattr(exc, "exit_code"):
            exc.show()
            return int(exc.exit_code)
        raise
    return 0


if __name__ == "__main__":
    sys.exit(main())
