"""``vtr report``: the paper's figures and a summary table from a map's stored trials.

- ``error_vs_trial``: max and RMS lateral and heading error per trial (paper Fig. 9),
- ``error_vs_distance``: lateral and heading error along the route, one line per trial (Fig. 10),
- ``path``: top-down taught path and every trial's driven path,
- ``speed_vs_trial``: speed and max errors per trial, when speeds differ (Fig. 11),
- ``summary.csv``: one row per trial.

``--compare MAP ...`` instead draws the learning curves of several maps (laws, gains) in one
figure (``compare``) with a table (``compare.csv``: the law, its gains and each map's
reductions), so a user sees which law wins on their route.
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from vtr_cli.control.laws import REGISTRY  # noqa: E402
from vtr_cli.degraded import untracked_vertices  # noqa: E402
from vtr_cli.errors import OutputExistsError, VtrError  # noqa: E402
from vtr_cli.geometry import compose_planar  # noqa: E402
from vtr_cli.store.atomic import (  # noqa: E402
    atomic_write_bytes,
    atomic_write_text,
    check_replaceable,
    staged_dir,
)
from vtr_cli.store.mapstore import VtrMap, load_map, refuse_inside_map  # noqa: E402
from vtr_cli.store.trials import list_trials, read_steps, read_summary  # noqa: E402

_log = logging.getLogger(__name__)

FORMATS = ("png", "pdf", "svg")
SUMMARY_COLUMNS = (
    "trial", "speed_mps", "ilc", "max_lateral_error_m", "rms_lateral_error_m",
    "max_heading_error_deg", "rms_heading_error_deg", "max_lateral_error_after_ic_m",
    "max_heading_error_after_ic_deg", "interventions", "completed", "localized_fraction",
    "degraded", "update_refused",
)
# one speed, measured: a log repeat's mean speeds of one pass differ in the micrometres per
# second, while --speed and --speed-step are given in tenths of m/s; speeds within a centimetre
# per second of each other are one speed (speed_vs_trial would draw a flat line)
SPEED_TOLERANCE_MPS = 0.01
# a route driven again is its length within a few per cent (VO drifts under 1 %, an operator
# keeps to the corridor); maps a tenth longer or shorter than the others were taught elsewhere
ROUTE_LENGTH_TOLERANCE = 0.1
# the gains of each law (summary ``ilc_params``); the table shows the ones applied per trial
LAW_GAINS = {name: law.gains for name, law in REGISTRY.items()}
GAIN_COLUMNS = tuple(dict.fromkeys(g for gains in LAW_GAINS.values() for g in gains))
IC_LABEL = "after the IC blend"  # the summary's ``_after_ic_``: vertices >= k_ic (eq. 3)


@dataclass(frozen=True)
class ReportConfig:
    """Which map to report on, where the figures go and in which format."""

    map_dir: Path | None
    out_dir: Path
    fmt: str = "png"
    force: bool = False
    compare: tuple[Path, ...] = ()  # maps whose learning curves go into one figure


@dataclass(frozen=True)
class ReportResult:
    """The summary table (one dict per trial) and the files written."""

    rows: list[dict] = field(default_factory=list)
    files: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"trials": self.rows, "files": self.files}


def summary_table(vmap: VtrMap) -> pd.DataFrame:
    """One row per stored trial with the figures of its summary."""
    rows = []
    for t in list_trials(vmap):
        s = read_summary(vmap, t)
        gains, law = s.get("ilc_params", {}), s.get("law", "p")
        rows.append({c: s.get(c, math.nan) for c in SUMMARY_COLUMNS} | {"trial": t}
                    | {"law": law, "tuned": "tuning_file" in s}
                    | {g: gains.get(g, math.nan) if g in LAW_GAINS.get(law, ()) else math.nan
                       for g in GAIN_COLUMNS})
    return pd.DataFrame(rows, columns=[*SUMMARY_COLUMNS, "law", "tuned", *GAIN_COLUMNS])


def _save(fig: plt.Figure, path: Path, fmt: str) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=150, bbox_inches="tight")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def _trial_colors(n: int) -> list:
    """Early trials dark, late ones light, up to viridis' green (its yellow vanishes on white)."""
    cmap = plt.get_cmap("viridis")
    return [cmap(x) for x in np.linspace(0.0, 0.75, max(n, 1))]


