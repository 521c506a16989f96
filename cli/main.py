"""Entry point of the ``suction`` command.

Library errors (``SuctionError``) become one line on stderr and exit code 1; warnings become one
line each. Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import shlex
import sys
import warnings
from typing import Annotated

import typer

from cli import collect, dataset, episode, learn, rosbag, train
from cli.console import err
from suction_data import SuctionError, __version__

app = typer.Typer(
    name="suction",
    help="Self-supervised suction grasp learning: record pick attempts, build datasets, train.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
app.add_typer(episode.app, name="episode")
app.command("collect")(collect.collect)
app.command("replay")(collect.replay)
app.command("import-rosbag")(rosbag.import_bag)
app.add_typer(dataset.app, name="dataset")
app.command("build-dataset")(dataset.build)
app.add_typer(train.app, name="train")
app.command("learn")(learn.learn)
app.command("report")(learn.report)
app.command("evaluate")(learn.evaluate)
app.command("benchmark")(learn.benchmark)
app.command("detect")(learn.detect)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"suction-toolkit {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Show the version.")
    ] = False,
) -> None:
    """Self-supervised suction grasp learning in dense clutter (FRE-Net + SGPA-Net)."""


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:  # type: ignore[no-untyped-def]
    err.print(f"warning: {message}", markup=False)


#: Commands that continue where they stopped: rerun as they were (``again``), or with
#: ``--resume`` added (``switch``). Everything they finished is kept.
_RESUMES = {"learn": "again", "train": "again", "build-dataset": "again", "evaluate": "again", "benchmark": "again",
            "collect": "switch", "replay": "switch"}  # fmt: skip


def interrupted_line(argv: list[str]) -> str:
    """The one line a Ctrl-C prints: how to go on, for a command that can."""
    how = _RESUMES.get(next((a for a in argv if not a.startswith("-")), ""))
    if how is None:
        return "interrupted"
    again = ["suction", *argv, *(["--resume"] if how == "switch" and "--resume" not in argv else [])]
    return f"interrupted; what was finished is kept, continue with: {shlex.join(again)}"


def main(argv: list[str] | None = None) -> None:
    """Run the CLI; exits with 0 on success, 1 on a toolkit error, 2 on a usage error."""
    try:
        with warnings.catch_warnings():
            # Every warning of the toolkit matters to the user: show each one, as one line.
            warnings.simplefilter("default")
            warnings.showwarning = _show_warning
            app(args=argv, prog_name="suction")
    except SuctionError as exc:
        err.print(f"error: {exc}", markup=False)
        sys.exit(1)
    except OSError as exc:
        # A path the user gave that the file system refuses (a file where a folder must be, a
        # folder where a file must be, no permission): its name and the reason, not a traceback.
        if exc.filename is None:
            raise
        err.print(f"error: {exc.filename}: {exc.strerror or exc}", markup=False)
        sys.exit(1)
    except KeyboardInterrupt:
        err.print(interrupted_line(sys.argv[1:] if argv is None else argv), markup=False)
        sys.exit(130)
    except SystemExit as exc:
        # Typer turns a Ctrl-C inside a command into exit code 130 itself (the interrupt is the
        # cause of the ``Exit`` it raises): say how to go on here too.
        if exc.code == 130 and isinstance(getattr(exc.__context__, "__cause__", None), KeyboardInterrupt):
            err.print(interrupted_line(sys.argv[1:] if argv is None else argv), markup=False)
        raise


if __name__ == "__main__":
    main()
