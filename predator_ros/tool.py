"""One pattern for every `predator-ros` tool: a typer command declared in the tool's own module.

    def command(seed: Annotated[int, typer.Option(help="world seed")] = 0) -> int:
        ...

    main = tool(command, lists=("--sequences",))

`main(argv) -> int` parses `argv` as `predator-ros NAME` does (cli.py hands it the arguments, --help too;
the tests, replay/demo.py and launchless_scripts/ call it). `lists` names the options that take several
values after one flag (`--sequences 07 08 09`, as the docs and scripts write them; click wants the flag
before each value): they are spread out before parsing, and a flag with no value gives an empty string.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from contextvars import ContextVar
from pathlib import Path

import typer

_ARGV: ContextVar[list[str]] = ContextVar("argv")


def spread_lists(argv: Sequence[str], lists: Sequence[str]) -> list[str]:
    """`--opt a b` -> `--opt a --opt b` for the options in `lists`; `--opt` with no value -> `--opt=`."""
    out, current, given = [], None, 0
    for arg in argv:
        is_flag = arg.startswith("--") or (arg.startswith("-") and not arg[1:2].isdigit() and arg != "-")
        if current is not None and not is_flag:
            out += [current, arg]
            given += 1
            continue
        if current is not None and not given:
            out.append(f"{current}=")
        current, given = (arg, 0) if arg in lists else (None, 0)
        if current is None:
            out.append(arg)
    if current is not None and not given:
        out.append(f"{current}=")
    return out


def tool(function: Callable, lists: Sequence[str] = (), help: str | None = None) -> Callable[..., int]:
    """`main(argv=None, prog_name=None) -> int` of a typer command function (its return value, 0 for None).
    Usage errors exit 2."""
    app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    app.command(help=help or sys.modules[function.__module__].__doc__)(function)
    command = typer.main.get_command(app)

    def main(argv: Sequence[str] | None = None, prog_name: str | None = None) -> int:
        argv = sys.argv[1:] if argv is None else list(argv)
        given = _ARGV.set(argv)
        try:
            result = command.main(
                args=spread_lists(argv, lists), prog_name=prog_name or Path(sys.argv[0]).name, standalone_mode=False
            )
        except typer.Exit as done:
            return done.exit_code
        except typer.TyperException as error:  # a usage error
            error.show()
            raise SystemExit(error.exit_code) from None
        except typer.Abort:
            raise SystemExit(1) from None
        finally:
            _ARGV.reset(given)
        return result if isinstance(result, int) else 0

    main.command = command
    main.lists = lists
    return main


def parse(main: Callable[..., int], argv: Sequence[str]) -> dict:
    """The parameters a `tool` main would call its command with for `argv`, without calling it."""
    context = main.command.make_context(main.command.name, spread_lists(argv, main.lists))
    return dict(context.params)


def given_argv() -> list[str]:
    """The arguments the running command was given, as typed (what a benchmark's report shows)."""
    return list(_ARGV.get())


def chosen(given: Sequence[str] | None, choices: Sequence[str] = (), option: str = "") -> list[str]:
    """A list option's values without the empty one of a flag given no value (`--methods` alone), each
    one of `choices` when given (typer has no list of choices)."""
    kept = [value for value in given or [] if value != ""]
    unknown = [value for value in kept if choices and value not in choices]
    if unknown:
        raise typer.BadParameter(f"{', '.join(unknown)}: choose from {', '.join(choices)}", param_hint=option)
    return kept
