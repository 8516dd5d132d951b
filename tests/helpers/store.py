"""Map store helpers: a keyframe of random features, a trial's steps edited in place."""

import json

import numpy as np

from vtr_cli.model.keyframe import Keyframe
from vtr_cli.store.trials import trial_dir


def keyframe(seed: int, n: int = 50) -> Keyframe:
    """A keyframe of ``n`` random features (pixels, descriptors, points, octaves, sizes,
    responses), the same for the same ``seed``."""
    rng = np.random.default_rng(seed)
    return Keyframe(rng.uniform(0, 300, (n, 2)).astype(np.float32),
                    rng.integers(0, 256, (n, 32), dtype=np.uint8),
                    rng.uniform(-5, 5, (n, 3)).astype(np.float32),
                    rng.integers(0, 8, n).astype(np.uint8),
                    rng.uniform(10, 60, n).astype(np.float32),
                    rng.uniform(0, 1, n).astype(np.float32))


def edit_steps(vmap, trial, column, value):
    """Set the first step's ``column`` to ``value`` with the checksums made anew (as a crafted
    table would have them)."""
    from vtr_cli.store.table import _canonical, _sha256

    f = trial_dir(vmap, trial) / "steps.csv"
    lines = f.read_text().splitlines()
    cols = lines[1].split(",")
    cols[lines[0].split(",").index(column)] = value
    lines[1] = ",".join(cols)
    body = "\n".join(lines) + "\n"
    f.write_text(body)
    side = f.with_name("steps.meta.json")
    meta = json.loads(side.read_text())
    meta["csv_sha256"] = _sha256(body)
    meta["sha256"] = _sha256(_canonical(meta))
    side.write_text(json.dumps(meta))
