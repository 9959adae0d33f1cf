"""What every command shares: the rich consoles, one-line errors, progress display, option helpers."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Sequence
from functools import partial

from rich.console import Console

from certify.errors import CertifyError
from certify.evaluation import TaskRangeError, task_indices

console = Console()
err_console = Console(stderr=True)


class UsageError(CertifyError):
    """Bad command-line input (exit status 2)."""


def fail(message: str) -> None:
    """Stop the command with one line on stderr and exit status 2."""
    raise UsageError(message)


def tasks_option(model, tasks: str | None, default: Sequence[int] | None = None) -> list[int]:
    """``--tasks`` as task indices (``certify.evaluation.task_indices``); a bad range names the option."""
    try:
        return task_indices(model, tasks, default)
    except TaskRangeError as e:
        fail(f"--tasks: {e}")


@contextlib.contextmanager
def progress_bar(label: str, total: int, enabled: bool = True) -> Iterator[Callable[[int], None] | None]:
    """A rich progress bar over ``total`` items, or None when disabled (not a terminal, or --quiet).

    Yields a callable taking the number of items done so far.
    """
    if not (enabled and show_progress()):
        yield None
        return
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(TextColumn(label), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), console=console,
                  transient=True) as bar:
        task = bar.add_task(label, total=total)
        yield lambda done: bar.update(task, completed=done)


def say(message: str, quiet: bool = False) -> None:
    """A dim progress message on stderr (none with --quiet)."""
    if not quiet:
        err_console.print(f"[dim]{message}[/]")


def callbacks(quiet: bool) -> dict:
    """The library's progress callbacks for a command: ``notify`` (messages) and ``progress`` (bars)."""
    return {"notify": partial(say, quiet=quiet), "progress": partial(progress_bar, enabled=not quiet)}


def comparison_table(runs, threshold: float):
    """Per agent and certificate: test trajectories solved, test tasks passed, violation %, training solved."""
    from rich.table import Table

    from certify.summary import training_label

    table = Table(title=f"test tasks (a task passes at <= {threshold:g} % violations)")
    for col in ("agent", "certificate", "solved", "passed", "violation %", "training solved"):
        table.add_column(col, justify="right", no_wrap=col in ("agent", "certificate"))
    for r in runs:
        for s in r.scores:
            table.add_row(s.agent, s.certificate, f"{s.solved}/{s.trajectories}", f"{s.passed}/{s.tasks}",
                          f"{s.violation_pct:.2f}", training_label(s.solved_all_training, "[red]no *[/]"))
    return table


def show_progress() -> bool:
    """Progress bars only on a terminal."""
    return console.is_terminal
