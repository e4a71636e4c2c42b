"""Save and load lists of ScanPair as CSV or JSON (chosen by the file suffix), so mining runs once.

CSV columns: source, target, kind, overlap, bucket, then the top 3x4 of T_target_source row-major
(T00 ... T23). Floats are written with 17 significant digits, so a round trip is exact.
JSON: {"format": "predator_ros.pairs", "version": 1, "pairs": [{..., "T_target_source": 4x4}]}.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from predator_ros.data.pairs import BUCKETS, PAIR_KINDS, ScanPair

_MATRIX_COLUMNS = [f"T{r}{c}" for r in range(3) for c in range(4)]
_CSV_COLUMNS = ["source", "target", "kind", "overlap", "bucket", *_MATRIX_COLUMNS]
_JSON_FORMAT = "predator_ros.pairs"


def save_pairs(path: str | Path, pairs: Sequence[ScanPair]) -> None:
    """Write pairs to `path` (.csv or .json); parent folders are created."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".csv":
        with path.open("w", newline="") as stream:
            writer = csv.writer(stream)
            writer.writerow(_CSV_COLUMNS)
            for p in pairs:
                matrix = [f"{v:.17g}" for v in np.asarray(p.T_target_source)[:3].ravel()]
                writer.writerow([p.source, p.target, p.kind, f"{p.overlap:.17g}", p.bucket, *matrix])
    elif path.suffix == ".json":
        records = [
            {
                "source": p.source,
                "target": p.target,
                "kind": p.kind,
                "overlap": None if math.isnan(p.overlap) else p.overlap,
                "bucket": p.bucket,
                "T_target_source": np.asarray(p.T_target_source).tolist(),
            }
            for p in pairs
        ]
        path.write_text(json.dumps({"format": _JSON_FORMAT, "version": 1, "pairs": records}, indent=1))
    else:
        raise ValueError(f"{path}: pair lists are saved as .csv or .json, not {path.suffix!r}")


def load_pairs(path: str | Path) -> list[ScanPair]:
    """Read pairs written by save_pairs; a malformed file raises ValueError naming file and record."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"pair list {path} does not exist")
    if path.suffix == ".csv":
        with path.open(newline="") as stream:
            reader = csv.DictReader(stream)
            if reader.fieldnames != _CSV_COLUMNS:
                raise ValueError(f"{path}: expected CSV header {','.join(_CSV_COLUMNS)}")
            rows = [(f"{path}:{n + 2}", row, None) for n, row in enumerate(reader)]
    elif path.suffix == ".json":
        try:
            document = json.loads(path.read_text())
        except json.JSONDecodeError as error:
            raise ValueError(f"{path}: not valid JSON ({error})") from error
        if not isinstance(document, dict) or document.get("format") != _JSON_FORMAT:
            raise ValueError(f"{path}: not a predator_ros pair list (missing format {_JSON_FORMAT!r})")
        rows = [(f"{path}: pair {n}", rec, rec.get("T_target_source")) for n, rec in enumerate(document["pairs"])]
    else:
        raise ValueError(f"{path}: pair lists are .csv or .json, not {path.suffix!r}")
    return [_pair_from_record(where, record, matrix) for where, record, matrix in rows]


def _pair_from_record(where: str, record: dict, matrix) -> ScanPair:
    try:
        if matrix is None:
            T = np.eye(4)
            T[:3] = np.array([float(record[c]) for c in _MATRIX_COLUMNS]).reshape(3, 4)
        else:
            T = np.array(matrix, dtype=float).reshape(4, 4)
        overlap = float("nan") if record["overlap"] in (None, "") else float(record["overlap"])
        pair = ScanPair(
            int(record["source"]), int(record["target"]), T, overlap, str(record["kind"]), str(record["bucket"] or "")
        )
    except (KeyError, TypeError, ValueError) as error:
        raise ValueError(f"{where}: malformed pair record ({error!r})") from error
    if pair.kind not in PAIR_KINDS or pair.bucket not in ("", *BUCKETS):
        raise ValueError(f"{where}: unknown kind {pair.kind!r} or bucket {pair.bucket!r}")
    return pair
