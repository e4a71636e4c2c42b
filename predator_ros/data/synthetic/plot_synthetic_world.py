"""Pictures of synthetic worlds for docs/DATA.md: a world from above with its drive and revisits,
one scan from above (height and reflectance), and a grid of worlds of every layout style.

Example (the commands that made docs/img/synthetic_*.png):
    predator-ros plot synthetic-world --seed 3 --style grid --scans 2000 --out docs/img
    predator-ros plot synthetic-world --seed 3 --styles-grid --out docs/img
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from matplotlib.figure import Figure  # no pyplot: no global figures, no backend to pick

from predator_ros.data.synthetic import STYLES, count_revisit_events, plan_drive
from predator_ros.data.synthetic.materials import MATERIALS
from predator_ros.tool import chosen, tool

COLOURS = {
    "asphalt": (0.33, 0.33, 0.36),
    "concrete": (0.78, 0.77, 0.74),
    "grass": (0.56, 0.74, 0.45),
    "dirt": (0.72, 0.64, 0.47),
    "paint": (1.0, 1.0, 1.0),
    "plaster": (0.86, 0.66, 0.55),
    "brick": (0.70, 0.38, 0.32),
    "glass": (0.45, 0.62, 0.85),
    "car_paint": (0.85, 0.25, 0.25),
    "rubber": (0.1, 0.1, 0.1),
    "wood": (0.50, 0.36, 0.22),
    "foliage": (0.17, 0.45, 0.18),
    "fence_mesh": (0.55, 0.55, 0.62),
    "retroreflector": (1.0, 0.9, 0.1),
    "roof": (0.62, 0.48, 0.47),
    "metal": (0.40, 0.42, 0.55),
}


def render_top_view(world, resolution: float = 0.5) -> tuple[np.ndarray, tuple[float, float, float, float]]:
    """RGB image of the world seen from above (vertical rays), coloured by material and hill-shaded."""
    import open3d as o3d

    lo, hi = world.terrain.extent
    xs, ys = np.arange(lo[0], hi[0], resolution), np.arange(lo[1], hi[1], resolution)
    X, Y = np.meshgrid(xs, ys)
    top = float(world.vertices[:, 2].max()) + 10
    rays = np.zeros((X.size, 6), np.float32)
    rays[:, 0], rays[:, 1], rays[:, 2], rays[:, 5] = X.ravel(), Y.ravel(), top, -1
    hit = world.scene().cast_rays(o3d.core.Tensor(rays))
    t = hit["t_hit"].numpy()
    found = np.isfinite(t)
    material = np.where(found, world.material[hit["primitive_ids"].numpy() % len(world.material)], 0)
    palette = np.array([COLOURS[m.name] for m in MATERIALS])
    image = palette[material].reshape(*X.shape, 3)
    z = np.where(found, top - t, np.nan).reshape(X.shape)
    z = np.nan_to_num(z, nan=np.nanmin(z))
    gy, gx = np.gradient(z, resolution)
    shade = np.clip(1.0 - 0.35 * (gx + gy) / np.sqrt(1 + gx**2 + gy**2), 0.45, 1.25)
    return np.clip(image * shade[..., None], 0, 1), (xs[0], xs[-1], ys[0], ys[-1])


def plot_world_with_drive(drive, path: Path) -> None:
    image, extent = render_top_view(drive.world)
    xy = drive.poses_world[:, :2, 3]
    fig = Figure(figsize=(11, 11))
    ax = fig.subplots()
    ax.imshow(image, origin="lower", extent=extent)
    points = ax.scatter(xy[:, 0], xy[:, 1], c=np.arange(len(xy)), cmap="plasma", s=2, zorder=3)
    pairs = drive.revisits[:: max(1, len(drive.revisits) // 60)]
    for i, j in pairs:
        ax.plot(*np.stack([xy[i], xy[j]]).T, color="cyan", lw=0.8, alpha=0.8, zorder=2)
    ax.plot(*xy[0], "w^", ms=10, mec="k", zorder=4)
    fig.colorbar(points, ax=ax, fraction=0.035, label="scan index")
    ax.set_title(
        f"style '{drive.world.style}', seed {drive.seed}: {len(xy)} scans, {drive.arc_length[-1]:.0f} m driven, "
        f"{count_revisit_events(drive.revisits)} revisit events (cyan: sample of revisit pairs)"
    )
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    fig.savefig(path, dpi=100, bbox_inches="tight")


def plot_scan(drive, index: int, path: Path, half_width: float = 50.0) -> None:
    points = drive.scan(index)
    near = (np.abs(points[:, 0]) < half_width) & (np.abs(points[:, 1]) < half_width)
    fig = Figure(figsize=(18, 9))
    axes = fig.subplots(1, 2)
    for ax, values, label, cmap, limits in (
        (axes[0], points[:, 2], "z (m, sensor frame)", "turbo", (-2.2, 6.0)),
        (axes[1], points[:, 3], "reflectance", "gray", (0.0, 0.8)),
    ):
        order = np.argsort(values[near])
        shown = ax.scatter(
            points[near, 0][order],
            points[near, 1][order],
            c=values[near][order],
            s=0.3,
            cmap=cmap,
            vmin=limits[0],
            vmax=limits[1],
        )
        ax.set_facecolor("black" if cmap == "gray" else "white")
        ax.set_aspect("equal")
        ax.set_xlabel("x forward (m)")
        ax.set_ylabel("y left (m)")
        fig.colorbar(shown, ax=ax, fraction=0.046, label=label)
    fig.suptitle(
        f"scan {index} of style '{drive.world.style}' seed {drive.seed}, {drive.lidar.name}: "
        f"{len(points)} points (central {2 * half_width:.0f} m shown)"
    )
    fig.savefig(path, dpi=100, bbox_inches="tight")


def plot_styles(seed: int, path: Path, scans: int) -> None:
    styles = sorted(STYLES)
    fig = Figure(figsize=(18, 12.5))
    axes = fig.subplots(2, 3)
    for ax, style in zip(axes.ravel(), styles):
        drive = plan_drive(seed, scans, style, 16)
        image, extent = render_top_view(drive.world, resolution=1.0)
        ax.imshow(image, origin="lower", extent=extent)
        xy = drive.poses_world[:, :2, 3]
        ax.plot(xy[:, 0], xy[:, 1], color="magenta", lw=1.2)
        ax.set_title(f"{style} (seed {seed}): {len(drive.world.triangles) / 1e6:.1f} M triangles")
    axes.ravel()[-1].axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=90, bbox_inches="tight")


def command(
    seed: Annotated[int, typer.Option()] = 3,
    style: Annotated[str, typer.Option(help=f"of {', '.join(sorted(STYLES))}")] = "grid",
    scans: Annotated[int, typer.Option(help="length of the drive drawn (scans at 1 m)")] = 2000,
    scan_index: Annotated[int | None, typer.Option(help="scan to plot (default: one in the first revisit)")] = None,
    styles_grid: Annotated[bool, typer.Option("--styles-grid", help="draw one world of every style instead")] = False,
    out: Annotated[Path, typer.Option()] = Path("docs/img"),
) -> int:
    chosen([style], sorted(STYLES), "--style")
    out.mkdir(parents=True, exist_ok=True)
    if styles_grid:
        plot_styles(seed, out / "synthetic_styles.png", scans)
        print(f"wrote {out / 'synthetic_styles.png'}")
        return 0
    drive = plan_drive(seed, scans, style, 64)
    plot_world_with_drive(drive, out / f"synthetic_world_{style}.png")
    index = scan_index if scan_index is not None else int(drive.revisits[0, 1]) if len(drive.revisits) else 0
    plot_scan(drive, index, out / f"synthetic_scan_{style}.png")
    print(f"wrote {out / f'synthetic_world_{style}.png'} and {out / f'synthetic_scan_{style}.png'}")
    return 0


main = tool(command)
