"""Batch mode on a local Ray: two sessions of one drive (its revisit of the start falls between them) give
the same loops, in the same order, as the serial run (workers=1, no Ray)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from replay_fixtures import revisit_bag

from predator_ros.batch import BatchSettings, run_batch
from predator_ros.benchmarks.batch import split_bag
from predator_ros.mapping import MappingConfig, with_updates

# The revisit bag's settings (replay_fixtures.LOOP_SETTINGS): a 12 s drive back past its start.
SETTINGS = BatchSettings(config=with_updates(MappingConfig(), {"loop.min_time_gap": 5.0}))


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    return split_bag(revisit_bag(), tmp_path_factory.mktemp("batch"), 2)


def test_ray_batch_gives_the_loops_of_the_serial_run(sessions, tmp_path):
    import ray

    serial = run_batch(sessions, tmp_path / "serial", 1, settings=SETTINGS, use_ray=False)
    parallel = run_batch(sessions, tmp_path / "ray", 2, settings=SETTINGS)
    assert not ray.is_initialized()  # the Ray it started is shut down
    cross = [loop for loop in serial.loop_table() if loop[0] != loop[2]]
    assert any(accepted for *_, accepted in cross), serial.loop_table()
    assert parallel.loop_table() == serial.loop_table()
    for a, b in zip(parallel.loops, serial.loops):
        np.testing.assert_allclose(a.record.T_target_source, b.record.T_target_source, atol=1e-6)
    assert parallel.T_map_odom[1] is not None
    np.testing.assert_allclose(parallel.trajectories[1], serial.trajectories[1], atol=1e-6)
    summary = json.loads((tmp_path / "ray" / "summary.json").read_text())
    assert [
        (loop["source_bag"], loop["source_id"], loop["target_bag"], loop["target_id"], loop["accepted"])
        for loop in summary["loops"]
    ] == parallel.loop_table()
    assert set(summary["timings"]) == {"sessions", "retrieval", "encode", "verify", "pose_graph"}
    assert summary["timings"]["verify"]["tasks"] == len(cross)
