"""``vtr ilc tune``: sweep a learning law's gains on the simulator and keep the best.

Each candidate runs in its own process (``--jobs``, both cores by default): a fresh map taught
in the simulator, then ``trials`` repeat trials localized from the truth. Candidates are ranked
by the reductions of the maximum lateral and heading errors past the start blend from the first
trial to the last (their geometric mean), those that converge monotonically first (no trial's
RMS lateral error past the start blend above the one before by more than ``NOISE_M``). Past the
blend, because the start offset is random from trial to trial and no law can learn it: it
floors every candidate's whole-trial maximum alike and would flatten the ranking. The best
settings can be written to a map (``tuning.json``), where ``vtr repeat`` takes them.
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import logging
import math
import multiprocessing
import os
import tempfile
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from vtr_cli.commands.repeat import RepeatConfig, repeat
from vtr_cli.commands.teach import TeachConfig, teach
from vtr_cli.control.convergence import MARGIN
from vtr_cli.control.laws import REGISTRY
from vtr_cli.errors import VtrError
from vtr_cli.sim.scenario import load_scenario
from vtr_cli.store.lock import map_lock
from vtr_cli.store.mapstore import load_map
from vtr_cli.tuning import write_tuning

log = logging.getLogger(__name__)

NOISE_M = 0.005

# each law's default sweep (control.laws.REGISTRY: each setting's values hold its default with
# one on either side, so that a sweep can say whether anything beats it)
GRIDS: dict[str, dict[str, tuple[float, ...]]] = {n: law.grid for n, law in REGISTRY.items()}


@dataclass(frozen=True)
class TuneConfig:
    scenario_path: Path
    law: str = "p"
    trials: int = 6
    jobs: int = 0  # 0: one per core
    grid: dict[str, tuple[float, ...]] | None = None  # None: GRIDS[law]
    map_dir: Path | None = None  # write the best settings to this map's tuning.json
    progress: Callable[[int, int], None] | None = None  # (candidates done, candidates)


@dataclass(frozen=True)
class TuneResult:
    """Every candidate, best first, and the settings kept."""

    law: str
    trials: int
    rows: list[dict] = field(default_factory=list)
    best: dict = field(default_factory=dict)
    written: str | None = None

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def score(row: dict) -> tuple:
    """Sort key, best first: monotonic ones first, of those the ones whose last update the
    convergence check does not call divergent (a radius of 1.05 or more can look fine for a
    dozen trials and then grow: docs/guide/learning.md, Safe learning), then by the mean
    reduction."""
    radius = row.get("spectral_radius", math.nan)
    return (not row["monotonic"], bool(radius >= 1.0 + MARGIN), -row["reduction"])


def rank(rows: list[dict]) -> list[dict]:
    """Candidates ordered best first (see :func:`score`)."""
    return sorted(rows, key=score)


def summarize(gains: dict, trials: list[dict]) -> dict:
    """A candidate's row from its trials' summaries (first and last trial, monotonicity)."""
    a, b = trials[0], trials[-1]
    rms = [t["rms_lateral_error_after_ic_m"] for t in trials]
    monotonic = all(y <= x + NOISE_M for x, y in zip(rms[:-1], rms[1:], strict=True)) and \
        all(t["interventions"] == 0 for t in trials)
    lat = a["max_lateral_error_after_ic_m"] / max(b["max_lateral_error_after_ic_m"], 1e-9)
    head = a["max_heading_error_after_ic_deg"] / max(b["max_heading_error_after_ic_deg"], 1e-9)
    return {**gains, "lateral_reduction": lat, "heading_reduction": head,
            "reduction": math.sqrt(lat * head), "monotonic": monotonic,
            "last_max_lateral_error_m": b["max_lateral_error_m"],
            "last_max_lateral_error_after_ic_m": b["max_lateral_error_after_ic_m"],
            "last_max_heading_error_deg": b["max_heading_error_deg"],
            "spectral_radius": b.get("convergence_spectral_radius", math.nan)}


def _simulate(args: tuple[str, str, dict, int]) -> dict:
    """One candidate in its own process: teach, then the trials, in a temporary folder."""
    scenario_path, law, gains, trials = args
    logging.getLogger("vtr_cli").setLevel(logging.ERROR)  # the table says what matters
    with tempfile.TemporaryDirectory(prefix="vtr-tune-") as tmp:
        m = Path(tmp) / "map"
        teach(TeachConfig(map_dir=m, scenario_path=Path(scenario_path)))
        write_tuning(m, {"law": law, **gains})
        out = [repeat(RepeatConfig(map_dir=m, scenario_path=Path(scenario_path), trial=t,
                                   localization="truth")).to_dict()
               for t in range(1, trials + 1)]
    return summarize({"law": law, **gains}, out)


BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


@contextlib.contextmanager
def _single_threaded_children() -> Iterator[None]:
    """Processes started inside inherit one BLAS thread (the variables are read at import)."""
    saved = {k: os.environ.get(k) for k in BLAS_THREAD_VARIABLES}
    os.environ.update({k: "1" for k in BLAS_THREAD_VARIABLES})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def tune(cfg: TuneConfig, evaluate: Callable[[tuple], dict] | None = None) -> TuneResult:
    """Sweep the grid (``evaluate`` replaces the simulator, for tests) and rank the results."""
    if cfg.law not in GRIDS:
        raise VtrError(f"unknown law {cfg.law!r}; use one of {', '.join(GRIDS)}")
    if cfg.trials < 2:
        raise VtrError("--trials must be at least 2 to measure a reduction")
    load_scenario(cfg.scenario_path)  # a bad scenario fails here, once, not in every job
    with contextlib.ExitStack() as stack:
        if cfg.map_dir is not None:
            load_map(cfg.map_dir)  # it must be a map: said before the sweep, not after it
            # held from before the sweep until tuning.json is written: a map in use is
            # refused now, and no repeat reads the file half-way through
            stack.enter_context(map_lock(cfg.map_dir))
        return _sweep(cfg, evaluate)


def _sweep(cfg: TuneConfig, evaluate: Callable[[tuple], dict] | None) -> TuneResult:
    """The sweep of ``tune``, its ranking and, with a map, its tuning.json."""
    grid = cfg.grid or GRIDS[cfg.law]
    names = list(grid)
    candidates = [dict(zip(names, values, strict=True))
                  for values in itertools.product(*(grid[n] for n in names))]
    jobs = [(str(cfg.scenario_path), cfg.law, c, cfg.trials) for c in candidates]
    def done(results) -> list[dict]:
        rows = []
        for row in results:
            rows.append(row)
            if cfg.progress:
                cfg.progress(len(rows), len(jobs))
        return rows

    if evaluate is not None:
        rows = done(evaluate(j) for j in jobs)
    else:
        workers = cfg.jobs or os.cpu_count() or 1
        # fresh (spawned) workers with one BLAS thread each: forked ones would share the
        # parent's thread pool, and N workers x N BLAS threads spin against each other
        # (docs/design/localization-and-runtime.md)
        with _single_threaded_children(), ProcessPoolExecutor(
                max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            rows = done(pool.map(_simulate, jobs))
    rows = rank(rows)
    best = {k: rows[0][k] for k in ["law", *names]}
    written = None
    if cfg.map_dir is not None:
        written = str(write_tuning(Path(cfg.map_dir), best))
        log.info("wrote %s (%s): every later vtr repeat on this map runs with these [ilc] "
                 "settings over the scenario's or --params' (delete the file to stop)", written,
                 " ".join(f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}"
                          for k, v in best.items()))
    return TuneResult(cfg.law, cfg.trials, rows, best, written)
