"""Benchmark results, one pattern for every benchmark: a `Report` made when the command starts writes
the command, the machine line and the run time above the body, the section of docs/BENCHMARKS.md
(`Report.write`) and its result JSON beside it in docs/data/ (`store`). Each benchmark module renders
its own README rows from that JSON (`readme_rows(data)`); the README's results table is made of them
(`results_table`, by `predator-ros docs`: predator_ros/docs.py), and a test checks the README holds
what they render, so the table cannot drift from the measurements. A row whose result file is
missing is left out.
"""

from __future__ import annotations

import datetime
import importlib
import json
import os
import platform
import shlex
from dataclasses import dataclass, field
from pathlib import Path

BENCHMARKS = "docs/BENCHMARKS.md"
# README rows, in order: result file in docs/data -> the benchmark's function (in predator_ros.benchmarks) that
# renders its rows, (what, result, section link) each
ROWS = {
    "registration": "registration:readme_rows",
    "acceptance_calibration": "acceptance_calibration:readme_rows",
    "place_recognition": "place_recognition:readme_rows",
    "drift_sweep": "replay:sweep_readme_rows",
    "replay": "replay:readme_rows",
    "relocalization": "relocalization:readme_rows",
    "multi_session": "multi_session:readme_rows",
    "batch": "batch:readme_rows",
    "real_scans": "real_scans:readme_rows",
    "realtime": "realtime:readme_rows",
}


def _cpu() -> str:
    cpuinfo = Path("/proc/cpuinfo")
    lines = cpuinfo.read_text().splitlines() if cpuinfo.is_file() else []
    return next(
        (line.split(":", 1)[1].strip() for line in lines if line.startswith("model name")), platform.processor()
    )


@dataclass
class Report:
    """What a benchmark run writes around its numbers: made when the command starts (its load average
    and time); `tool` is the command after `predator-ros`, `argv` its arguments as given."""

    tool: str
    argv: list[str]
    prefix: str = ""  # e.g. "nice -n 10 ": how the command was run
    started: datetime.datetime = field(default_factory=lambda: datetime.datetime.now(datetime.UTC))
    load_at_start: float = field(default_factory=lambda: os.getloadavg()[0])

    @property
    def command(self) -> str:
        return f"{self.prefix}predator-ros {self.tool} {shlex.join(self.argv)}".strip()

    def machine(self) -> str:
        return (
            f"{os.cpu_count()} cores ({_cpu()}), {platform.machine()}, Python {platform.python_version()}; load "
            f"average {self.load_at_start:.1f} at the start, {os.getloadavg()[0]:.1f} at the end (shared with "
            "other jobs: timings are upper bounds)"
        )

    def header(self) -> str:
        return f"Command:\n\n```\n{self.command}\n```\n\nMachine: {self.machine()}.  \nRun: {self.started:%Y-%m-%d %H:%M} UTC"

    def section(self, body: str, intro: str = "") -> str:
        """`intro`, the command, machine and run lines, then `body`."""
        return "\n\n".join(part.strip("\n") for part in (intro, self.header(), body) if part) + "\n"

    def write(self, markdown: Path, heading: str, text: str, name=None, result=None, parent=None) -> None:
        """Replace the section `heading` of `markdown` by `text` and, with `name`, store `result` beside it."""
        write_section(markdown, heading, text, parent)
        if name is not None:
            store(name, result, markdown)
        print(f"wrote {heading.lstrip('# ')} of {markdown}")


def write_json(path: Path | None, data) -> None:
    """A benchmark's full result (--out), when asked for."""
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(data, indent=1, default=str))


def store(name: str, result, markdown: Path) -> Path:
    """Keep a benchmark's result as data/<name>.json next to the Markdown file its section went to
    (docs/BENCHMARKS.md -> docs/data/<name>.json): what the README table is made from."""
    path = Path(markdown).parent / "data" / f"{name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=1, sort_keys=True) + "\n")
    return path


def _heading_level(line: str) -> int:
    marks = len(line) - len(line.lstrip("#"))
    return marks if marks and line[marks : marks + 1] == " " else 0


def _heading_lines(lines: list[str]) -> dict[int, int]:
    """Line index -> level of every markdown heading outside fenced code blocks."""
    headings, fenced = {}, False
    for i, line in enumerate(lines):
        if line.startswith("```"):
            fenced = not fenced
        elif not fenced and _heading_level(line):
            headings[i] = _heading_level(line)
    return headings


def replace_section(document: str, heading: str, body: str, parent: str | None = None) -> str:
    """`document` with the text under `heading` replaced up to the next heading of any level (so its
    subsections stay); when missing, the section goes at the end of section `parent` (with its
    subsections) or of the document."""
    lines = document.splitlines(keepends=True)
    headings = _heading_lines(lines)
    section = f"{heading}\n\n{body.strip()}\n\n"
    start = next((i for i in headings if lines[i].rstrip() == heading), None)
    if start is not None:
        end = next((i for i in headings if i > start), len(lines))
        return "".join(lines[:start]) + section + "".join(lines[end:])
    top = next((i for i in headings if parent is not None and lines[i].rstrip() == parent), None)
    if top is None:
        return document.rstrip() + "\n\n" + section
    end = next((i for i, level in headings.items() if i > top and level <= headings[top]), len(lines))
    return "".join(lines[:end]).rstrip() + "\n\n" + section + "".join(lines[end:])


def write_section(markdown: Path, heading: str, body: str, parent: str | None = None) -> None:
    """Replace the section `heading` of a Markdown file (made when missing), as replace_section."""
    markdown = Path(markdown)
    document = markdown.read_text() if markdown.is_file() else "# Benchmarks\n"
    markdown.write_text(replace_section(document, heading, body, parent))


def link(section: str) -> str:
    """A README row's link to its section of docs/BENCHMARKS.md."""
    return f"[{section}]({BENCHMARKS}#{section.lower().replace(' ', '-')})"


def results_table(data_dir: Path) -> str:
    lines = ["| what | result | section |", "|---|---|---|"]
    for name, renderer in ROWS.items():
        path = Path(data_dir) / f"{name}.json"
        if path.is_file():
            module, function = renderer.split(":")
            rows = getattr(importlib.import_module(f"predator_ros.benchmarks.{module}"), function)
            lines += [f"| {what} | {result} | {link} |" for what, result, link in rows(json.loads(path.read_text()))]
    return "\n".join(lines)
