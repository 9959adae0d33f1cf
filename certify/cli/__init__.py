"""The ``certify`` command line (typer + rich).

Each command lives in a module of this package named for it and registers itself
on ``app`` through ``COMMANDS``. Errors in the user's input end the command with
one line on stderr and exit status 2, never a traceback.
"""

from __future__ import annotations

import importlib
import os
import sys

import typer

from certify.cli.common import err_console

app = typer.Typer(
    name="certify",
    help="Certificate-guided evaluation of RL generalization on inductive reachability task families.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)



def _version(value: bool) -> None:
    if value:
        from certify import __version__

        typer.echo(f"certify {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="print the version"),
) -> None:
    """Certificate-guided evaluation of RL generalization on inductive reachability task families."""


# modules of this package that define commands (each has ``register(app)``)
COMMANDS = ["rollout", "plan", "train", "check", "train_agent", "verify", "compare", "demo", "repair"]


def _register() -> None:
    for name in COMMANDS:
        importlib.import_module(f"certify.cli.{name}").register(app)


_register()


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit status."""
    from certify.errors import CertifyError

    try:
        result = app(args=argv, standalone_mode=False, prog_name="certify")
        return int(result or 0)
    except typer.Exit as e:  # --help, typer.Exit
        return int(e.exit_code or 0)
    except typer.Abort:
        err_console.print("certify: aborted")
        return 130
    except typer.TyperException as e:  # usage errors: one line (help text when no arguments), exit 2
        if type(e).__name__ == "NoArgsIsHelpError":
            err_console.print(e.format_message(), highlight=False, markup=False)
            return 2
        msg = " ".join(e.format_message().split())
        err_console.print(f"certify: error: {msg}", highlight=False, markup=False, soft_wrap=True)
        return 2
    except (CertifyError, ValueError, OSError, KeyError) as e:
        if os.environ.get("CERTIFY_DEBUG"):  # developers: see the traceback
            raise
        msg = str(e) if str(e) else type(e).__name__
        err_console.print(f"certify: error: {msg}", highlight=False, markup=False, soft_wrap=True)
        return 2


def run() -> None:  # pragma: no cover - console script
    sys.exit(main())
