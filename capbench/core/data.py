"""Where the files a run needs live: the prompts, the example configs, the demo cassette.

In a checkout they are the repository's top-level `prompts/`, `configs/` and
`fixtures/` (the editable source). A built wheel carries copies of them as package data
under `capbench/_data/` (`setup.py` maps them there), so an installed capbench runs from
any directory without the repository.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

DataFolder = Literal["prompts", "configs", "fixtures"]
_PACKAGE = Path(__file__).resolve().parents[1]  # the capbench package


def data_dir(name: DataFolder) -> Path:
    """The folder `name`: the checkout's own when capbench runs from one, else the wheel's."""
    checkout = _PACKAGE.parent
    if (checkout / "pyproject.toml").is_file() and (checkout / name).is_dir():
        return checkout / name
    return _PACKAGE / "_data" / name
