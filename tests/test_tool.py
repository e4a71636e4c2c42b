"""One CLI library (predator_ros/tool.py): a typer command per tool, `main(argv)` parsing as `predator-ros`
does, list options written as the docs write them (`--sequences 07 08 09`), usage errors exiting 2."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Annotated

import pytest
import typer

from predator_ros.tool import chosen, given_argv, parse, spread_lists, tool

ROOT = Path(__file__).resolve().parents[1]


def command(
    bags: Annotated[list[Path], typer.Argument()],
    sequences: Annotated[list[str], typer.Option()] = ("07", "08"),
    methods: Annotated[list[str] | None, typer.Option()] = None,
    scale: Annotated[float, typer.Option()] = 1.0,
    fast: Annotated[bool, typer.Option("--fast")] = False,
) -> int:
    """A test command: its return value is the exit status."""
    seen.append((bags, sequences, methods, scale, fast, given_argv()))
    return len(bags)


seen: list = []
main = tool(command, lists=("--sequences", "--methods"))


def test_a_list_option_takes_the_values_after_it_until_the_next_option():
    assert spread_lists(["a", "--sequences", "1", "2", "--scale", "-5", "b"], ["--sequences"]) == [
        "a",
        "--sequences",
        "1",
        "--sequences",
        "2",
        "--scale",
        "-5",
        "b",
    ]
    assert spread_lists(["--methods", "--fast"], ["--methods"]) == ["--methods=", "--fast"]
    assert spread_lists(["--methods"], ["--methods"]) == ["--methods="]


def test_main_parses_like_the_cli_and_returns_the_commands_status():
    seen.clear()
    assert main(["x", "y", "--sequences", "09", "10", "--scale", "-0.5", "--fast"]) == 2
    bags, sequences, methods, scale, fast, argv = seen[-1]
    assert bags == [Path("x"), Path("y")] and sequences == ["09", "10"] and methods is None
    assert scale == -0.5 and fast and argv == ["x", "y", "--sequences", "09", "10", "--scale", "-0.5", "--fast"]
    assert main(["x"]) == 1 and seen[-1][1] == ["07", "08"]  # the default list
    assert main(["x", "--methods", "--fast"]) == 1 and chosen(seen[-1][2]) == [] and seen[-1][4]


def test_usage_errors_exit_2_and_help_exits_0(capsys):
    with pytest.raises(SystemExit) as error:
        main(["x", "--unknown"])
    assert error.value.code == 2 and "No such option: --unknown" in capsys.readouterr().err
    with pytest.raises(SystemExit) as error:
        main([])
    assert error.value.code == 2
    assert main(["--help"], prog_name="predator-ros test") == 0
    assert "Usage: predator-ros test [OPTIONS] {bags}..." in capsys.readouterr().out


def test_chosen_refuses_values_outside_the_choices():
    assert chosen(["icp", ""], ("icp", "gicp")) == ["icp"]
    with pytest.raises(typer.BadParameter, match="ndt: choose from icp, gicp"):
        chosen(["ndt"], ("icp", "gicp"), "--methods")


def test_parse_gives_the_parameters_without_running_the_command():
    seen.clear()
    assert parse(main, ["x", "--sequences", "1", "2"])["sequences"] == ["1", "2"] and not seen


def test_predator_ros_replay_help_is_typer_help_of_its_options():
    done = subprocess.run(
        [Path(sys.executable).with_name("predator-ros"), "replay", "--help"],  # the console script
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT), "COLUMNS": "120"},
    )
    assert done.returncode == 0, done.stderr
    assert "Usage: predator-ros replay [OPTIONS] {bag}" in done.stdout
    assert all(option in done.stdout for option in ("--compare", "--drift", "--prior-map", "--no-progress"))
