"""`predator-ros benchmark registration` on a tiny generated sequence, and the sections it writes."""

import json

import pytest
import torch
from training_helpers import make_tiny_data

from predator_ros.benchmarks import registration as benchmark
from predator_ros.benchmarks.results import replace_section
from predator_ros.model import ModelConfig, PredatorModel, save_checkpoint


@pytest.fixture(scope="module")
def data_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("bench") / "data"
    make_tiny_data(root)
    return root


def test_cli_with_untrained_predator_writes_json_and_markdown(data_root, tmp_path):
    torch.manual_seed(0)
    weights = tmp_path / "untrained.pt"
    save_checkpoint(weights, PredatorModel(ModelConfig.cpu_lean()))
    doc = tmp_path / "BENCHMARKS.md"
    doc.write_text("# Benchmarks\n\n## Model\n\nkeep me\n\n## Registration\n\nold numbers\n\n## Node\n\nkeep too\n")
    out = tmp_path / "results.json"
    assert (
        benchmark.main(
            [
                "--weights",
                str(weights),
                "--data-root",
                str(data_root),
                "--sequences",
                "00",
                "--max-pairs-per-bucket",
                "1",
                "--cached-clouds",
                "--threads",
                "1",
                "--no-progress",
                "--methods",
                "predator",
                "fpfh_ransac",
                "gicp",
                "--out",
                str(out),
                "--write-markdown",
                str(doc),
                "--note",
                "plumbing test",
            ]
        )
        == 0
    )
    result = json.loads(out.read_text())
    groups = {row["group"] for row in result["rows"]}
    assert "kitti10m" in groups and any(g.startswith("overlap ") for g in groups)
    assert {row["method"] for row in result["rows"]} == {"predator", "fpfh_ransac", "gicp"}
    recalls = [row[k] for row in result["rows"] for k in ("recall_ransac", "recall_refined") if row[k] is not None]
    assert recalls and all(0.0 <= r <= 1.0 for r in recalls)
    predator = [r for r in result["records"] if r["method"] == "predator"]
    assert all(r["time_encoded"] > 0 and r["encoded_matches_oneshot"] for r in predator)
    text = doc.read_text()
    assert "old numbers" not in text and "keep me" in text and "keep too" in text
    assert text.index("## Registration") < text.index("## Node") and "plumbing test" in text
    assert "--max-pairs-per-bucket 1" in text and "| predator | kitti10m |" in text


def test_clear_errors_for_missing_data_or_weights(data_root, tmp_path):
    with pytest.raises(SystemExit, match="predator-ros make-data"):
        benchmark.main(["--data-root", str(tmp_path / "nothing"), "--methods", "gicp"])
    with pytest.raises(SystemExit, match="weights .* not found"):
        benchmark.main(["--data-root", str(data_root), "--weights", str(tmp_path / "none.pt")])


def test_replace_section_appends_when_missing():
    assert replace_section("# B\n\n## Model\n\nx\n", "## Registration", "table").endswith(
        "## Registration\n\ntable\n\n"
    )


def test_subsection_is_kept_by_its_parent_and_inserted_at_its_end():
    doc = "# B\n\n## Registration\n\nold\n\n```\n# a shell comment, not a heading\n```\n\n## Node\n\nn\n"
    doc = replace_section(doc, "### Back-end sweep", "sweep", parent="## Registration")
    assert doc.index("## Registration") < doc.index("### Back-end sweep") < doc.index("## Node")
    doc = replace_section(doc, "## Registration", "new")
    assert "old" not in doc and "shell comment" not in doc and "sweep" in doc
    assert doc.index("new") < doc.index("### Back-end sweep") < doc.index("## Node")
