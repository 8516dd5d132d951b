"""Map store helpers: a keyframe of random features, a trial's steps (made, or edited in
place)."""

import json

import numpy as np
import pandas as pd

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


def steps_frame(n: int = 5) -> pd.DataFrame:
    """A trial's step table of ``n`` localized steps, one a vertex from vertex 0."""
    return pd.DataFrame({
        "step": range(n), "time_s": np.arange(n) * 0.1, "vertex": range(n),
        "distance_m": np.arange(n) * 0.2, "longitudinal_error_m": 0.0,
        "lateral_error_m": np.linspace(0, 0.1, n), "heading_error_rad": 0.01,
        "speed_mps": 0.35, "omega_fb_radps": 0.0, "omega_ff_radps": 0.0,
        "omega_cmd_radps": 0.0, "status": "localized",
    })
