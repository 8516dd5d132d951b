"""The ``vtr`` command: parses arguments, calls the core, prints results. Nothing else.

Exit codes: 0 ok, 1 error (a :class:`VtrError`, shown as one line), 2 usage, 3 finished
degraded (interventions, or the route not finished). Results go to stdout (``--json`` for
pipelines), logs and warnings to stderr.
"""

from __future__ import annotations

import json
import logging
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from vtr_cli import __version__
from vtr_cli.errors import EXIT_DEGRADED, EXIT_ERROR, EXIT_OK, VtrError


def _finish(result: Any, as_json: bool, degraded: bool = False) -> None:
    data = result.to_dict()
    if as_json:
        click.echo(json.dumps(data, default=str, allow_nan=True))
    else:
        for key, value in data.items():
            if isinstance(value, float):
                value = f"{value:.4g}" if math.isfinite(value) else "nan"
            elif isinstance(value, list) and value and isinstance(value[0], dict):
                continue
            click.echo(f"{key}: {value}")
    sys.exit(EXIT_DEGRADED if degraded else EXIT_OK)


def _call(fn: Callable, cfg: Any) -> Any:
    """Run a core function; a VtrError becomes one line on stderr and exit code 1."""
    try:
        return fn(cfg)
    except VtrError as exc:
        click.echo(f"vtr: error: {exc}", err=True)
        sys.exit(exc.exit_code)
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        click.echo(f"vtr: error: {where}{exc.strerror or exc}", err=True)
        sys.exit(EXIT_ERROR)


_existing_file = click.Path(exists=True, dir_okay=False, path_type=Path)
_dir = click.Path(file_okay=False, path_type=Path)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="vtr")
@click.option("-v", "--verbose", is_flag=True, help="More log output on stderr.")
def main(verbose: bool) -> None:
    """Visual teach and repeat with iterative learning control."""
    logging.basicConfig(level=logging.DEBUG if verbose else logging.INFO,
                        format="vtr: %(levelname)s: %(message)s", stream=sys.stderr)


@main.command()
@click.option("--sim", "scenario", type=_existing_file, required=True,
              help="Scenario file (TOML): the operator model drives its route.")
@click.option("--map", "map_dir", type=_dir, required=True, help="Map folder to create.")
@click.option("--force", is_flag=True, help="Replace an existing map (and its trials).")
@click.option("--json", "as_json", is_flag=True, help="Print the result as one JSON object.")
def teach(scenario: Path, map_dir: Path, force: bool, as_json: bool) -> None:
    """Teach a route: drive it once and store its path vertices as a map."""
    from vtr_cli.teach import TeachConfig
    from vtr_cli.teach import teach as run

    _finish(_call(run, TeachConfig(map_dir=map_dir, scenario_path=scenario, force=force)),
            as_json)


@main.command()
@click.option("--sim", "scenario", type=_existing_file, required=True,
              help="Scenario file (TOML): repeat closed loop in the simulator.")
@click.option("--map", "map_dir", type=_dir, required=True, help="Map folder made by teach.")
@click.option("--trial", type=click.IntRange(min=1), required=True,
              help="Trial number: 1, or one more than the last stored trial.")
@click.option("--speed", type=click.FloatRange(min=0.0, min_open=True, max=10.0), default=None,
              help="Repeat speed [m/s]; default: the scenario's speed for this trial.")
@click.option("--ilc", type=click.Choice(["on", "off"]), default="on", show_default=True,
              help="Apply and update the learned feedforward.")
@click.option("--no-curvature-ff", is_flag=True,
              help="Leave out the path-curvature feedforward (the paper's bare law).")
@click.option("--force", is_flag=True,
              help="Re-run an existing trial, discarding it and later ones.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as one JSON object.")
def repeat(scenario: Path, map_dir: Path, trial: int, speed: float | None, ilc: str,
           no_curvature_ff: bool, force: bool, as_json: bool) -> None:
    """Repeat the taught route once (trial N) and learn from it."""
    from vtr_cli.repeat import RepeatConfig
    from vtr_cli.repeat import repeat as run

    cfg = RepeatConfig(map_dir=map_dir, scenario_path=scenario, trial=trial, speed_mps=speed,
                       ilc=ilc == "on", curvature_ff=False if no_curvature_ff else None,
                       force=force)
    result = _call(run, cfg)
    _finish(result, as_json, degraded=result.degraded)


@main.command()
@click.option("--map", "map_dir", type=_dir, required=True, help="Map folder with trials.")
@click.option("--out", "out_dir", type=_dir, required=True, help="Folder for figures and table.")
@click.option("--format", "fmt", type=click.Choice(["png", "pdf", "svg"]), default="png",
              show_default=True, help="Figure file format.")
@click.option("--force", is_flag=True, help="Overwrite an existing report.")
@click.option("--json", "as_json", is_flag=True, help="Print the summary table as JSON.")
def report(map_dir: Path, out_dir: Path, fmt: str, force: bool, as_json: bool) -> None:
    """Draw error-vs-trial, error-vs-distance, path and speed figures and summary.csv."""
    from vtr_cli.report import ReportConfig
    from vtr_cli.report import report as run

    result = _call(run, ReportConfig(map_dir=map_dir, out_dir=out_dir, fmt=fmt, force=force))
    if as_json:
        _finish(result, True)
    import pandas as pd

    click.echo(pd.DataFrame(result.rows).to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    for f in result.files:
        click.echo(f"wrote {f}", err=True)
    sys.exit(EXIT_OK)
