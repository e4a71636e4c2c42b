"""Build the training data: generate each sequence of a DataSpec, cache its voxelised scans, mine pairs.

Per scan the cache holds the range-cropped cloud voxelised at V (float32 .npy, ~20x smaller than the
raw scan), so an epoch never re-reads raw scans. Pairs are labelled on these cached clouds: the
overlap is that of what the network sees (inside the range crop). Every step skips work already
done, so an interrupted preparation resumes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml
from tqdm import tqdm

from predator_ros.data.kitti import KittiSequence
from predator_ros.data.pair_io import save_pairs
from predator_ros.data.pair_mining import PairMiningConfig, mine_pairs
from predator_ros.data.pairs import ScanPair, VoxelizedScans, label_pairs, relative_transform
from predator_ros.data.synthetic import generate_sequence, lidar_preset
from predator_ros.data.synthetic.sequence import generator_settings
from predator_ros.geometry.pyramid import clean_cloud
from predator_ros.geometry.voxel import voxel_downsample
from predator_ros.training.data_spec import DataSpec, SequenceSpec, cache_dir, pairs_path


def generated(root: Path, seq: SequenceSpec) -> bool:
    """Whether the sequence is on disk; raises ValueError if it is, but from another seed, scan count or
    generator options (its caches and pairs would be stale). A synthetic.yaml written before the options
    existed has them at their defaults, with its LiDAR preset's height and noise."""
    meta = root / "sequences" / seq.sequence / "synthetic.yaml"
    if not meta.is_file():
        return False
    info = yaml.safe_load(meta.read_text())
    recorded = generator_settings(lidar_preset(info.get("lidar", "hdl64")))
    recorded.update({key: info[key] for key in recorded if key in info})
    recorded.update(seed=info.get("seed"), scans=info.get("scans"))
    wanted = {**seq.generator_settings(), "seed": seq.seed, "scans": seq.scans}
    differ = [f"{key} {recorded[key]} (spec: {wanted[key]})" for key in wanted if recorded[key] != wanted[key]]
    if differ:
        raise ValueError(
            f"sequence {seq.sequence} under {root} was generated with {', '.join(differ)}; remove sequences/"
            f"{seq.sequence}, cache/*/{seq.sequence} and pairs/{seq.sequence}*.csv to generate it anew"
        )
    return True


def cache_scans(root: Path, spec: DataSpec, seq: SequenceSpec, progress: bool = True) -> Path:
    folder = cache_dir(root, seq.sequence, spec.voxel_size, spec.max_range)
    folder.mkdir(parents=True, exist_ok=True)
    kitti = KittiSequence(root, seq.sequence)
    for i in tqdm(
        range(len(kitti)), desc=f"cache {seq.sequence}", unit="scan", mininterval=10, disable=None if progress else True
    ):
        path = folder / f"{i:06d}.npy"
        if not path.is_file():
            xyz = voxel_downsample(clean_cloud(kitti.scan(i)[:, :3], spec.max_range), spec.voxel_size)
            tmp = path.with_suffix(".tmp.npy")
            np.save(tmp, xyz.astype(np.float32))
            tmp.replace(path)
    return folder


def load_cached(folder: Path, index: int) -> np.ndarray:
    return np.load(folder / f"{index:06d}.npy")


def drive_pairs(poses: np.ndarray, spec: DataSpec, seed: int, lookahead: int = 200) -> list[ScanPair]:
    """Pairs along the drive with source and target min..max distance apart (random partner)."""
    d, rng = spec.drive, np.random.default_rng([seed, 77])
    positions = poses[:, :3, 3]
    pairs = []
    for i in range(0, len(poses) - 1, d.every):
        window = positions[i + 1 : i + 1 + lookahead]
        distance = np.linalg.norm(window - positions[i], axis=1)
        far = np.flatnonzero((distance >= d.min_distance) & (distance <= d.max_distance))
        for k in rng.choice(far, size=min(d.per_scan, len(far)), replace=False) if len(far) else []:
            j = i + 1 + int(k)
            src, tgt = (i, j) if rng.random() < 0.5 else (j, i)
            pairs.append(ScanPair(src, tgt, relative_transform(poses, src, tgt), kind="kitti10m"))
    return pairs


def mine_sequence(root: Path, spec: DataSpec, seq: SequenceSpec, split: str, progress: bool = True) -> int:
    """KITTI 10 m pairs + loop pairs -> pairs/<seq>.csv; drive pairs -> pairs/<seq>_drive.csv."""
    out = pairs_path(root, seq.sequence)
    drive_out = pairs_path(root, seq.sequence, "drive")
    if out.is_file() and drive_out.is_file():
        return 0
    kitti = KittiSequence(root, seq.sequence)
    folder = cache_dir(root, seq.sequence, spec.voxel_size, spec.max_range)
    config = PairMiningConfig(
        voxel_size=spec.voxel_size,
        min_overlap=spec.min_overlap,
        refine=spec.refine_ground_truth,
        kitti_stride=spec.train_kitti_stride if split == "train" else None,
    )
    load = lambda i: load_cached(folder, i)  # noqa: E731
    pairs = mine_pairs(kitti.poses, kitti.times, load, config, progress=progress)
    save_pairs(out, pairs)
    scans = VoxelizedScans(load, spec.voxel_size)
    extra = label_pairs(
        drive_pairs(kitti.poses, spec, seq.seed), scans, spec.min_overlap, spec.refine_ground_truth, progress=progress
    )
    save_pairs(drive_out, extra)
    return len(pairs) + len(extra)


def prepare_sequence(root: Path, spec: DataSpec, seq: SequenceSpec, progress: bool = True) -> str:
    split = spec.split_of(seq.sequence)
    if not generated(root, seq):

        def generate(revisits: int) -> None:
            generate_sequence(
                root,
                seq.sequence,
                seq.seed,
                seq.scans,
                seq.style_config(),
                seq.lidar_config(),
                seq.scan_spacing,
                revisits,
                progress=progress,
                motion_distortion=seq.motion_distortion,
                dynamic_objects=seq.dynamic_objects,
                clutter_scale=seq.clutter_scale,
            )

        try:
            generate(seq.revisits)
        except RuntimeError as error:  # no route with that many revisits: keep the seed, drop the guarantee
            print(f"warning: sequence {seq.sequence}: {error}; generating without guaranteed revisits", flush=True)
            generate(0)
    cache_scans(root, spec, seq, progress)
    count = mine_sequence(root, spec, seq, split, progress)
    return f"{split} {seq.sequence}: {seq.style} {seq.lidar_config().name} {seq.scans} scans, {count} new pairs"
