"""Shared fixtures: the shipped recipes and small scenes."""

from __future__ import annotations

from pathlib import Path

import pytest

from blendctl.recipe import Recipe, load_recipe, recipes_dir

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def touch_recipe() -> Recipe:
    """The shipped ``touch`` recipe."""
    return load_recipe(recipes_dir() / "touch.yaml")


@pytest.fixture(scope="session")
def touch_text() -> str:
    """YAML text of the ``touch`` recipe."""
    return (recipes_dir() / "touch.yaml").read_text(encoding="utf-8")
