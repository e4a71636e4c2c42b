"""Import a script of launchless_scripts/ as a module, so tests can call its main(argv) in-process."""

import importlib.util
import sys
from pathlib import Path

SCRIPTS = Path(__file__).resolve().parents[1] / "launchless_scripts"


def load_script(name: str):
    """The module of launchless_scripts/<name>.py (loaded once, registered in sys.modules)."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module
