"""Layout styles: one frozen config per kind of place (grid city, suburb, campus, rural, industrial).

Each field is the range a world draws from, so two worlds of one style still differ.
"""

from __future__ import annotations

from dataclasses import dataclass, replace


@dataclass(frozen=True)
class StyleConfig:
    name: str
    # road network
    cells: tuple[int, int] = (3, 4)  # blocks per axis, drawn per axis
    block: tuple[float, float] = (70.0, 110.0)  # block size (m)
    jitter: float = 0.0  # intersection jitter, fraction of the mean block size
    curvature: float = 0.0  # sideways bend of a road, fraction of its length
    drop_fraction: float = 0.1  # share of lattice roads removed (never leaving dead ends)
    lanes: tuple[int, ...] = (2, 4)
    lane_weights: tuple[float, ...] = (0.6, 0.4)
    parking_probability: float = 0.6
    # ground
    sidewalk: tuple[float, float] = (2.5, 4.5)  # 0 for none (shoulder and ditch instead)
    curb: float = 0.14
    hill_amplitude: float = 1.5  # metres, long wavelength undulation
    max_grade: float = 0.02  # overall slope
    roughness: float = 0.05  # metres, off the paved area
    ground: str = "grass"
    terrain_resolution: float = 0.5
    # buildings along the streets
    building_probability: float = 0.85
    setback: tuple[float, float] = (0.0, 1.0)
    frontage: tuple[float, float] = (10.0, 35.0)
    depth: tuple[float, float] = (10.0, 25.0)
    floors: tuple[int, int] = (2, 8)
    gap: tuple[float, float] = (0.0, 6.0)
    zero_gap_probability: float = 0.4
    rows: int = 2
    gable_probability: float = 0.05
    balcony_probability: float = 0.3
    storefront_probability: float = 0.5
    window_probability: float = 0.95
    yards: bool = False  # fences, hedges, driveways around each house
    parking_lot_probability: float = 0.0
    # furniture and vegetation
    street_tree_spacing: tuple[float, float] = (8.0, 14.0)
    street_tree_probability: float = 0.5
    streetlight_spacing: tuple[float, float] = (25.0, 35.0)
    parked_fill: float = 0.7
    clutter_per_100m: float = 6.0
    tree_density: float = 0.4  # trees per 100 m2 of free ground
    conifer_fraction: float = 0.15
    utility_poles: bool = False
    field_fences: bool = False
    containers: bool = False


STYLES = {
    "grid": StyleConfig("grid"),
    "suburb": StyleConfig(
        "suburb",
        cells=(3, 4),
        block=(90, 140),
        jitter=0.12,
        curvature=0.08,
        drop_fraction=0.15,
        lanes=(2,),
        lane_weights=(1.0,),
        parking_probability=0.2,
        sidewalk=(1.5, 2.5),
        curb=0.12,
        hill_amplitude=2.5,
        max_grade=0.03,
        roughness=0.08,
        setback=(4.0, 10.0),
        frontage=(8.0, 15.0),
        depth=(8.0, 13.0),
        floors=(1, 2),
        gap=(4.0, 12.0),
        zero_gap_probability=0.0,
        rows=1,
        gable_probability=0.75,
        balcony_probability=0.1,
        storefront_probability=0.0,
        yards=True,
        street_tree_spacing=(10, 20),
        street_tree_probability=0.6,
        streetlight_spacing=(35, 50),
        parked_fill=0.25,
        clutter_per_100m=3.0,
        tree_density=0.8,
        conifer_fraction=0.3,
    ),
    "campus": StyleConfig(
        "campus",
        cells=(2, 3),
        block=(130, 190),
        jitter=0.15,
        curvature=0.12,
        drop_fraction=0.15,
        lanes=(2, 4),
        lane_weights=(0.8, 0.2),
        parking_probability=0.1,
        sidewalk=(2.0, 3.5),
        curb=0.13,
        hill_amplitude=2.0,
        max_grade=0.025,
        roughness=0.07,
        building_probability=0.5,
        setback=(8.0, 30.0),
        frontage=(25.0, 70.0),
        depth=(15.0, 35.0),
        floors=(2, 5),
        gap=(15.0, 45.0),
        zero_gap_probability=0.0,
        rows=1,
        gable_probability=0.1,
        balcony_probability=0.05,
        storefront_probability=0.2,
        parking_lot_probability=0.35,
        street_tree_spacing=(9, 16),
        street_tree_probability=0.7,
        streetlight_spacing=(30, 40),
        parked_fill=0.3,
        clutter_per_100m=5.0,
        tree_density=0.6,
    ),
    "rural": StyleConfig(
        "rural",
        cells=(2, 2),
        block=(200, 290),
        jitter=0.2,
        curvature=0.18,
        drop_fraction=0.0,
        lanes=(2,),
        lane_weights=(1.0,),
        parking_probability=0.0,
        sidewalk=(0.0, 0.0),
        curb=0.0,
        hill_amplitude=5.0,
        max_grade=0.04,
        roughness=0.15,
        ground="dirt",
        terrain_resolution=0.6,
        building_probability=0.12,
        setback=(10.0, 40.0),
        frontage=(10.0, 30.0),
        depth=(8.0, 20.0),
        floors=(1, 2),
        gap=(30.0, 120.0),
        zero_gap_probability=0.0,
        rows=1,
        gable_probability=0.8,
        balcony_probability=0.0,
        storefront_probability=0.0,
        window_probability=0.7,
        street_tree_spacing=(7, 15),
        street_tree_probability=0.45,
        streetlight_spacing=(1e9, 1e9),
        parked_fill=0.0,
        clutter_per_100m=0.5,
        tree_density=0.5,
        conifer_fraction=0.4,
        utility_poles=True,
        field_fences=True,
    ),
    "industrial": StyleConfig(
        "industrial",
        cells=(3, 3),
        block=(110, 170),
        jitter=0.05,
        curvature=0.03,
        drop_fraction=0.15,
        lanes=(2, 4),
        lane_weights=(0.5, 0.5),
        parking_probability=0.3,
        sidewalk=(1.5, 3.0),
        curb=0.15,
        hill_amplitude=1.0,
        max_grade=0.015,
        roughness=0.06,
        ground="dirt",
        building_probability=0.7,
        setback=(6.0, 20.0),
        frontage=(30.0, 80.0),
        depth=(25.0, 50.0),
        floors=(1, 3),
        gap=(8.0, 30.0),
        zero_gap_probability=0.1,
        rows=1,
        gable_probability=0.15,
        balcony_probability=0.0,
        storefront_probability=0.0,
        window_probability=0.5,
        parking_lot_probability=0.25,
        street_tree_spacing=(12, 25),
        street_tree_probability=0.2,
        streetlight_spacing=(30, 45),
        parked_fill=0.4,
        clutter_per_100m=4.0,
        tree_density=0.15,
        field_fences=True,
        containers=True,
    ),
}


def with_clutter(style: StyleConfig, scale: float) -> StyleConfig:
    """The style with `scale` times its clutter: street furniture per 100 m, trees, bushes and containers
    per area, street trees and parked cars (these two as probabilities, capped at 1); 1.0 keeps it as is."""
    if scale < 0:
        raise ValueError(f"clutter scale must be >= 0, got {scale}")
    if scale == 1.0:
        return style
    return replace(
        style,
        clutter_per_100m=style.clutter_per_100m * scale,
        tree_density=style.tree_density * scale,
        street_tree_probability=min(1.0, style.street_tree_probability * scale),
        parked_fill=min(1.0, style.parked_fill * scale),
    )
