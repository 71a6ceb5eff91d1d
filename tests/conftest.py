"""Shared fixtures: the real data in ../shared/data (skipped where absent) and the default synthetic scenes."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("SEMMAP_SHARED_DATA", REPO.parent / "shared" / "data"))


def shared_path(*parts: str) -> Path:
    """A path under ../shared/data; the calling test is skipped with a clear message when it is absent."""
    path = SHARED_DATA.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"real test data not found at {path} (set SEMMAP_SHARED_DATA to the shared/data folder)")
    return path


@pytest.fixture(scope="session")
def synthetic():
    """The default synthetic scenes (rendered once into the cache on first use)."""
    from semmap.data.synthetic import SyntheticScenes

    return SyntheticScenes(progress=False)


@pytest.fixture(scope="session")
def seven_scenes():
    """50 consecutive real 7-Scenes frames with ground-truth poses."""
    from semmap.data.frames import FramesDataset

    return FramesDataset(shared_path("7scenes_tsdf_fusion_python", "data"))
