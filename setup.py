"""Packaging beyond what pyproject.toml can say: the top-level data folders go into the wheel.

`prompts/`, `configs/` and `fixtures/` stay at the top of the repository, where people edit
them; the wheel carries them as the packages `capbench._data.<folder>` (see capbench/core/data.py).
"""

from setuptools import find_packages, setup

DATA_FOLDERS = {f"capbench._data.{name}": name for name in ("prompts", "configs", "fixtures")}

setup(
    packages=find_packages(include=["capbench", "capbench.*"]) + list(DATA_FOLDERS),
    package_dir=DATA_FOLDERS,
)
