"""The generated documentation is current: README results table, docs/NODE.md parameter table and
config/registrar.yaml are what `predator-ros docs` makes from the benchmark results and the settings."""

from __future__ import annotations

from pathlib import Path

import pytest

from predator_ros import docs

ROOT = Path(__file__).resolve().parents[1]


def test_generated_docs_are_current():
    assert docs.stale(ROOT) == [], "generated docs are stale: run `predator-ros docs`"


def test_a_stale_block_is_found_and_rewritten(tmp_path):
    for name in (
        "README.md",
        "docs/NODE.md",
        "config/registrar.yaml",
        *[str(p.relative_to(ROOT)) for p in (ROOT / "docs" / "data").glob("*.json")],
    ):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text((ROOT / name).read_text())
    readme = tmp_path / "README.md"
    readme.write_text(readme.read_text().replace("| what | result | section |", "| what | result | where |"))
    assert docs.stale(tmp_path) == [readme]
    assert docs.main(["--check", "--root", str(tmp_path)]) == 1
    assert docs.main(["--root", str(tmp_path)]) == 0 and docs.stale(tmp_path) == []


def test_a_missing_block_is_an_error():
    with pytest.raises(ValueError, match="no generated block 'results'"):
        docs.with_block("no markers here", "results", "table")
