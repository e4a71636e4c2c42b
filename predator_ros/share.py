"""The installed share directory of predator_ros: what setup.py's data_files install next to the
package (package.xml, config/, the sample bag), so the installed code finds them without a checkout.

A pip install (a venv) and a colcon install (install/predator_ros) both put it at
<prefix>/share/predator_ros, where <prefix> is an ancestor of the installed package; a checkout on
PYTHONPATH falls back to the share directory of the running interpreter's prefix.
"""

from __future__ import annotations

import sys
from pathlib import Path

PACKAGE = "predator_ros"


def share_directory() -> Path:
    """<prefix>/share/predator_ros of the install that holds this module (the one with package.xml),
    else that of sys.prefix (which may not exist: callers report the missing file they wanted)."""
    for prefix in Path(__file__).resolve().parents:
        candidate = prefix / "share" / PACKAGE
        if (candidate / "package.xml").is_file():
            return candidate
    return Path(sys.prefix) / "share" / PACKAGE


SHARE = share_directory()
SAMPLE_BAG = SHARE / "bags" / "sample_drive"
SAMPLE_REVERSE_BAG = SHARE / "bags" / "sample_drive_reverse"  # its second session (make_second_session)
SAMPLE_CONFIG = SHARE / "config" / "replay_sample.yaml"
