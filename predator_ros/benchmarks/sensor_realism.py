"""Real scans against the generator: the statistics of predator_ros.data.synthetic.realism for the real HDL-64E and
HDL-32E scans of ../shared/real and for synthetic scans of the hdl64/hdl32 presets, before and after the measured
options, as a table and a picture.

    predator-ros benchmark sensor-realism --write-markdown docs/DATA.md --image docs/img/real_vs_synthetic.png

Synthetic scans: worlds of the grid and suburb styles (seed 3), scans 5, 20 and 35 of a drive through each; the
64-beam ones cropped to +-80 m in x and y like the real HDL-64E scans.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from predator_ros.benchmarks.results import Report
from predator_ros.data.real_scans import CREDITS, DEFAULT_REAL_DIR, DRIVE, HDL32_PAIR, KITTI_6, load_scans, real_dir
from predator_ros.data.synthetic import build_world, lidar_preset, plan_drive
from predator_ros.data.synthetic.realism import (
    RingScan,
    elevation_deg,
    rings_by_nearest_elevation,
    rings_from_laser_order,
    statistics,
)
from predator_ros.data.synthetic.styles import with_clutter
from predator_ros.data.synthetic.world import style_config
from predator_ros.tool import given_argv, tool

HEADING = "### Real scans against the generator"
PARENT = "## Synthetic LiDAR world (`predator_ros/data/synthetic/`)"
HDL64_COLUMNS = 2150  # the fullest rings of the real HDL-64E scans hold 2140-2160 points
REAL_BOX = 80.0  # m: the real HDL-64E scans are cropped to +-80 m
STYLES = ("grid", "suburb")
SCANS = (5, 20, 35)


@dataclass
class ScanSet:
    label: str
    sensor: str  # "hdl64" or "hdl32": which real set it is compared with
    scans: list[RingScan]
    box: float | None = None


def real_sets(folder: Path) -> list[ScanSet]:
    hdl64 = [*load_scans(folder / f"{DRIVE}.npz")[::3], *load_scans(folder / f"{KITTI_6}.npz")[::2]]
    organised = []
    for scan in load_scans(folder / f"{HDL32_PAIR}.npz", keep_missing=True):
        returned = np.any(scan[:, :3] != 0, axis=1)
        points = scan[returned].copy()
        points[:, 3] = np.nan  # the recording has no intensity
        firing = (np.arange(len(scan)) % 32)[returned]  # lasers in firing order, not by elevation
        by_elevation = np.argsort(np.argsort([-np.median(elevation_deg(points[firing == k])) for k in range(32)]))
        organised.append(RingScan(points, by_elevation[firing], 32, len(scan) // 32))
    return [
        ScanSet("HDL-64E real", "hdl64", [RingScan(s, rings_from_laser_order(s), 64, HDL64_COLUMNS) for s in hdl64]),
        ScanSet("HDL-32E real", "hdl32", organised),
    ]


def synthetic_set(label: str, sensor: str, preset: str, worlds: dict, box: float | None, seed: int) -> ScanSet:
    config = lidar_preset(preset)
    scans = []
    for world in worlds.values():
        drive = plan_drive(seed, max(SCANS) + 1, world.style, config, world=world)
        for i in SCANS:
            points = drive.scan(i)
            scans.append(
                RingScan(
                    points,
                    rings_by_nearest_elevation(points, config.elevations_deg, config.beam_heights_m),
                    config.beams,
                    config.columns,
                )
            )
    return ScanSet(label, sensor, scans, box)


def _cell(value, digits: int = 1, scale: float = 1.0) -> str:
    return "n/a" if value is None or (isinstance(value, float) and np.isnan(value)) else f"{scale * value:.{digits}f}"


def table(results: dict[str, dict], sets: list[ScanSet]) -> str:
    labels = [s.label for s in sets]
    real = {s.sensor: results[s.label] for s in sets if "real" in s.label}
    rows = [
        ("scans", lambda r: str(r["scans"])),
        ("points per scan (k)", lambda r: _cell(r["points_per_scan"], 1, 1e-3)),
        ("rings x columns", lambda r: f"{r['beams']} x {r['columns']}"),
        (
            "elevation top / bottom (deg)",
            lambda r: f"{r['elevation_range_deg'][0]:.2f} / {r['elevation_range_deg'][1]:.2f}",
        ),
        ("median ring step (deg)", lambda r: _cell(r["elevation_step_deg"], 3)),
        ("ring origin height (m), median", lambda r: _cell(float(np.nanmedian(r["ring_origin_m"])), 2)),
        ("sensor height over the ground (m)", lambda r: _cell(r["sensor_height_m"], 2)),
        ("ground plane residual, all rings (cm)", lambda r: _cell(r["ground_noise_cm"], 2)),
        ("ground plane residual, within a ring (cm)", lambda r: _cell(r["ground_noise_within_ring_cm"], 2)),
        ("missing returns, all rings (%)", lambda r: _cell(r["missing"], 1, 100)),
        *[
            (f"missing: rings {band} (%)", lambda r, band=band: _cell(r["missing_by_band"][band], 1, 100))
            for band in ("up (sky)", "ground < 10 m", "ground 10-30 m", "ground > 30 m")
        ],
        ("missing: bottom 4 rings (%)", lambda r: _cell(float(np.mean(r["missing_per_ring"][-4:])), 1, 100)),
        (
            "intensity 5/25/50/75/95 %",
            lambda r: "n/a" if r["intensity"] is None else " / ".join(f"{q:.2f}" for q in r["intensity"]["quantiles"]),
        ),
        (
            "intensity exactly 0 (%)",
            lambda r: "n/a" if r["intensity"] is None else _cell(r["intensity"]["zero"], 1, 100),
        ),
        *[
            (f"{name} (% of 0.2 m voxels)", lambda r, name=name: _cell(r["classes"][name], 1, 100))
            for name in ("ground", "vegetation", "car", "other")
        ],
    ]
    lines = ["| | " + " | ".join(labels) + " |", "|---" * (len(labels) + 1) + "|"]
    lines += [f"| {name} | " + " | ".join(cell(results[label]) for label in labels) + " |" for name, cell in rows]
    differences = []
    for s in sets:
        if "real" in s.label:
            continue
        gap = np.abs(np.array(results[s.label]["elevation_deg"]) - np.array(real[s.sensor]["elevation_deg"]))
        differences.append(f"{s.label}: {np.nanmax(gap):.2f} deg at most, {np.nanmean(gap):.2f} on average")
    return "\n".join(lines) + "\n\nPer-ring elevation against the real sensor's: " + "; ".join(differences) + "."


def picture(path: Path, sets: list[ScanSet], results: dict[str, dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    hdl64 = [s for s in sets if s.sensor == "hdl64"]
    fig, axes = plt.subplots(2, len(hdl64), figsize=(5.2 * len(hdl64), 10))
    for ax, scan_set in zip(axes[0], hdl64):
        points = scan_set.scans[0].points
        near = np.all(np.abs(points[:, :2]) < 40, axis=1)
        order = np.argsort(points[near, 3])
        ax.scatter(*points[near][order, :2].T, c=points[near][order, 3], s=0.2, cmap="viridis", vmin=0, vmax=0.6)
        ax.set_aspect("equal")
        ax.set_title(f"{scan_set.label}: top view, intensity", fontsize=10)
        ax.set_xlim(-40, 40), ax.set_ylim(-40, 40)
    real = results[hdl64[0].label]
    colour = {scan_set.label: f"C{k}" for k, scan_set in enumerate(hdl64)}
    ax = axes[1][0]
    for scan_set in hdl64[1:]:
        gap = np.array(results[scan_set.label]["elevation_deg"]) - np.array(real["elevation_deg"])
        ax.plot(gap, ".-", label=scan_set.label, ms=3, color=colour[scan_set.label])
    ax.set_xlabel("ring (top first)"), ax.set_ylabel("elevation - real (deg)"), ax.legend(fontsize=8)
    ax.set_title("HDL-64E per-ring elevation against the real one", fontsize=10)
    ax = axes[1][1]
    for scan_set in hdl64:
        missing = 100 * np.array(results[scan_set.label]["missing_per_ring"])
        ax.plot(missing, ".-", label=scan_set.label, ms=3, color=colour[scan_set.label])
    ax.set_xlabel("ring (top first)"), ax.set_ylabel("missing returns (%)"), ax.legend(fontsize=8)
    ax.set_title("HDL-64E missing returns per ring (within +-80 m)", fontsize=10)
    ax = axes[1][2]
    for scan_set in hdl64:
        values = np.concatenate([s.points[:, 3] for s in scan_set.scans])
        ax.hist(
            values,
            bins=50,
            range=(0, 1),
            histtype="step",
            density=True,
            label=scan_set.label,
            color=colour[scan_set.label],
        )
    ax.set_xlabel("intensity"), ax.set_ylabel("density"), ax.legend(fontsize=8)
    ax.set_title("HDL-64E intensity", fontsize=10)
    ax = axes[1][3]
    names = list(real["classes"])
    width = 0.8 / len(hdl64)
    for k, scan_set in enumerate(hdl64):
        shares = [100 * results[scan_set.label]["classes"][name] for name in names]
        ax.bar(np.arange(len(names)) + k * width, shares, width, label=scan_set.label, color=colour[scan_set.label])
    ax.set_xticks(np.arange(len(names)) + 0.4 - width / 2, names), ax.set_ylabel("% of 0.2 m voxels")
    ax.legend(fontsize=8), ax.set_title("rough classes", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)


def command(
    real_dir_: Annotated[Path, typer.Option("--real-dir", help="folder of the real scans")] = DEFAULT_REAL_DIR,
    seed: Annotated[int, typer.Option(help="seed of the synthetic worlds")] = 3,
    clutter_scale: Annotated[float, typer.Option(help="clutter of the last synthetic 64-beam set")] = 2.0,
    out: Annotated[Path, typer.Option()] = Path("runs/sensor_realism.json"),
    write_markdown: Annotated[Path | None, typer.Option()] = None,
    image: Annotated[Path | None, typer.Option(help="PNG of a real and a synthetic scan side by side")] = None,
) -> int:
    report = Report("benchmark sensor-realism", given_argv())
    folder = real_dir(real_dir_)
    worlds = {style: build_world(seed, style) for style in STYLES}
    cluttered = {style: build_world(seed, with_clutter(style_config(style), clutter_scale)) for style in STYLES}
    sets = real_sets(folder)
    sets[1:1] = [
        synthetic_set("hdl64", "hdl64", "hdl64", worlds, REAL_BOX, seed),
        synthetic_set("hdl64_measured", "hdl64", "hdl64_measured", worlds, REAL_BOX, seed),
        synthetic_set(
            f"hdl64_measured, clutter {clutter_scale:g}", "hdl64", "hdl64_measured", cluttered, REAL_BOX, seed
        ),
    ]
    sets += [
        synthetic_set("hdl32", "hdl32", "hdl32", worlds, None, seed),
        synthetic_set("hdl32_measured", "hdl32", "hdl32_measured", worlds, None, seed),
    ]
    results = {}
    for scan_set in sets:
        start = time.perf_counter()
        results[scan_set.label] = statistics(scan_set.scans, scan_set.box)
        print(f"{scan_set.label}: {len(scan_set.scans)} scans, {time.perf_counter() - start:.1f} s", flush=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=1))
    intro = f"Real data (../shared/real, not in this repository; credit): {CREDITS}. {(__doc__ or '').split(chr(10) * 2)[2]}"
    body = report.section(table(results, sets), intro)
    if image and write_markdown:
        picture_path = Path(os.path.relpath(image, write_markdown.parent)).as_posix()
        body += f"\n![a real HDL-64E scan beside synthetic ones, and the per-ring statistics]({picture_path})\n"
    if image:
        picture(image, sets, results)
    if write_markdown:
        report.write(write_markdown, HEADING, body, "sensor_realism", results, PARENT)
    print(body)
    return 0


main = tool(command)

if __name__ == "__main__":
    sys.exit(main())
