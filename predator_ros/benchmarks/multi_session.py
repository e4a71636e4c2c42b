"""Multi-session benchmark: a held-out drive split in two sessions, the second merged into the first with
no prior at all (its odometry re-based to identity, candidates from place recognition only).

Per drive: `replay_bag <drive>_a --drift 0,0 --save-map` (the map: ground-truth poses, no loop search), then
`replay_bag <drive>_b --prior-map` (default simulated drift). The bags are halves of the KITTI-format drive
(kitti_to_bag --last / --first), so both ground truths share the drive's world frame and the truth of
every inter-session loop is known. A true inter-session revisit: a keyframe of session 1 with a session-0
keyframe within REVISIT_RADIUS_M; an event: a run of such keyframes (a gap of more than EVENT_GAP keyframes
ends it); closed: a correct accepted inter-session loop from one of its keyframes (RTE < 2 m, RRE < 5 deg);
false: an accepted inter-session loop that is not correct.

  python -m predator_ros.benchmarks.multi_session runs/data/synthetic_kitti 09 07 --bags runs/bags \
      --out runs/multi_session --write docs/BENCHMARKS.md
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from predator_ros.benchmarks.registration import replace_section
from predator_ros.data.kitti import KittiSequence
from predator_ros.geometry.transforms import invert, rotation_angle_deg
from predator_ros.replay import command

REVISIT_RADIUS_M = 15.0
EVENT_GAP = 2
START_S = 1_600_000_000.0  # kitti_to_bag's default start time
SETTINGS = ["--set", "keyframe.distance=5.0", "--no-plots", "--no-progress"]  # 2 cores: a keyframe every 5 m


def ground_truth(sequence: KittiSequence, stamps: np.ndarray) -> np.ndarray:
    index = np.abs((stamps - START_S)[:, None] - np.asarray(sequence.times)[None, :]).argmin(axis=1)
    return np.asarray(sequence.poses)[index]


def evaluate(summary: dict, sequence: KittiSequence, out: Path) -> dict:
    prior = summary["prior_map"]
    start = prior["sessions"][1]
    rows = [np.loadtxt(out / f"trajectory_session{s}.txt", ndmin=2) for s in (0, 1)]
    truth = [ground_truth(sequence, r[:, 0]) for r in rows]
    distance = np.linalg.norm(truth[1][:, None, :3, 3] - truth[0][None, :, :3, 3], axis=2)
    revisit = np.flatnonzero(distance.min(axis=1) <= REVISIT_RADIUS_M)
    events = np.split(revisit, np.flatnonzero(np.diff(revisit) > EVENT_GAP + 1) + 1) if len(revisit) else []
    correct, false = set(), 0
    for loop in prior["inter_session_loops"]["accepted"]:
        source, target = loop["source_id"] - start, loop["target_id"]
        error = invert(invert(truth[0][target]) @ truth[1][source]) @ np.array(loop["T_target_source"])
        if np.linalg.norm(error[:3, 3]) < 2.0 and rotation_angle_deg(error[:3, :3]) < 5.0:
            correct.add(source)
        else:
            false += 1
    closed = sum(bool(correct & set(event.tolist())) for event in events)
    result = {"keyframes": [len(r) for r in rows], "revisit_keyframes": len(revisit), "events": len(events),
              "closed": closed, "accepted": len(prior["inter_session_loops"]["accepted"]),
              "rejected": len(prior["inter_session_loops"]["rejected"]), "false": false}
    if prior["T_map_odom"] is not None:
        error = invert(np.array(prior["T_ground_truth_odom"])) @ np.array(prior["T_map_odom"])
        result["T_map_odom_error"] = [float(np.linalg.norm(error[:3, 3])), rotation_angle_deg(error[:3, :3])]
    return result


def run(root: Path, drive: str, bags: Path, out: Path) -> dict:
    map_dir, session_out = out / f"test{drive}_map", out / f"test{drive}_b"
    started = time.perf_counter()
    code = command.main([str(bags / f"test{drive}_a"), "--drift", "0,0", "--set", "loop.place_recognition=none",
                         "--set", "loop.min_travel=1000000", "--save-map", str(map_dir), "--out",
                         str(out / f"test{drive}_a"), *SETTINGS])
    assert code == 0, f"session 0 of {drive}: exit {code}"
    code = command.main([str(bags / f"test{drive}_b"), "--prior-map", str(map_dir), "--out", str(session_out),
                         *SETTINGS])
    assert code == 0, f"session 1 of {drive}: exit {code}"
    summary = json.loads((session_out / "summary.json").read_text())
    return {"drive": drive, **evaluate(summary, KittiSequence(root, drive), session_out),
            "wall_s": time.perf_counter() - started}


def markdown(results: list[dict], argv: list[str]) -> str:
    load = ", ".join(f"{v:.1f}" for v in os.getloadavg())
    lines = ["Each held-out drive split in half (`kitti_to_bag.py ... --last N/2-1` and `--first N/2`, `--voxel 0.1`): "
             "the first half is replayed with ground-truth odometry and saved (`--save-map`), the second is merged "
             "into it (`--prior-map`) with no prior at all: its odometry (2 % scale, 0.02 deg/m simulated drift) is "
             "re-based to identity, candidates between the sessions come from Scan Context only and are verified "
             "prior-free. Revisit: a session-1 keyframe within 15 m of a session-0 keyframe (ground truth); event: a "
             "run of them; closed: a correct accepted inter-session loop in it (RTE < 2 m, RRE < 5 deg). "
             "`keyframe.distance` 5 m, the node's defaults otherwise.", "",
             f"Command: `python -m predator_ros.benchmarks.multi_session {' '.join(argv)}`  ",
             f"Machine: {platform.machine()}, 2 cores, Python {platform.python_version()}, load average {load} "
             "at the end; shared with other jobs", "",
             "| drive | keyframes (session 0 / 1) | revisit keyframes | events closed | inter-session loops accepted "
             "| rejected | false | T_map_odom error (m / deg) | wall s |", "|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        error = r.get("T_map_odom_error")
        lines.append(f"| test{r['drive']} | {r['keyframes'][0]} / {r['keyframes'][1]} | {r['revisit_keyframes']} | "
                     f"{r['closed']}/{r['events']} | {r['accepted']} | {r['rejected']} | {r['false']} | "
                     f"{f'{error[0]:.2f} / {error[1]:.2f}' if error else 'not found'} | {r['wall_s']:.0f} |")
    events, closed = sum(r["events"] for r in results), sum(r["closed"] for r in results)
    lines += ["", f"In all: {closed}/{events} inter-session revisit events closed "
              f"({closed / max(events, 1):.0%}; target >= 90 %), {sum(r['false'] for r in results)} false loops "
              "(target 0)."]
    return "\n".join(lines)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("root", type=Path, help="KITTI root of the held-out drives")
    parser.add_argument("drives", nargs="+")
    parser.add_argument("--bags", type=Path, default=Path("runs/bags"), help="holds test<drive>_a and test<drive>_b")
    parser.add_argument("--out", type=Path, default=Path("runs/multi_session"))
    parser.add_argument("--write", type=Path, help="replace the '## Multi-session' section of this Markdown file")
    args = parser.parse_args(argv)
    results = []
    for drive in args.drives:
        results.append(run(args.root, drive, args.bags, args.out))
        print(json.dumps(results[-1]), flush=True)
        (args.out / "results.json").write_text(json.dumps(results, indent=1))
    text = markdown(results, argv)
    print(text)
    if args.write:
        args.write.write_text(replace_section(args.write.read_text(), "## Multi-session", text))
    return 0


if __name__ == "__main__":
    sys.exit(main())
