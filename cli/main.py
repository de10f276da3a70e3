"""The ``ovrecon`` command group.

Commands register under the entry-point group ``ovrecon.commands`` (ovrecon's own and
plugins' alike) and are imported only when invoked or listed in ``--help``, so the
group itself imports nothing heavy.
"""

from __future__ import annotations

import logging
import sys
from importlib.metadata import entry_points

import click

from ovrecon import __version__

ENTRY_POINT_GROUP = "ovrecon.commands"
log = logging.getLogger("ovrecon")


class EntryPointGroup(click.Group):
    """A click group that lists and loads its commands from entry points on demand."""

    def _entry_points(self):
        return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}

    def list_commands(self, ctx):
        return sorted(set(super().list_commands(ctx)) | set(self._entry_points()))

    def get_command(self, ctx, name):
        command = super().get_command(ctx, name)
        if command is not None:
            return command
        ep = self._entry_points().get(name)
        if ep is None:
            return None
        try:
            return ep.load()
        except Exception as exc:  # a broken plugin must not take the whole CLI down
            log.error("command %s could not be loaded from %s: %s", name, ep.value, exc)
            return None

    def invoke(self, ctx):
        from ovrecon.errors import OvreconError

        try:
            return super().invoke(ctx)
        except (click.exceptions.ClickException, click.exceptions.Exit, click.exceptions.Abort):
            raise
        except OvreconError as exc:
            if _verbose(ctx):
                raise
            click.echo(f"Error: {_one_line(exc)}", err=True)
            ctx.exit(1)
        except BrokenPipeError:  # `ovrecon info | head`: the reader left; stop quietly, as other tools do
            import os

            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            ctx.exit(141)
        except KeyboardInterrupt:
            if _verbose(ctx):
                raise
            click.echo("Error: interrupted", err=True)
            ctx.exit(130)
        except (Exception, RecursionError, MemoryError) as exc:  # last resort: a bug or an unforeseen input
            if _verbose(ctx):
                raise
            click.echo(f"Error: {type(exc).__name__}: {_one_line(exc)} (run with -v for the traceback)", err=True)
            ctx.exit(1)


def _verbose(ctx) -> bool:
    return bool(ctx.obj and ctx.obj.get("verbose", 0) > 0)


def _one_line(exc: BaseException, limit: int = 500) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


@click.group(cls=EntryPointGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="ovrecon")
@click.option("-v", "--verbose", count=True, help="More log output; tracebacks on errors.")
@click.option("-q", "--quiet", is_flag=True, help="Only warnings and errors.")
@click.pass_context
def cli(ctx, verbose, quiet):
    """Open-vocabulary BEV labels and BEV-aware reconstructions of driving scenes."""
    ctx.ensure_object(dict)
    ctx.obj["verbose"] = verbose
    level = logging.WARNING if quiet else (logging.DEBUG if verbose > 1 else logging.INFO)
    from ovrecon.progress import set_quiet

    set_quiet(quiet)
    logging.basicConfig(level=level, stream=sys.stderr, format="%(levelname)s %(name)s: %(message)s", force=True)


if __name__ == "__main__":
    cli()