def sawtooth_note(rotation_deg: float) -> str:
    """The heading panel's note: the heading error is to the nearest vertex, so on turns the
    map's vertex rotation leaves a sawtooth of up to half of it (deg), not an oscillation."""
    return (f"heading is to the nearest vertex: on turns vertices every {rotation_deg:g} deg "
            f"leave a sawtooth of up to +-{rotation_deg / 2:g} deg, not an oscillation")


def speeds_differ(table: pd.DataFrame) -> bool:
    """Whether the trials ran at more than one speed (beyond SPEED_TOLERANCE_MPS)."""
    v = table["speed_mps"].dropna()
    return len(v) > 1 and float(v.max() - v.min()) > SPEED_TOLERANCE_MPS


def _plot_if_any(ax: plt.Axes, x, y, fmt: str, **kw) -> bool:
    """Plot a series that has a finite value; an all-NaN one (past the IC blend on a route no
    longer than the blend) is left out, legend entry and all. Whether it was drawn."""
    if not np.isfinite(np.asarray(y, dtype=float)).any():
        return False
    ax.plot(x, y, fmt, **kw)
    return True


def _mark_interventions(ax: plt.Axes, table: pd.DataFrame, key: str, label: bool) -> None:
    """A red cross at the trials that had interventions (their maximum is where the operator
    stepped in, not what the robot learned)."""
    hit = table[table["interventions"].fillna(0) > 0]
    if len(hit):
        ax.plot(hit["trial"], hit[key], "x", color="red", ms=9, mew=2, zorder=5,
                label="trial with interventions" if label else None)


def _blend_note(fig: plt.Figure, drawn: bool) -> None:
    if not drawn:
        fig.text(0.01, 0.005, f"no vertex lies {IC_LABEL} (the route is no longer than the "
                 "blend): no figures past it", fontsize="x-small", color="0.35")


def _error_vs_trial(table: pd.DataFrame) -> plt.Figure:
    fig, (ax_l, ax_h) = plt.subplots(2, 1, figsize=(6.4, 5.6), sharex=True)
    t = table["trial"]
    # the whole-trial max often equals the max after the blend: a large open marker under a
    # small filled one keeps both visible
    big = {"ms": 10, "mfc": "none", "mew": 1.5, "lw": 2.0, "alpha": 0.8}
    ax_l.plot(t, table["max_lateral_error_m"], "o-", label="max", **big)
    drawn = _plot_if_any(ax_l, t, table["max_lateral_error_after_ic_m"], "s--", ms=4,
                         label=f"max {IC_LABEL}")
    ax_l.plot(t, table["rms_lateral_error_m"], "^-", label="RMS")
    _mark_interventions(ax_l, table, "max_lateral_error_m", label=True)
    ax_l.set_ylabel("lateral error [m]")
    ax_h.plot(t, table["max_heading_error_deg"], "o-", label="max", **big)
    _plot_if_any(ax_h, t, table["max_heading_error_after_ic_deg"], "s--", ms=4,
                 label=f"max {IC_LABEL}")
    ax_h.plot(t, table["rms_heading_error_deg"], "^-", label="RMS")
    _mark_interventions(ax_h, table, "max_heading_error_deg", label=False)
    ax_h.set_ylabel("heading error [deg]")
    ax_h.set_xlabel("trial")
    ax_h.set_xticks(list(t))
    for ax in (ax_l, ax_h):
        ax.set_ylim(bottom=0.0)
        ax.grid(alpha=0.3)
        ax.legend()
    ax_l.set_title("Path-tracking error per trial")
    _blend_note(fig, drawn)
    return fig


