"""predator-ros benchmark node runs end to end (a short drive into a real registrar process)
and writes its own subsection of the shared benchmarks file, leaving the other sections alone."""

from __future__ import annotations

from predator_ros.benchmarks import node


def test_benchmark_replays_a_short_drive_and_writes_its_section(tmp_path, capsys):
    benchmarks = tmp_path / "BENCHMARKS.md"
    benchmarks.write_text("# Benchmarks\n\n## Model\n\nkeep me\n")
    assert node.main(["--scans", "20", "--revisits", "0", "--beams", "16", "--write", str(benchmarks)]) == 0
    text = benchmarks.read_text()
    assert text.startswith("# Benchmarks\n\n## Model\n\nkeep me\n\n## Node\n")
    assert "### `fpfh_ransac`, odometry topic, 16 beams\n" in text
    assert "Counts: 20 scans published, 20 received (odometry: 20)" in text and "**Kept up: " in text
    out = capsys.readouterr().out
    assert "| scan callback (backlog wait, decode, odometry, keyframe, candidates) |" in out
    assert (
        "| - of which keyframe voxelising |" in out
        and "| odometry-edge ICP per keyframe (verification worker) |" in out
    )
