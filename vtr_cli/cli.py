"""The ``vtr`` command: parses arguments, calls the core, prints results. Nothing else.

Exit codes: 0 ok, 1 error (a :class:`VtrError`, shown as one line), 2 usage, 3 finished
degraded (interventions, or the route not finished). Results go to stdout (``--json`` for
pipelines), logs and warnings to stderr.
"""

from __future__ import annotations

import logging
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from vtr_cli import __version__
from vtr_cli.control.laws import LAWS
from vtr_cli.errors import EXIT_DEGRADED, EXIT_ERROR, EXIT_OK, VtrError, listed, one_line

# decimals of a float by its unit suffix: mm for metres, a hundredth of a degree or second
_DECIMALS = (("_m", 3), ("_deg", 2), ("_rad", 4), ("_radps", 4), ("_mps", 3), ("_s", 2),
             ("_fraction", 3), ("_hz", 1), ("_per_s", 1))


def _number(key: str, value: float) -> str:
    for suffix, places in _DECIMALS:
        if key.endswith(suffix):
            return f"{value:.{places}f}"
    return f"{value:.4g}"


def _human(key: str, value: Any) -> str | None:
    """One value as a person reads it; None for a value that is not there (null, NaN, empty)."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return None
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return _number(key, value)
    if isinstance(value, dict):
        parts = [(k, _human("", v)) for k, v in value.items()]  # settings: 4 digits
        return ", ".join(f"{k} {v}" for k, v in parts if v is not None) or None
    if isinstance(value, (list, tuple)):
        if not value or isinstance(value[0], dict):
            return None
        return ", ".join(str(_human(key, v)) for v in value)
    return str(value)


def _finish(result: Any, as_json: bool, degraded: bool = False,
            causes: list[str] | None = None) -> None:
    """Print a result (``--json``: strict JSON, unknown numbers as null) and exit; a degraded
    finish (exit 3) first says why in one WARNING line on stderr."""
    from vtr_cli.store.table import dumps_strict

    data = result.to_dict()
    if as_json:
        click.echo(dumps_strict(data, default=str))
    else:
        for key, value in data.items():
            text = _human(key, value)
            if text is not None:
                click.echo(f"{key}: {text}")
    if degraded:
        _warn_degraded(causes or getattr(result, "degraded_causes", None) or ["see the output"])
    sys.exit(EXIT_DEGRADED if degraded else EXIT_OK)


def _warn_degraded(causes: list[str]) -> None:
    """The one WARNING line of an exit 3: what went wrong, and where."""
    click.echo(f"vtr: WARNING: finished degraded (exit 3): {one_line('; '.join(causes))}",
               err=True)


_log = logging.getLogger("vtr_cli.cli")


def _exit_failed(message: str, code: int, as_json: bool) -> None:
    """Exit ``code`` after a failure already told on stderr; under ``--json`` (``as_json``)
    also as a JSON object on stdout (``error``, ``exit_code``), so that a pipeline reading
    stdout learns of the failure and why, not only that nothing came. Every failure of vtr
    (its own errors, click's usage errors) ends here."""
    if as_json:
        from vtr_cli.store.table import dumps_strict

        click.echo(dumps_strict({"error": message, "exit_code": code}))
    sys.exit(code)


def _fail(message: str, code: int) -> None:
    """Exit ``code`` with ``message`` as the one error line on stderr (and on stdout under
    ``--json``: :func:`_exit_failed`)."""
    click.echo(f"vtr: error: {message}", err=True)
    ctx = click.get_current_context(silent=True)
    _exit_failed(message, code, ctx is not None and bool(ctx.params.get("as_json")))


class _Vtr(click.Group):
    """The ``vtr`` group: a usage error (exit 2) is shown as click shows it (the usage, then
    ``Error: ...`` on stderr) and then ends as every failure does (:func:`_exit_failed`)."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True,
             **extra):
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, False, **extra)
        args = sys.argv[1:] if args is None else list(args)
        try:
            rv = super().main(args, prog_name, complete_var, False, **extra)
        except click.ClickException as e:
            e.show()
            options = args[:args.index("--")] if "--" in args else args
            _exit_failed(one_line(e.format_message()), e.exit_code, "--json" in options)
        except click.Abort:
            click.echo("Aborted!", err=True)
            sys.exit(EXIT_ERROR)
        sys.exit(rv if isinstance(rv, int) else EXIT_OK)


def _call(fn: Callable, cfg: Any) -> Any:
    """Run a core function; a VtrError becomes one line on stderr and its exit code (1). With
    ``-v``, the configuration it ran with and its wall time are debug lines on stderr."""
    _log.debug("%s: %s", getattr(fn, "__name__", "run"), cfg)
    t0 = time.perf_counter()
    try:
        result = fn(cfg)
    except VtrError as exc:
        _fail(one_line(str(exc)), exc.exit_code)
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        _fail(one_line(f"{where}{exc.strerror or exc}"), EXIT_ERROR)
    _log.debug("%s: done in %.2f s", getattr(fn, "__name__", "run"), time.perf_counter() - t0)
    return result


# a camera further than this from base_link is not on a robot (the largest field robots are
# tens of metres long): an --extrinsic beyond it is a typo or crafted, refused before any work
MAX_EXTRINSIC_M = 100.0


class FiniteFloat(click.FloatRange):
    """The type of every number option: a finite float (nan and inf are usage errors, exit 2,
    before any work), optionally within a range like click.FloatRange."""

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None
                ) -> float:
        rv = super().convert(value, param, ctx)
        if not math.isfinite(rv):
            self.fail(f"{value!r} is not a finite number", param, ctx)
        return rv

    def _describe_range(self) -> str:
        """The range for --help; nothing for an unbounded one (click's reads ``x<=None``)."""
        return "" if self.min is None and self.max is None else super()._describe_range()


_existing_file = click.Path(exists=True, dir_okay=False, path_type=Path)
_dir = click.Path(file_okay=False, path_type=Path)


class _OneLineFormatter(logging.Formatter):
    """Log lines as vtr's: a name from a file cannot split one or forge another."""

    def format(self, record: logging.LogRecord) -> str:
        return one_line(super().format(record))


@click.group(cls=_Vtr, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="vtr")
@click.option("-v", "--verbose", is_flag=True, help="More log output on stderr.")
def main(verbose: bool) -> None:
    """Visual teach and repeat with iterative learning control."""
    # vtr's own log lines at INFO; other libraries' only when they warn
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_OneLineFormatter("vtr: %(levelname)s: %(message)s"))
    logging.basicConfig(level=logging.WARNING, handlers=[handler])
    logging.getLogger("vtr_cli").setLevel(logging.DEBUG if verbose else logging.INFO)


def _stereo_options(f: Callable) -> Callable:
    """The options that choose a log's stereo pair and its calibration."""
    opts = [
        click.option("--left", help="Left image topic (default: detected)."),
        click.option("--right", help="Right image topic (default: detected)."),
        click.option("--left-info", help="Left CameraInfo topic (default: beside the image)."),
        click.option("--right-info", help="Right CameraInfo topic (default: beside the image)."),
        click.option("--calib", multiple=True, type=_existing_file,
                     help="Calibration instead of CameraInfo: a KITTI calib.txt or Kalibr "
                          "camchain.yaml, or twice (left, right) a ROS camera_info YAML or "
                          "EuRoC sensor.yaml."),
        click.option("--baseline", type=FiniteFloat(), default=None,
                     help="Stereo baseline [m], overriding the calibration's."),
        click.option("--rectified-fov", "rectified_fov", type=FiniteFloat(min=10.0, max=160.0),
                     default=None,
                     help="Fisheye cameras: horizontal field of view [deg] of the rectified "
                          "pinhole pair (default 90, or 90 % of the fisheye's if narrower; "
                          "repeat: the map's)."),
        click.option("--strict", is_flag=True,
                     help="Stop at the first corrupt message (default: skip it, count it, and "
                          "finish degraded, exit 3)."),
    ]
    for opt in reversed(opts):
        f = opt(f)
    return f


def _stereo(left, right, left_info, right_info, calib, baseline, strict=False,
            rectified_fov=None):
    from vtr_cli.logs.stereo import StereoOptions

    return StereoOptions(left, right, left_info, right_info, tuple(calib), baseline, strict,
                         rectified_fov)


class _Progress:
    """Progress of a long run on stderr, never stdout: on a terminal a bar redrawn in place,
    otherwise (a pipe, a log file, CI) one line per 10 %; nothing for runs under 2 s."""

    QUIET_S = 2.0

    def __init__(self, label: str, unit: str = "frames"):
        self.label, self.unit = label, unit
        self.tty = sys.stderr.isatty()
        self.t0 = time.monotonic()
        self.next_pct = 10
        self.drawn = False

    def __call__(self, done: int, total: int) -> None:
        elapsed = time.monotonic() - self.t0
        if elapsed < self.QUIET_S and done < total:
            return
        pct = min(100, 100 * done // total) if total > 0 else None
        of = f"/{total}" if total > 0 else ""
        if self.tty:
            if done % 5 and done != total:
                return
            bar = "" if pct is None else f"[{'#' * (pct // 5):20s}] {pct:3d}% "
            click.echo(f"\r{self.label}: {bar}{done}{of} {self.unit} ({elapsed:.0f} s)",
                       err=True, nl=False)
            self.drawn = True
            if done >= total > 0:
                click.echo("", err=True)
        elif pct is not None and pct >= self.next_pct:
            logging.getLogger("vtr_cli").info("%s: %d%% (%d%s %s, %.0f s)", self.label, pct,
                                              done, of, self.unit, elapsed)
            self.next_pct = pct // 10 * 10 + 10


@main.command()
@click.argument("log", required=False, type=click.Path(exists=True, path_type=Path))
@click.option("--sim", "scenario", type=_existing_file, default=None,
              help="Teach in the simulator instead: the operator model drives this scenario.")
@click.option("--map", "map_dir", type=_dir, required=True, help="Map folder to create.")
@_stereo_options
@click.option("--odometry", "odometry_topic", default=None,
              help="Take the route's poses from this Odometry/PoseStamped topic, not from VO.")
@click.option("--extrinsic", nargs=7, type=FiniteFloat(), default=None,
              help="base_link to left camera: x y z qx qy qz qw (default: /tf_static).")
@click.option("--force", is_flag=True, help="Replace an existing map (and its trials).")
@click.option("--json", "as_json", is_flag=True, help="Print the result as one JSON object.")
def teach(log: Path | None, scenario: Path | None, map_dir: Path, left, right, left_info,
          right_info, calib, baseline, rectified_fov, strict, odometry_topic, extrinsic,
          force: bool, as_json: bool) -> None:
    """Teach a route from a stereo LOG (or --sim SCENARIO) into a map of vertices and keyframes."""
    from vtr_cli.commands.teach import TeachConfig
    from vtr_cli.commands.teach import teach as run

    if (log is None) == (scenario is None):
        raise click.UsageError("give a LOG or --sim SCENARIO (one of them)")
    if extrinsic is not None and abs(math.hypot(*extrinsic[3:]) - 1.0) > 1e-3:
        raise click.BadParameter(f"the quaternion qx qy qz qw = {' '.join(map(str, extrinsic[3:]))}"
                                 f" has norm {math.hypot(*extrinsic[3:]):g}, not 1",
                                 param_hint="--extrinsic")
    if extrinsic is not None and math.hypot(*extrinsic[:3]) > MAX_EXTRINSIC_M:
        raise click.BadParameter(f"the camera is {math.hypot(*extrinsic[:3]):g} m from base_link;"
                                 f" a camera on a robot is within {MAX_EXTRINSIC_M:g} m of it "
                                 "(x y z are in metres)", param_hint="--extrinsic")
    cfg = TeachConfig(map_dir=map_dir, scenario_path=scenario, log=log,
                      stereo=_stereo(left, right, left_info, right_info, calib, baseline, strict,
                                     rectified_fov),
                      odometry_topic=odometry_topic, extrinsic=extrinsic, force=force,
                      progress=_Progress("teach"))
    result = _call(run, cfg)
    from vtr_cli.degraded import teach_causes

    causes = _call(teach_causes, result)  # it reads the map back
    _finish(result, as_json, degraded=bool(causes), causes=causes)


@main.command()
@click.argument("log", required=False, type=click.Path(exists=True, path_type=Path))
@click.option("--sim", "scenario", type=_existing_file, default=None,
              help="Scenario file (TOML): repeat closed loop in the simulator instead of a LOG.")
@click.option("--map", "map_dir", type=_dir, required=True, help="Map folder made by teach.")
@click.option("--trial", type=click.IntRange(min=1), required=True,
              help="Trial number: 1, or one more than the last stored trial.")
@_stereo_options
@click.option("--odometry", "odometry_topic", default=None,
              help="LOG: wheel odometry (Odometry or Twist): the measured speed, and dead "
                   "reckoning where even VO has nothing to track (default: /odom if the log "
                   "has it; a topic given must be there); 'none' for neither.")
@click.option("--params", "params_path", type=_existing_file, default=None,
              help="LOG: [controller] and [ilc] gains and the robot's [plant] (delay_s, lag_s, "
                   "yaw_gain, understeer, control_rate_hz, max_yaw_rate_dps) from this TOML; a "
                   "scenario file will do, its [robot] as the plant (default: built-in gains, "
                   "no plant model).")
@click.option("--speed", default=None, metavar="M/S|auto",
              help="--sim: repeat speed [m/s], or auto: raise it trial by trial while the "
                   "last trial stayed within --max-lateral-error; default: the scenario's.")
@click.option("--start-speed", type=FiniteFloat(min=0.0, min_open=True, max=10.0),
              default=None, help="--speed auto: trial 1's speed (default: the teach speed).")
@click.option("--speed-step", type=FiniteFloat(min=0.0, min_open=True), default=0.1,
              show_default=True, help="--speed auto: change per trial [m/s].")
@click.option("--max-speed", type=FiniteFloat(min=0.0, min_open=True, max=10.0),
              default=1.0, show_default=True, help="--speed auto: never above [m/s].")
@click.option("--max-lateral-error", type=FiniteFloat(min=0.0, min_open=True),
              default=0.25, show_default=True,
              help="--speed auto: raise the speed only after trials within this [m].")
@click.option("--ilc", type=click.Choice(["on", "off"]), default="on", show_default=True,
              help="Apply and update the learned feedforward.")
@click.option("--localization", type=click.Choice(["vision", "truth"]), default=None,
              help="--sim: vision relocalizes rendered images against the keyframes (default "
                   "when the map has them); truth: the simulator's truth plus noise.")
@click.option("--experiences", type=click.IntRange(0, 64), default=4, show_default=True,
              help="Vision: relocalize against up to this many experiences a vertex (views "
                   "earlier repeats added where the map matched poorly) besides the teach "
                   "keyframe, and keep at most this many; 0: the teach keyframes only.")
@click.option("--record", "record", type=click.Path(path_type=Path), default=None,
              help="--sim: write the trial's stereo log (LOG.mcap, or DIR/ for a rosbag2 folder).")
@click.option("--record-format", type=click.Choice(["raw", "png", "jpeg"]), default="jpeg",
              show_default=True, help="Images of the --record log.")
@click.option("--time-of-day", "time_of_day", type=FiniteFloat(min=0.0, max=24.0), default=None,
              metavar="H", help="Solar hour of the pass's light (default: the scenario's "
              "[light]); refused outside daylight.")
@click.option("--no-curvature-ff", is_flag=True,
              help="Leave out the path-curvature feedforward (the paper's bare law).")
@click.option("--wait", "wait_s", type=FiniteFloat(min=0.0), default=0.0,
              show_default=True,
              help="Seconds to wait for a map another vtr process is using (then refuse).")
@click.option("--law", type=click.Choice(LAWS), default=None,
              help="Learning law (default: the scenario's [ilc] law, else p, the paper's).")
@click.option("--safe", is_flag=True,
              help="Refuse a memory update the convergence check says would not converge "
                   "(the trial is stored, the memory kept, exit 3).")
@click.option("--force", is_flag=True,
              help="Re-run an existing trial, discarding it and later ones; overwrite --record.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as one JSON object.")
def repeat(log: Path | None, scenario: Path | None, map_dir: Path, trial: int, left, right,
           left_info, right_info, calib, baseline, rectified_fov, strict, odometry_topic: str,
           params_path: Path | None,
           speed: str | None, start_speed: float | None, speed_step: float,
           max_speed: float, max_lateral_error: float, ilc: str, localization: str | None,
           experiences: int, record: Path | None,
           record_format: str, time_of_day: float | None, no_curvature_ff: bool,
           law: str | None, wait_s: float, safe: bool, force: bool, as_json: bool) -> None:
    """Repeat the taught route once (trial N) on a recorded stereo LOG or in the simulator
    (--sim), and learn from it."""
    from vtr_cli.commands.repeat import RepeatConfig, SpeedAuto
    from vtr_cli.commands.repeat import repeat as run

    auto = None
    if speed == "auto":
        auto = SpeedAuto(start_speed, speed_step, max_lateral_error, max_speed)
        speed = None
    elif speed is not None:
        try:
            speed = float(speed)
        except ValueError:
            raise click.BadParameter(f"{speed!r} is not a speed in m/s nor 'auto'",
                                     param_hint="--speed") from None
        if not 0.0 < speed <= 10.0:
            raise click.BadParameter("must be in (0, 10] m/s", param_hint="--speed")
    if (log is None) == (scenario is None):
        raise click.UsageError("give a LOG or --sim SCENARIO (one of them)")
    if log is not None and (record or speed or auto or localization or time_of_day is not None):
        raise click.UsageError("--record, --speed, --localization and --time-of-day are for "
                               "--sim")
    if scenario is not None and params_path is not None:
        raise click.UsageError("--params is for a LOG; the scenario holds the gains")
    cfg = RepeatConfig(map_dir=map_dir, trial=trial, scenario_path=scenario, log=log,
                       stereo=_stereo(left, right, left_info, right_info, calib, baseline, strict,
                                      rectified_fov),
                       params_path=params_path, speed_mps=speed, speed_auto=auto,
                       ilc=ilc == "on",
                       curvature_ff=False if no_curvature_ff else None, force=force,
                       localization=localization, record=record,
                       record_compressed=None if record_format == "raw" else record_format,
                       safe=safe, wait_s=wait_s, law=law,
                       odometry_topic=None if odometry_topic == "none" else
                       odometry_topic or "/odom",
                       odometry_required=odometry_topic not in (None, "none"),
                       experiences=experiences, progress=_Progress("repeat", "steps"),
                       time_of_day_h=time_of_day)
    result = _call(run, cfg)
    _finish(result, as_json, degraded=result.degraded)


@main.command()
@click.argument("maps", nargs=-1, type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--map", "map_dir", type=_dir, default=None, help="Map folder with trials.")
@click.option("--compare", is_flag=True,
              help="Compare the learning curves of the MAPS given (laws, gains) in one figure.")
@click.option("--out", "out_dir", type=_dir, required=True, help="Folder for figures and table.")
@click.option("--format", "fmt", type=click.Choice(["png", "pdf", "svg"]), default="png",
              show_default=True, help="Figure file format.")
@click.option("--force", is_flag=True, help="Overwrite an existing report.")
@click.option("--json", "as_json", is_flag=True, help="Print the summary table as JSON.")
def report(maps: tuple[Path, ...], map_dir: Path | None, compare: bool, out_dir: Path, fmt: str,
           force: bool, as_json: bool) -> None:
    """Draw error-vs-trial, error-vs-distance, path and speed figures and summary.csv of --map;
    or, with --compare MAP [MAP ...], the learning curves of several maps in one figure."""
    from vtr_cli.commands.report import ReportConfig
    from vtr_cli.commands.report import report as run

    if compare != bool(maps) or (compare and map_dir) or not (compare or map_dir):
        raise click.UsageError("give --map MAP, or --compare MAP [MAP ...]")
    result = _call(run, ReportConfig(map_dir=map_dir, out_dir=out_dir, fmt=fmt, force=force,
                                     compare=maps))
    if as_json:
        _finish(result, True)
    import pandas as pd

    table = pd.DataFrame(result.rows).dropna(axis=1, how="all")  # gains of other laws
    click.echo(table.to_string(index=False, na_rep="-", float_format=lambda v: f"{v:.3f}"))
    for f in result.files:
        click.echo(f"wrote {f}", err=True)
    sys.exit(EXIT_OK)


@main.command()
@click.argument("log", required=False, type=click.Path(exists=True, path_type=Path))
@click.option("--map", "map_dir", type=_dir, default=None,
              help="Show what this map holds instead: vertices, keyframes, trials, and the "
                   "experiences of each vertex with their bytes.")
@_stereo_options
@click.option("--json", "as_json", is_flag=True, help="Print the result as one JSON object.")
def info(log: Path | None, map_dir: Path | None, left, right, left_info, right_info, calib,
         baseline, rectified_fov, strict, as_json: bool) -> None:
    """Show what a LOG holds (storage, files, size, time range, topics with types, counts and
    rates), then the stereo pair and calibration vtr would use; exit 1, after the listing, when
    teach could not run on it (the line says what is missing). With --map, what a map holds."""
    from vtr_cli.commands.info import InfoConfig
    from vtr_cli.commands.info import info as run

    if (log is None) == (map_dir is None):
        raise click.UsageError("give a LOG or --map DIR (one of them)")
    if map_dir is not None:
        _map_info(map_dir, as_json)

    result = _call(run, InfoConfig(log, _stereo(left, right, left_info, right_info, calib,
                                                baseline, strict, rectified_fov)))
    s = result.stereo
    skipped = s["skipped_messages"] if s else 0
    causes = [f"{skipped} corrupt messages skipped"] if skipped else []
    if as_json and not result.missing_for_teach:
        _finish(result, True, degraded=skipped > 0, causes=causes)
    if as_json:  # without a stereo pair no field can be NaN: strict JSON as it is
        from vtr_cli.store.table import dumps_strict

        click.echo(dumps_strict(result.to_dict(), default=str))
    else:
        _print_info(result)
    if result.missing_for_teach:
        click.echo(f"vtr: error: {one_line(result.missing_for_teach)}", err=True)
        sys.exit(EXIT_ERROR)
    if causes:
        _warn_degraded(causes)
    sys.exit(EXIT_DEGRADED if skipped else EXIT_OK)


def _map_info(map_dir: Path, as_json: bool) -> None:
    """``vtr info --map``: the map, then one line per vertex that has experiences."""
    from vtr_cli.commands.info import MapInfoConfig, map_info

    r = _call(map_info, MapInfoConfig(map_dir))
    if as_json:
        _finish(r, True)
    click.echo(f"map:         {r.map} (format version {r.format_version}, id {r.map_id})")
    click.echo(f"vertices:    {r.vertices} over {r.length_m:.2f} m, {r.keyframes} keyframes")
    click.echo(f"trials:      {len(r.trials)}" + (f" ({r.trials[0]}-{r.trials[-1]})"
                                                  if r.trials else ""))
    click.echo(f"experiences: {r.experiences_total} at {r.vertices_with_experiences} vertices, "
               f"{r.experiences_bytes / 2**20:.2f} MiB")
    if r.experiences:
        click.echo("  vertex  count     bytes  trials (matched frames)")
    for v in r.experiences:
        trials = ", ".join(f"{e['trial']} ({e['matched_frames']})" for e in v["experiences"])
        click.echo(f"  {v['vertex']:6d} {len(v['experiences']):6d} {v['bytes']:9d}  {trials}")
    sys.exit(EXIT_OK)


def _print_info(result) -> None:
    """``vtr info`` for people, laid out like ``ros2 bag info``."""
    from datetime import datetime, timezone

    def when(ns: int | None) -> str:
        if ns is None:
            return "unknown (no index)"
        t = datetime.fromtimestamp(ns / 1e9, tz=timezone.utc)
        return f"{t:%Y-%m-%d %H:%M:%S}.{ns % 1_000_000_000 // 1_000_000:03d} UTC ({ns} ns)"

    click.echo(f"log:       {one_line(result.log)}")
    click.echo(f"files:     {one_line(listed(Path(f).name for f in result.files))}")
    click.echo(f"size:      {result.size_bytes / 2**20:.1f} MiB")
    click.echo(f"storage:   {result.storage}{'' if result.indexed else ' (no index: truncated?)'}")
    click.echo(f"duration:  {result.duration_s:.3f} s")
    click.echo(f"start:     {when(result.start_ns)}")
    click.echo(f"end:       {when(result.end_ns)}")
    click.echo(f"messages:  {result.messages}")
    click.echo("topics:")
    for t in result.topics:
        rate = f"{t['rate_hz']:8.2f} Hz" if t["rate_hz"] is not None else "       - Hz"
        click.echo(f"  {one_line(t['topic']):45s} {one_line(t['type']):32s} {t['count']:7d} {rate}")
    s = result.stereo
    if s is None:
        click.echo("stereo: none usable for teach (see the error below)")
        return
    click.echo(f"stereo: {s['left']} + {s['right']} ({s['encoding']}, {s['width']}x{s['height']})")
    own = s["baseline_source"] == s["source"]  # else --baseline: named as its source
    click.echo(f"  fx {s['fx_px']:.2f} px, "
               + (f"baseline {s['baseline_m']:.4f} m, " if own else "")
               + f"from {s['source']}"
               f"{', rectified by vtr' if s['rectify'] else ''}"
               + (f" (fisheye {s['distortion_model']}, {s['rectified_fov_deg']:g} deg wide)"
                  if s["rectified_fov_deg"] else "")
               + (f"; right cx {s['cx_right_px']:.2f} px, left {s['cx_px']:.2f}"
                  if s["cx_right_px"] != s["cx_px"] else "")
               + ("" if own else f"; baseline {s['baseline_m']:.4f} m, from "
                                 f"{s['baseline_source']}"))
    click.echo(f"  {s['pairs']} pairs; unpaired: {s['unpaired_left']} left, "
               f"{s['unpaired_right']} right; corrupt messages skipped: {s['skipped_messages']}")


@main.group()
def convert() -> None:
    """Convert dataset folders to ROS 2 MCAP stereo logs."""


def _convert_command(kind: str, title: str) -> None:
    def calib_option(f):  # KITTI only
        return f if kind != "kitti" else click.option(
            "--calib", type=click.Path(exists=True, dir_okay=False, path_type=Path),
            default=None, help="The calibration to use: an odometry sequence's calib.txt "
                               "(default: the folder's), a raw drive's calib_cam_to_cam.txt "
                               "(default: the one in its date folder).")(f)

    @convert.command(name=kind, help=f"Convert a {title} folder to an MCAP log.")
    @click.argument("source", type=click.Path(exists=True, file_okay=False, path_type=Path))
    @click.option("--out", type=click.Path(path_type=Path), required=True,
                  help="LOG.mcap, or a folder (DIR/) for a rosbag2 folder with metadata.yaml.")
    @click.option("--compressed", type=click.Choice(["png", "jpeg"]), default=None,
                  help="Store CompressedImage instead of raw Image.")
    @click.option("--first", type=click.IntRange(min=0), default=0, show_default=True,
                  help="First frame to keep (0-based).")
    @click.option("--every", type=click.IntRange(min=1), default=1, show_default=True,
                  help="Keep every N-th frame from --first (--every 2: even frames; with "
                       "--first 1 the odd ones, a repeat of the same drive).")
    @click.option("--force", is_flag=True, help="Overwrite an existing log.")
    @click.option("--json", "as_json", is_flag=True, help="Print the result as one JSON object.")
    @calib_option
    def cmd(source: Path, out: Path, compressed: str | None, first: int, every: int,
            force: bool, as_json: bool, calib: Path | None = None) -> None:
        from vtr_cli.commands.convert import ConvertConfig
        from vtr_cli.commands.convert import convert as run

        _finish(_call(run, ConvertConfig(kind, source, out, compressed, force, first, every,
                                         calib, _Progress("convert", "pairs"))), as_json)


_convert_command("kitti", "KITTI odometry sequence (image_l/ image_r/ or image_0/ image_1/, "
                          "calib.txt [times.txt] [poses.txt]) or KITTI raw drive (..._sync/ or "
                          "..._extract/ with image_00/ image_01/)")
_convert_command("euroc", "EuRoC (cam0/ cam1/ with data.csv and sensor.yaml)")


@convert.command(name="log")
@click.argument("source", type=click.Path(exists=True, path_type=Path))
@click.option("--out", type=click.Path(path_type=Path), required=True,
              help="LOG.mcap, or a folder (DIR/) for a rosbag2 folder with metadata.yaml.")
@click.option("--strict", is_flag=True,
              help="Stop at the first corrupt message (default: leave it out, count it, and "
                   "finish degraded, exit 3).")
@click.option("--force", is_flag=True, help="Overwrite an existing log.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as one JSON object.")
def convert_log(source: Path, out: Path, strict: bool, force: bool, as_json: bool) -> None:
    """Convert any LOG vtr reads (ROS 1 bag, rosbag2 sqlite3 or split bag) to one ROS 2 MCAP
    file, every topic kept."""
    from vtr_cli.commands.convert_log import ConvertLogConfig
    from vtr_cli.commands.convert_log import convert_log as run

    result = _call(run, ConvertLogConfig(source, out, force, strict))
    _finish(result, as_json, degraded=result.degraded)


@main.group()
def sim() -> None:
    """The built-in simulator: record sensor logs of a scenario."""


@sim.command(name="record")
@click.argument("scenario", type=_existing_file)
@click.option("--out", type=click.Path(path_type=Path), required=True,
              help="LOG.mcap, or a folder (DIR/) for a rosbag2 folder with metadata.yaml.")
@click.option("--pass", "pass_", type=click.Choice(["teach", "repeat"]), default="teach",
              show_default=True, help="Drive as the teach operator or as the repeat controller.")
@click.option("--trial", type=click.IntRange(min=1), default=1, show_default=True,
              help="Repeat pass: whose start offset, exposure and noise.")
@click.option("--compressed", type=click.Choice(["png", "jpeg"]), default=None,
              help="Store CompressedImage instead of raw mono8 Image.")
@click.option("--rate", type=FiniteFloat(min=0.1, max=100.0), default=None,
              help="Camera frame rate [Hz]; default: the scenario's [camera] rate_hz.")
@click.option("--jpeg-quality", type=click.IntRange(10, 100), default=90, show_default=True,
              help="--compressed jpeg: the JPEG quality (lower: smaller, blockier images).")
@click.option("--time-of-day", "time_of_day", type=FiniteFloat(min=0.0, max=24.0), default=None,
              metavar="H", help="Solar hour of the pass's light (default: the scenario's "
              "[light]); refused outside daylight.")
@click.option("--force", is_flag=True, help="Overwrite an existing log.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as one JSON object.")
def sim_record(scenario: Path, out: Path, pass_: str, trial: int, compressed: str | None,
               rate: float | None, jpeg_quality: int, time_of_day: float | None, force: bool,
               as_json: bool) -> None:
    """Drive SCENARIO and record a ROS 2 stereo log (MCAP)."""
    from vtr_cli.commands.record import RecordConfig
    from vtr_cli.commands.record import record as run

    _finish(_call(run, RecordConfig(scenario, out, pass_, trial, compressed, force, rate,
                                    jpeg_quality, _Progress("sim record"), time_of_day)),
            as_json)


@main.group()
def ilc() -> None:
    """Iterative learning: check an update's convergence, tune a law's gains."""


@ilc.command(name="check")
@click.option("--map", "map_dir", type=_dir, required=True, help="Map folder with trials.")
@click.option("--trial", type=click.IntRange(min=1), default=None,
              help="The trial whose update to check (default: the last).")
@click.option("--json", "as_json", is_flag=True, help="Print the result as one JSON object.")
def ilc_check(map_dir: Path, trial: int | None, as_json: bool) -> None:
    """Spectral radius and largest singular value of the linearized trial-to-trial map
    (paper section IV-B) of the update learned from a trial; exit 3 if it does not converge:
    a radius of 1.05 or more, where vtr repeat warns and --safe refuses (1-1.05 is marginal:
    exit 0, verdict 'marginal')."""
    from vtr_cli.commands.ilc_check import IlcCheckConfig
    from vtr_cli.commands.ilc_check import ilc_check as run

    result = _call(run, IlcCheckConfig(map_dir, trial))
    causes = [] if result.verdict != "does not converge" else [
        f"the update learned from trial {result.trial} does not converge (spectral radius "
        f"{result.spectral_radius:.3f} >= 1.05)"]
    _finish(result, as_json, degraded=bool(causes), causes=causes)


@ilc.command(name="tune")
@click.option("--sim", "scenario", type=_existing_file, required=True,
              help="Scenario to tune on (trials are localized from the simulator's truth).")
@click.option("--law", type=click.Choice(LAWS), default="p",
              show_default=True, help="Which law's gains to sweep.")
@click.option("--trials", type=click.IntRange(min=2, max=50), default=6, show_default=True,
              help="Trials each candidate runs (the reductions compare the first with the last).")
@click.option("--jobs", type=click.IntRange(min=0), default=0,
              help="Processes in parallel (default: one per core).")
@click.option("--map", "map_dir", type=_dir, default=None,
              help="Write the best settings to this map (tuning.json); vtr repeat uses them.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as one JSON object.")
def ilc_tune(scenario: Path, law: str, trials: int, jobs: int, map_dir: Path | None,
             as_json: bool) -> None:
    """Sweep a law's gains on the simulator and rank them by the reduction of the maximum
    lateral and heading errors past the start blend, monotonically converging ones first."""
    from vtr_cli.commands.ilc_tune import TuneConfig
    from vtr_cli.commands.ilc_tune import tune as run

    result = _call(run, TuneConfig(scenario, law, trials, jobs, map_dir=map_dir,
                                   progress=_Progress("ilc tune", "candidates")))
    if as_json:
        _finish(result, True)
    import pandas as pd

    click.echo(pd.DataFrame(result.rows).to_string(index=False, float_format=lambda v: f"{v:.3g}"))
    best = _human("", result.best) if isinstance(result.best, dict) else result.best
    click.echo(f"best: {best}" + (f" (written to {result.written})" if result.written else ""))
    sys.exit(EXIT_OK)


@main.group()
def export() -> None:
    """Export a map's data for other tools."""


@export.command(name="path")
@click.option("--map", "map_dir", type=_dir, required=True, help="Map folder.")
@click.option("--trial", type=click.IntRange(min=1), default=None,
              help="Trial N's driven trajectory, as estimated (and beside it, as OUT's stem "
                   "+ '.true', the true one where the trial has it); default: the taught path.")
@click.option("--format", "fmt", type=click.Choice(["tum", "kitti", "csv"]), required=True,
              help="tum: stamp x y z qx qy qz qw; kitti: 3x4 matrices (+ .times.txt); csv: "
                   "EuRoC's ASL layout (ns stamps, w first), with a header row.")
@click.option("--frame", type=click.Choice(["base_link", "camera"]), default=None,
              help="base_link (default) in the map frame; camera: the left camera's poses "
                   "relative to the taught first one, as KITTI's poses.txt holds them.")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="The trajectory file to write.")
@click.option("--force", is_flag=True, help="Overwrite an existing file.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as one JSON object.")
def export_path(map_dir: Path, trial: int | None, fmt: str, frame: str | None, out: Path,
                force: bool, as_json: bool) -> None:
    """Write the taught path's vertex poses, or a trial's trajectory, with their stamps in TUM,
    KITTI or CSV format (evo reads all three)."""
    from vtr_cli.commands.export_path import ExportConfig
    from vtr_cli.commands.export_path import export_path as run

    _finish(_call(run, ExportConfig(map_dir, fmt, frame, out, force, trial)), as_json)


_mcap_out = click.option("--out", type=click.Path(path_type=Path), required=True,
                         help="OUT.mcap, or a folder (DIR/) for a rosbag2 folder.")


@export.command(name="trial")
@click.option("--map", "map_dir", type=_dir, required=True, help="Map folder with trials.")
@click.option("--trial", type=click.IntRange(min=1), required=True, help="The trial to export.")
@_mcap_out
@click.option("--no-images", is_flag=True,
              help="Leave out the stereo images of the trial's log (--record or LOG).")
@click.option("--strict", is_flag=True,
              help="Stop at the first corrupt image message of the trial's log (default: "
                   "leave it out, count it, and finish degraded, exit 3).")
@click.option("--force", is_flag=True, help="Overwrite an existing file.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as one JSON object.")
def export_trial(map_dir: Path, trial: int, out: Path, no_images: bool, strict: bool,
                 force: bool, as_json: bool) -> None:
    """Write a trial as a ROS 2 MCAP for Foxglove (docs/foxglove-layout.json) or ros2 bag play:
    taught path, estimated and true poses, /tf, errors and commands, status, landmarks, images."""
    from vtr_cli.commands.export_mcap import ExportMcapConfig, export_mcap

    result = _call(export_mcap, ExportMcapConfig(map_dir, out, trial, not no_images, force,
                                                 strict))
    _finish(result, as_json, degraded=result.degraded)


@export.command(name="map")
@click.option("--map", "map_dir", type=_dir, required=True, help="Map folder.")
@_mcap_out
@click.option("--force", is_flag=True, help="Overwrite an existing file.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as one JSON object.")
def export_map(map_dir: Path, out: Path, force: bool, as_json: bool) -> None:
    """Write a map as a ROS 2 MCAP: the taught path, its vertices and the keyframe landmarks."""
    from vtr_cli.commands.export_mcap import ExportMcapConfig, export_mcap

    _finish(_call(export_mcap, ExportMcapConfig(map_dir, out, None, False, force)), as_json)


def _set_verbose(ctx: click.Context, param: click.Parameter, value: bool) -> None:
    if value:
        logging.getLogger("vtr_cli").setLevel(logging.DEBUG)


def _verbose_everywhere(group: click.Group) -> None:
    """``-v`` after the subcommand too (``vtr repeat ... -v``), not only before it."""
    for cmd in group.commands.values():
        if isinstance(cmd, click.Group):
            _verbose_everywhere(cmd)
        elif not any(p.name == "verbose" for p in cmd.params):
            cmd.params.append(click.Option(["-v", "--verbose"], is_flag=True,
                                           expose_value=False, callback=_set_verbose,
                                           help="More log output on stderr."))


_verbose_everywhere(main)  # last: after every command is defined