@dataclass(frozen=True)
class _Route:
    """What the figures mark along the route: the scenario's terrain zones and corridor (maps
    taught in the simulator, whose scenario file is still there), and the teach gaps."""

    zones: tuple = ()  # (kind, from_m, to_m)
    corridor_m: float | None = None
    untracked: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))


def _route(vmap: VtrMap) -> _Route:
    from vtr_cli.sim.scenario import load_scenario

    path = vmap.info.source.get("scenario_file")
    zones, corridor = (), None
    if isinstance(path, str) and path and Path(path).is_file():  # crafted: perhaps no str
        try:
            sc = load_scenario(Path(path))
            zones = tuple((z.kind, z.from_m, z.to_m) for z in sc.zones)
            corridor = sc.corridor_m
        except VtrError:
            pass  # a scenario edited since: the figures go without its marks
    return _Route(zones, corridor, untracked_vertices(vmap.vertices))


ZONE_COLORS = {"side-slope": "tab:brown", "sand": "gold", "glare": "tab:gray"}


def _mark_route(ax: plt.Axes, vmap: VtrMap, route: _Route, legend: bool) -> None:
    """Shade terrain zones and teach gaps along the distance axis."""
    seen: set[str] = set()
    for kind, a, b in route.zones:
        ax.axvspan(a, b, color=ZONE_COLORS.get(kind, "tab:purple"), alpha=0.15, lw=0,
                   label=f"{kind} zone" if legend and kind not in seen else None)
        seen.add(kind)
    d = vmap.vertices.distance_m
    for j, i in enumerate(route.untracked):
        ax.axvline(d[i], color="tab:red", lw=0.8, ls=":", alpha=0.8,
                   label="teach gap (tracked = 0)" if legend and j == 0 else None)


def _error_vs_distance(vmap: VtrMap, steps: dict[int, pd.DataFrame], route: _Route) -> plt.Figure:
    fig, (ax_l, ax_h) = plt.subplots(2, 1, figsize=(9.0, 5.6), sharex=True)
    for (t, s), c in zip(steps.items(), _trial_colors(len(steps)), strict=False):
        ax_l.plot(s["distance_m"], s["lateral_error_m"], color=c, lw=1.0, label=f"trial {t}")
        ax_h.plot(s["distance_m"], np.degrees(s["heading_error_rad"]), color=c, lw=1.0)
    hits = pd.concat([s[s["status"] == "intervention"] for s in steps.values()])
    if len(hits):
        ax_l.plot(hits["distance_m"], hits["lateral_error_m"], "x", color="red", ms=7,
                  label="intervention")
    if route.corridor_m is not None:
        for sign in (1, -1):
            ax_l.axhline(sign * route.corridor_m, color="red", lw=0.8, ls="--",
                         label="corridor" if sign > 0 else None)
    for ax in (ax_l, ax_h):
        _mark_route(ax, vmap, route, legend=ax is ax_l)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.grid(alpha=0.3)
    ax_l.set_ylabel("lateral error [m]")
    ax_h.set_ylabel("heading error [deg]")
    ax_h.set_xlabel("distance along path [m]")
    # below the axes, under the distance label: inside, it lay over the curves
    ax_h.annotate(sawtooth_note(vmap.info.vertex_rotation_deg), xy=(0.0, 0.0),
                  xycoords="axes fraction", xytext=(0, -32), textcoords="offset points",
                  va="top", fontsize="x-small", color="0.35")
    # outside the axes: a legend over the data hides what it explains
    ax_l.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax_l.set_title("Path-tracking error along the route")
    return fig


