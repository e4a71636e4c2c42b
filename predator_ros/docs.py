"""`predator-ros docs`: regenerate the generated parts of the documentation; `--check` only reports.

Generated, never edited by hand:
  README.md           the results table, from the benchmark results in docs/data/*.json
  docs/NODE.md        the parameter table, from the node's settings models (node_settings.py)
  config/registrar.yaml  the params file, from the same models
A block in a Markdown file sits between `<!-- generated: NAME ... -->` and `<!-- end: NAME -->`.
tests/test_docs_generated.py fails when any of them is stale.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from predator_ros.benchmarks.results import results_table
from predator_ros.node_settings import registrar_specs
from predator_ros.parameter_table import markdown_table, params_yaml
from predator_ros.tool import tool


def begin_marker(name: str) -> str:
    return f"<!-- generated: {name} (predator-ros docs; do not edit) -->"


def end_marker(name: str) -> str:
    return f"<!-- end: {name} -->"


def with_block(text: str, name: str, content: str) -> str:
    """`text` with its generated block `name` replaced by `content`."""
    head, begin, rest = text.partition(begin_marker(name))
    _, end, tail = rest.partition(end_marker(name))
    if not begin or not end:
        raise ValueError(f"no generated block '{name}' ({begin_marker(name)} ... {end_marker(name)})")
    return f"{head}{begin}\n{content.rstrip()}\n{end}{tail}"


def generated(root: Path) -> dict[Path, str]:
    """Every generated file of the repository at `root`, with the text it should have."""
    specs = registrar_specs()
    readme, node = root / "README.md", root / "docs" / "NODE.md"
    return {
        readme: with_block(readme.read_text(), "results", results_table(root / "docs" / "data")),
        node: with_block(node.read_text(), "parameters", markdown_table(specs)),
        root / "config" / "registrar.yaml": params_yaml(specs),
    }


def stale(root: Path) -> list[Path]:
    return [path for path, text in generated(root).items() if not path.is_file() or path.read_text() != text]


def command(
    check: Annotated[bool, typer.Option("--check", help="list stale files and exit 1 if any, change nothing")] = False,
    root: Annotated[Path | None, typer.Option(help="repository root (default: the current directory)")] = None,
) -> int:
    root = root or Path.cwd()
    if check:
        paths = stale(root)
        for path in paths:
            print(f"stale: {path} (run `predator-ros docs`)", file=sys.stderr)
        return 1 if paths else 0
    for path, text in generated(root).items():
        if not path.is_file() or path.read_text() != text:
            path.write_text(text)
            print(f"wrote {path}")
    return 0


main = tool(command)


if __name__ == "__main__":
    sys.exit(main())
