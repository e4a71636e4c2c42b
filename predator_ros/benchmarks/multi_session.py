"""Multi-session benchmark: a held-out drive split in two sessions, the second merged into the first with
no prior at all (its odometry re-based to identity; candidates from place recognition until a loop ties the sessions).

Per drive: `replay_bag <drive>_a --drift 0,0 --save-map` (the map: ground-truth poses, no loop search), then
`replay_bag <drive>_b --prior-map` (default simulated drift). The bags are halves of the KITTI-format drive
(kitti_to_bag --last / --first), so both ground truths share the drive's world frame and, laid end to end,
are the drive's path. True inter-session revisits are the project's ground-truth revisits
(evaluation.loops.ground_truth_revisits: >= 50 m apart along the path, >= 10 % overlap) over the merged
map's keyframes, kept where the source is of session 1 and the target of session 0, grouped into events;
an event is closed by a correct accepted inter-session loop on one of its pairs (RTE < 2 m, RRE < 5 deg);
a false loop is an accepted inter-session loop that is not correct (evaluation.sessions.evaluate_inter_session).

  predator-ros benchmark multi-session runs/data/synthetic_kitti 07 08 09 --bags runs/bags \
      --out runs/multi_session --write docs/BENCHMARKS.md
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from predator_ros.benchmarks.results import Report, link
from predator_ros.data.kitti import KittiSequence
from predator_ros.evaluation.sessions import evaluate_inter_session
from predator_ros.replay import command as replay_bag
from predator_ros.tool import given_argv, tool

START_S = 1_600_000_000.0  # kitti_to_bag's default start time
SETTINGS = ["--set", "keyframe.distance=5.0", "--no-plots", "--no-progress"]  # 2 cores: a keyframe every 5 m


def ground_truth(sequence: KittiSequence, stamps: np.ndarray) -> np.ndarray:
    index = np.abs((stamps - START_S)[:, None] - np.asarray(sequence.times)[None, :]).argmin(axis=1)
    return np.asarray(sequence.poses)[index]


def replay(arguments: list[str], out: Path, reuse: bool) -> dict:
    """replay_bag's summary.json of a run into `out`; with `reuse`, a complete earlier run's."""
    summary = out / "summary.json"
    if not (reuse and summary.is_file() and json.loads(summary.read_text())["status"]["complete"]):
        code = replay_bag.main([*arguments, "--out", str(out), *SETTINGS])
        assert code == 0, f"replay_bag {arguments[0]}: exit {code}"
    return json.loads(summary.read_text())


def run(root: Path, drive: str, bags: Path, out: Path, reuse: bool) -> dict:
    map_dir = out / f"test{drive}_map"
    first = replay(
        [
            str(bags / f"test{drive}_a"),
            "--drift",
            "0,0",
            "--set",
            "loop.place_recognition=none",
            "--set",
            "loop.min_travel=1000000",
            "--save-map",
            str(map_dir),
        ],
        out / f"test{drive}_a",
        reuse,
    )
    second = replay([str(bags / f"test{drive}_b"), "--prior-map", str(map_dir)], out / f"test{drive}_b", reuse)
    sequence = KittiSequence(root, drive)
    return {
        "drive": drive,
        **evaluate_inter_session(second, lambda stamps: ground_truth(sequence, stamps)),
        "wall_s": [first["wall_time_s"], second["wall_time_s"]],
    }


def markdown(results: list[dict]) -> str:
    lines = [
        "Each held-out drive split in half (`kitti_to_bag.py ... --last N/2-1` and `--first N/2`, `--voxel 0.1`): "
        "the first half is replayed with ground-truth odometry and saved (`--save-map`), the second is merged "
        "into it (`--prior-map`) with no prior at all: its odometry (2 % scale, 0.02 deg/m simulated drift) is "
        "re-based to identity, candidates between the sessions come from Scan Context until a loop ties the "
        "sessions, then from the radius search too, and are verified prior-free. True revisits are the "
        "ground-truth revisits of the other sections (>= 10 % overlap, >= 50 m apart along the drive and a path "
        "at least twice their distance) between a session-1 and a session-0 keyframe, grouped into events; "
        "closed: a correct accepted inter-session loop on one of its pairs (RTE < 2 m, RRE < 5 deg); false: "
        "an accepted inter-session loop that is not correct. `keyframe.distance` 5 m, the node's defaults "
        "otherwise. T_map_odom error: the estimated second odometry frame against the truth.",
        "",
        "| drive | keyframes (session 0 / 1) | revisit pairs | events closed | inter-session loops accepted "
        "| rejected | false | T_map_odom error (m / deg) | wall s (session 0 / 1) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        error = r["T_map_odom_error"]
        lines.append(
            f"| test{r['drive']} | {r['keyframes'][0]} / {r['keyframes'][1]} | {r['revisit_pairs']} | "
            f"{r['closed']}/{r['events']} | {r['accepted']} | {r['rejected']} | {r['false']} | "
            f"{f'{error[0]:.2f} / {error[1]:.2f}' if error else 'not found'} | "
            f"{r['wall_s'][0]:.0f} / {r['wall_s'][1]:.0f} |"
        )
    events, closed = sum(r["events"] for r in results), sum(r["closed"] for r in results)
    lines += [
        "",
        f"In all: {closed}/{events} inter-session revisit events closed "
        f"({closed / max(events, 1):.0%}; target >= 90 %), {sum(r['false'] for r in results)} false loops "
        "(target 0).",
    ]
    for r in results:
        for event in r["open_events"]:
            cause = (
                "its candidates were rejected by PREDATOR" if event["verified"] else "no candidate was proposed for it"
            )
            lines.append(
                f"Open in test{r['drive']}: keyframes {event['source_ids'][0]}-"
                f"{event['source_ids'][1]} against {event['target_ids'][0]}-{event['target_ids'][1]} "
                f"({event['pairs']} pairs): {cause}."
            )
    return "\n".join(lines)


def command(
    root: Annotated[Path, typer.Argument(help="KITTI root of the held-out drives")],
    drives: Annotated[list[str], typer.Argument()],
    bags: Annotated[Path, typer.Option(help="holds test<drive>_a and test<drive>_b")] = Path("runs/bags"),
    out: Annotated[Path, typer.Option()] = Path("runs/multi_session"),
    reuse: Annotated[bool, typer.Option("--reuse", help="evaluate the complete runs already in --out again")] = False,
    write: Annotated[
        Path | None, typer.Option(help="replace the '## Multi-session' section of this Markdown file")
    ] = None,
) -> int:
    report = Report("benchmark multi-session", given_argv())
    results = []
    for drive in drives:
        results.append(run(root, drive, bags, out, reuse))
        print(json.dumps(results[-1]), flush=True)
        (out / "results.json").write_text(json.dumps(results, indent=1))
    intro, body = markdown(results).split("\n\n", 1)
    text = report.section(body, intro)
    print(text)
    if write:
        report.write(write, "## Multi-session", text, "multi_session", results)
    return 0


main = tool(command)

if __name__ == "__main__":
    sys.exit(main())


def readme_rows(drives: list[dict]) -> list[tuple[str, str, str]]:
    events, closed = sum(d["events"] for d in drives), sum(d["closed"] for d in drives)
    false = sum(d["false"] for d in drives)
    return [
        (
            f"second session with no prior, {len(drives)} held-out drives",
            f"inter-session revisit events closed {closed}/{events}, {false} false loops",
            link("Multi-session"),
        )
    ]