def driven_path(vmap: VtrMap, s: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """Map-frame positions of a trial: each step's vertex pose offset by its errors."""
    v = vmap.vertices
    i = s["vertex"].to_numpy(dtype=int)
    errors = s[["longitudinal_error_m", "lateral_error_m"]].to_numpy(dtype=float)
    xy = np.array([compose_planar(p, (lon, lat, 0.0))[:2] for p, (lon, lat) in
                   zip(zip(v.x_m[i], v.y_m[i], v.yaw_rad[i], strict=True), errors, strict=True)]
                  ).reshape(-1, 2)
    return xy[:, 0], xy[:, 1]


MAX_ASPECT = 4.0  # a route longer than this many times its width is drawn not to scale


def _path(vmap: VtrMap, steps: dict[int, pd.DataFrame], route: _Route) -> plt.Figure:
    fig, ax = plt.subplots(figsize=(8.0, 6.0))
    v = vmap.vertices
    hit_x, hit_y = [], []
    for (t, s), c in zip(steps.items(), _trial_colors(len(steps)), strict=False):
        x, y = driven_path(vmap, s)
        ax.plot(x, y, color=c, lw=1.2, label=f"trial {t}")
        hit = (s["status"] == "intervention").to_numpy()
        hit_x += list(x[hit])
        hit_y += list(y[hit])
    # the taught path on top, thin and dashed, so that trials on it do not hide it
    ax.plot(v.x_m, v.y_m, "k--", lw=1.0, zorder=5, label="taught path")
    ax.plot(v.x_m[0], v.y_m[0], "o", color="k", ms=8, zorder=6, label="start")
    ax.plot(v.x_m[-1], v.y_m[-1], "s", color="k", ms=8, mfc="none", zorder=6, label="end")
    if hit_x:
        ax.plot(hit_x, hit_y, "x", color="red", ms=8, zorder=6, label="intervention")
    if route.untracked.size:
        ax.plot(v.x_m[route.untracked], v.y_m[route.untracked], "d", color="tab:red", ms=6,
                mfc="none", zorder=6, label="teach gap (tracked = 0)")
    span = np.ptp(v.x_m), np.ptp(v.y_m)
    if max(span) <= MAX_ASPECT * max(min(span), 1e-9):
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title("Taught path and repeats (top view)")
    else:  # a long straight route at equal scale is a line: show the deviations instead
        ax.set_title("Taught path and repeats (top view; axes not to scale)")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return fig


def _speed_vs_trial(table: pd.DataFrame) -> plt.Figure:
    """Speed and the maxima past the IC blend: the whole-trial maximum is mostly the random
    start offset, which would read as learning that oscillates."""
    fig, (ax_v, ax_e) = plt.subplots(2, 1, figsize=(6.4, 5.6), sharex=True)
    t = table["trial"]
    ax_v.plot(t, table["speed_mps"], "o-", color="tab:green")
    ax_v.set_ylabel("repeat speed [m/s]")
    ax_v.set_ylim(bottom=0.0)
    past = np.isfinite(table["max_lateral_error_after_ic_m"].to_numpy(dtype=float)).any()
    suffix, where = ("_after_ic", f" {IC_LABEL}") if past else ("", " (whole trial)")
    ax_e.plot(t, table[f"max_lateral_error{suffix}_m"], "o-", color="tab:blue",
              label="max lateral [m]")
    _mark_interventions(ax_e, table, f"max_lateral_error{suffix}_m", label=True)
    ax_e.set_ylabel(f"max lateral error{where} [m]", fontsize="small")
    ax_e.set_xlabel("trial")
    ax_e.set_xticks(list(t))
    ax_h = ax_e.twinx()
    ax_h.plot(t, table[f"max_heading_error{suffix}_deg"], "s--", color="tab:orange",
              label="max heading [deg]")
    ax_h.set_ylabel(f"max heading error{where} [deg]", fontsize="small")
    ax_e.set_ylim(bottom=0.0)
    ax_h.set_ylim(bottom=0.0)
    lines = ax_e.get_lines() + ax_h.get_lines()
    ax_e.legend(lines, [ln.get_label() for ln in lines], loc="upper left")
    for ax in (ax_v, ax_e):
        ax.grid(alpha=0.3)
    ax_v.set_title("Speed and error per trial")
    return fig


# every file a report (or --compare) writes: an existing --out holding only these is replaced
FIGURES = ("error_vs_trial", "error_vs_distance", "path", "speed_vs_trial", "compare")
REPORT_FILES = frozenset({f"{n}.{f}" for n in FIGURES for f in FORMATS}
                         | {"summary.csv", "compare.csv"})


def _prepare(cfg: ReportConfig) -> None:
    """Check ``--out`` before any work: a new or empty folder, or (``--force``) a report's."""
    out = Path(cfg.out_dir)
    refuse_inside_map(out)
    if not os.path.lexists(out) or (out.is_dir() and not out.is_symlink()
                                    and not any(out.iterdir())):
        return
    check_replaceable(out, lambda p: p.name in REPORT_FILES, "a report folder",
                      "give a new folder as --out")
    if not cfg.force:
        raise OutputExistsError(f"{out}: exists; pass --force to replace the report")


@contextlib.contextmanager
def _staged(out: Path) -> Iterator[Path]:
    """A new folder the report is written into, replacing ``out`` whole when it is complete:
    no file of an earlier report stays beside the new ones, and a failed run leaves the old."""
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        with staged_dir(out) as tmp:
            yield tmp
    except OSError as exc:
        raise VtrError(f"{out}: cannot write the report ({exc.strerror or exc}); check free "
                       "space and permissions") from None


def _gains(table: pd.DataFrame) -> dict[str, list]:
    """Each gain of a map's trials, in trial order (NaN where a law does not have it)."""
    return {g: table[g].tolist() for g in GAIN_COLUMNS if table[g].notna().any()}


def _labels(names: list[str], tables: list[pd.DataFrame]) -> list[str]:
    """Legend labels: the law and every gain that differs between the maps or between a map's
    trials (``lookahead 5->3 @3``: tuned from trial 3 on)."""
    gains = [_gains(t) for t in tables]
    keys = [g for g in GAIN_COLUMNS
            if len({json.dumps(gs.get(g)) for gs in gains}) > 1
            or any(len(set(gs.get(g, []))) > 1 for gs in gains)]
    labels = []
    for name, table, gs in zip(names, tables, gains, strict=True):
        laws = table["law"].where(table["ilc"].astype(bool), "no ILC")
        parts = [" -> ".join(dict.fromkeys(laws))]
        for g in keys:
            vals = gs.get(g)
            if not vals:
                continue
            if len(set(vals)) == 1:
                parts.append(f"{g}={vals[0]:g}")
            else:
                k = next(i for i, v in enumerate(vals) if v != vals[0])
                parts.append(f"{g}={vals[0]:g}->{vals[k]:g} @{int(table['trial'].iloc[k])}")
        labels.append(f"{name}: " + " ".join(parts))
    return labels


def compare(cfg: ReportConfig) -> ReportResult:
    """The learning curves of several maps in one figure, and a table of their reductions."""
    out = Path(cfg.out_dir)
    names = [f"compare.{cfg.fmt}", "compare.csv"]
    _prepare(cfg)
    loaded = []
    for m in cfg.compare:
        table = summary_table(load_map(m))
        if table.empty:
            raise VtrError(f"{m}: no trials to compare; run `vtr repeat ... --trial 1` first")
        loaded.append(table)
    lengths = [load_map(m).info.length_m for m in cfg.compare]
    for m, length in zip(cfg.compare, lengths, strict=True):
        if abs(length - np.median(lengths)) > ROUTE_LENGTH_TOLERANCE * np.median(lengths):
            _log.warning("%s: its route is %.1f m long, the others' %.1f m (median): it was "
                         "taught on another route, and its curves are not comparable",
                         m, length, float(np.median(lengths)))
    labels = _labels([Path(m).name for m in cfg.compare], loaded)
    tables, rows = dict(zip(labels, loaded, strict=True)), []
    for m, label, table in zip(cfg.compare, labels, loaded, strict=True):
        rms = table["rms_lateral_error_m"].to_numpy()
        a, b = table.iloc[0], table.iloc[-1]
        rows.append({
            "map": str(m), "law": table["law"].iloc[-1], "label": label, "trials": len(table),
            "max_lateral_first_m": a["max_lateral_error_m"],
            "max_lateral_last_m": b["max_lateral_error_m"],
            "lateral_reduction": a["max_lateral_error_m"] / b["max_lateral_error_m"],
            "max_lateral_after_ic_last_m": b["max_lateral_error_after_ic_m"],
            "lateral_after_ic_reduction":
                a["max_lateral_error_after_ic_m"] / b["max_lateral_error_after_ic_m"],
            "max_heading_last_deg": b["max_heading_error_deg"],
            "heading_reduction": a["max_heading_error_deg"] / b["max_heading_error_deg"],
            "rms_rises": int(np.sum(np.diff(rms) > 0.005)),  # over 5 mm: more than the noise
            "interventions": int(table["interventions"].sum()),
        })
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 8.0), sharex=True)
    keys = (("max_lateral_error_m", "max lateral [m]"),
            ("max_lateral_error_after_ic_m", f"max lateral {IC_LABEL} [m]"),
            ("max_heading_error_deg", "max heading [deg]"))
    for ax, (key, name) in zip(axes, keys, strict=True):
        for label, table in tables.items():
            ax.plot(table["trial"], table[key], "o-", label=label)
        for k, table in enumerate(tables.values()):
            _mark_interventions(ax, table, key, label=ax is axes[0] and k == 0)
        ax.set_ylabel(name)
        ax.set_ylim(bottom=0.0)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize="small")
    axes[0].set_title("Learning curves")
    axes[-1].set_xlabel("trial")
    with _staged(out) as tmp:
        _save(fig, tmp / names[0], cfg.fmt)
        atomic_write_text(tmp / names[1], pd.DataFrame(rows).to_csv(index=False,
                                                                    lineterminator="\n"))
    return ReportResult(rows, [str(out / n) for n in names])


