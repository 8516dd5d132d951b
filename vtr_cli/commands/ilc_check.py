"""``vtr ilc check``: the convergence figures of a map's last (or a given) memory update."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

from vtr_cli.control.convergence import ConvergenceCheck
from vtr_cli.control.learning import check_trial, trial_errors
from vtr_cli.control.lifted import PlantModel
from vtr_cli.errors import TrialError
from vtr_cli.params import ControllerParams, IlcParams
from vtr_cli.store.mapstore import load_map
from vtr_cli.store.trials import list_trials, read_steps, read_summary


@dataclass(frozen=True)
class IlcCheckConfig:
    map_dir: Path
    trial: int | None = None  # None: the last stored trial


@dataclass(frozen=True)
class IlcCheckResult:
    """The linearized trial-to-trial map of the update learned from ``trial``."""

    trial: int
    vertices: int
    spectral_radius: float
    max_singular_value: float
    converges: bool
    monotonic: bool
    verdict: str
    ilc_params: dict
    plant_model: dict

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def verdict(check: ConvergenceCheck) -> str:
    """The check in words: NaN figures (no vertex learned) are not measured, not marginal."""
    if math.isnan(check.spectral_radius):
        return "not measured (no vertex learned)"
    return ("converges monotonically" if check.monotonic else
            "converges" if check.converges else
            "does not converge" if check.diverges else
            "marginal (spectral radius within 5 % of 1)")


def ilc_check(cfg: IlcCheckConfig) -> IlcCheckResult:
    """Recompute the convergence check of a stored trial (linearized about that trial)."""
    vmap = load_map(cfg.map_dir)
    trials = list_trials(vmap)
    if not trials:
        raise TrialError(f"{cfg.map_dir}: no trials yet; run `vtr repeat --trial 1` first")
    trial = trials[-1] if cfg.trial is None else cfg.trial
    if trial not in trials:
        raise TrialError(f"{cfg.map_dir}: no trial {trial} (trials {trials[0]}-{trials[-1]})")
    summary = read_summary(vmap, trial)
    steps = read_steps(vmap, trial)
    fields = {f.name for f in dataclasses.fields(IlcParams)}
    stored = summary.get("ilc_params", {})
    # a trial stored before eq. (2)'s gains had a speed learned with them as given
    ilc = IlcParams(**{"gain_speed_mps": 0.0,
                       **{k: v for k, v in stored.items() if k in fields}})
    controller = ControllerParams(**summary.get("controller", {}))
    plant = PlantModel(**summary.get("plant_model", {}))
    n = len(vmap.vertices)
    # the check the update made: the same errors (without the steps that did not teach)
    check, _, _ = check_trial(vmap.vertices.distance_m, trial_errors(steps, n), controller, ilc,
                              plant)
    return IlcCheckResult(trial, n, check.spectral_radius, check.max_singular_value,
                          check.converges, check.monotonic, verdict(check),
                          dataclasses.asdict(ilc),
                          dataclasses.asdict(plant))
