"""Where the repository, its sample data and the real recordings (../shared/data) are."""

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "sample_data"
EXP1 = SAMPLE / "exp1-side-slope.toml"
EXP2 = SAMPLE / "exp2-valley-speed.toml"
SHARED = REPO.parent / "shared" / "data"


def shared(name: str) -> Path:
    """A folder of ../shared/data, or skip the test saying what is missing."""
    path = SHARED / name
    if not path.exists():
        pytest.skip(f"{path} is absent: the real recordings live in ../shared/data")
    return path