def report(cfg: ReportConfig) -> ReportResult:
    """Draw the figures and write ``summary.csv`` into ``cfg.out_dir``."""
    if cfg.fmt not in FORMATS:
        raise VtrError(f"unknown figure format {cfg.fmt!r}; use one of {', '.join(FORMATS)}")
    if cfg.compare:
        return compare(cfg)
    vmap = load_map(cfg.map_dir)
    table = summary_table(vmap)
    if table.empty:
        raise VtrError(f"{cfg.map_dir}: no trials to report; run `vtr repeat ... --trial 1` first")
    out = Path(cfg.out_dir)
    names = ["error_vs_trial", "error_vs_distance", "path"]
    if speeds_differ(table):
        names.append("speed_vs_trial")
    _prepare(cfg)
    steps = {t: read_steps(vmap, t) for t in table["trial"]}
    route = _route(vmap)
    figures = {
        "error_vs_trial": lambda: _error_vs_trial(table),
        "error_vs_distance": lambda: _error_vs_distance(vmap, steps, route),
        "path": lambda: _path(vmap, steps, route),
        "speed_vs_trial": lambda: _speed_vs_trial(table),
    }
    files = [f"{n}.{cfg.fmt}" for n in names] + ["summary.csv"]
    with _staged(out) as tmp:
        for name, file in zip(names, files, strict=False):
            _save(figures[name](), tmp / file, cfg.fmt)
        atomic_write_text(tmp / files[-1], table.to_csv(index=False, lineterminator="\n"))
    return ReportResult(table.to_dict(orient="records"), [str(out / f) for f in files])
