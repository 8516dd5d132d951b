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

import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from vtr_cli.errors import OutputExistsError, VtrError  # noqa: E402
from vtr_cli.store.atomic import atomic_write_bytes, atomic_write_text  # noqa: E402
from vtr_cli.store.mapstore import VtrMap, load_map  # noqa: E402
from vtr_cli.store.trials import list_trials, read_steps, read_summary  # noqa: E402

FORMATS = ("png", "pdf", "svg")
SUMMARY_COLUMNS = (
    "trial", "speed_mps", "ilc", "max_lateral_error_m", "rms_lateral_error_m",
    "max_heading_error_deg", "rms_heading_error_deg", "max_lateral_error_after_ic_m",
    "max_heading_error_after_ic_deg", "interventions", "completed", "localized_fraction",
)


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
        rows.append({c: s.get(c, math.nan) for c in SUMMARY_COLUMNS} | {"trial": t})
    return pd.DataFrame(rows, columns=list(SUMMARY_COLUMNS))


def _save(fig: plt.Figure, path: Path, fmt: str) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=150, bbox_inches="tight")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def _trial_colors(n: int) -> list:
    cmap = plt.get_cmap("viridis")
    return [cmap(x) for x in np.linspace(0.0, 0.9, max(n, 1))]


def _error_vs_trial(table: pd.DataFrame) -> plt.Figure:
    fig, (ax_l, ax_h) = plt.subplots(2, 1, figsize=(6.4, 5.6), sharex=True)
    t = table["trial"]
    ax_l.plot(t, table["max_lateral_error_m"], "o-", label="max")
    ax_l.plot(t, table["max_lateral_error_after_ic_m"], "s--", label="max after start blend")
    ax_l.plot(t, table["rms_lateral_error_m"], "^-", label="RMS")
    ax_l.set_ylabel("lateral error [m]")
    ax_h.plot(t, table["max_heading_error_deg"], "o-", label="max")
    ax_h.plot(t, table["max_heading_error_after_ic_deg"], "s--", label="max after start blend")
    ax_h.plot(t, table["rms_heading_error_deg"], "^-", label="RMS")
    ax_h.set_ylabel("heading error [deg]")
    ax_h.set_xlabel("trial")
    ax_h.set_xticks(list(t))
    for ax in (ax_l, ax_h):
        ax.set_ylim(bottom=0.0)
        ax.grid(alpha=0.3)
        ax.legend()
    ax_l.set_title("Path-tracking error per trial")
    return fig


def _error_vs_distance(steps: dict[int, pd.DataFrame]) -> plt.Figure:
    fig, (ax_l, ax_h) = plt.subplots(2, 1, figsize=(8.0, 5.6), sharex=True)
    for (t, s), c in zip(steps.items(), _trial_colors(len(steps)), strict=False):
        ax_l.plot(s["distance_m"], s["lateral_error_m"], color=c, lw=1.0, label=f"trial {t}")
        ax_h.plot(s["distance_m"], np.degrees(s["heading_error_rad"]), color=c, lw=1.0)
    ax_l.set_ylabel("lateral error [m]")
    ax_h.set_ylabel("heading error [deg]")
    ax_h.set_xlabel("distance along path [m]")
    for ax in (ax_l, ax_h):
        ax.axhline(0.0, color="k", lw=0.5)
        ax.grid(alpha=0.3)
    ax_l.legend(ncol=min(len(steps), 5), fontsize="small", loc="best")
    ax_l.set_title("Path-tracking error along the route")
    return fig


def driven_path(vmap: VtrMap, s: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """Map-frame positions of a trial: each step's vertex pose offset by its errors."""
    v = vmap.vertices
    i = s["vertex"].to_numpy(dtype=int)
    yaw = v.yaw_rad[i]
    lon = s["longitudinal_error_m"].to_numpy(dtype=float)
    lat = s["lateral_error_m"].to_numpy(dtype=float)
    return (v.x_m[i] + lon * np.cos(yaw) - lat * np.sin(yaw),
            v.y_m[i] + lon * np.sin(yaw) + lat * np.cos(yaw))


def _path(vmap: VtrMap, steps: dict[int, pd.DataFrame]) -> plt.Figure:
    fig, ax = plt.subplots(figsize=(7.0, 6.0))
    ax.plot(vmap.vertices.x_m, vmap.vertices.y_m, "k-", lw=2.0, label="taught path")
    for (t, s), c in zip(steps.items(), _trial_colors(len(steps)), strict=False):
        x, y = driven_path(vmap, s)
        ax.plot(x, y, color=c, lw=1.0, label=f"trial {t}")
        hit = (s["status"] == "intervention").to_numpy()
        if hit.any():
            ax.plot(x[hit], y[hit], "x", color="red", ms=8)
    ax.plot([], [], "x", color="red", label="intervention")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small")
    ax.set_title("Taught path and repeats (top view)")
    return fig


def _speed_vs_trial(table: pd.DataFrame) -> plt.Figure:
    fig, (ax_v, ax_e) = plt.subplots(2, 1, figsize=(6.4, 5.6), sharex=True)
    t = table["trial"]
    ax_v.plot(t, table["speed_mps"], "o-", color="tab:green")
    ax_v.set_ylabel("repeat speed [m/s]")
    ax_v.set_ylim(bottom=0.0)
    ax_e.plot(t, table["max_lateral_error_m"], "o-", color="tab:blue", label="max lateral [m]")
    ax_e.set_ylabel("max lateral error [m]")
    ax_e.set_xlabel("trial")
    ax_e.set_xticks(list(t))
    ax_h = ax_e.twinx()
    ax_h.plot(t, table["max_heading_error_deg"], "s--", color="tab:orange",
              label="max heading [deg]")
    ax_h.set_ylabel("max heading error [deg]")
    ax_e.set_ylim(bottom=0.0)
    ax_h.set_ylim(bottom=0.0)
    lines = ax_e.get_lines() + ax_h.get_lines()
    ax_e.legend(lines, [ln.get_label() for ln in lines], loc="upper left")
    for ax in (ax_v, ax_e):
        ax.grid(alpha=0.3)
    ax_v.set_title("Speed and error per trial")
    return fig


def _prepare(cfg: ReportConfig, targets: list[Path]) -> None:
    existing = [p for p in targets if p.exists()]
    if existing and not cfg.force:
        raise OutputExistsError(f"{existing[0]}: exists; pass --force to overwrite the report")
    try:
        Path(cfg.out_dir).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise VtrError(f"{cfg.out_dir}: cannot create the report folder ({exc.strerror})") from None


def _label(m: Path, summary: dict) -> str:
    ilc = summary.get("ilc_params", {})
    law = summary.get("law", "p") if summary.get("ilc", True) else "no ILC"
    gains = {"p": ("gamma_u", "gamma_l", "gamma_h"), "q-filtered": ("gamma_l", "gamma_h",
             "q_cutoff_cpm"), "norm-optimal": ("no_q_lateral", "no_r", "no_s")}.get(law, ())
    return f"{Path(m).name}: {law} " + " ".join(f"{k}={ilc[k]:g}" for k in gains if k in ilc)


def compare(cfg: ReportConfig) -> ReportResult:
    """The learning curves of several maps in one figure, and a table of their reductions."""
    out = Path(cfg.out_dir)
    targets = [out / f"compare.{cfg.fmt}", out / "compare.csv"]
    tables, rows = {}, []
    for m in cfg.compare:
        vmap = load_map(m)
        table = summary_table(vmap)
        if table.empty:
            raise VtrError(f"{m}: no trials to compare; run `vtr repeat ... --trial 1` first")
        first = read_summary(vmap, int(table["trial"].iloc[0]))
        label = _label(m, first)
        tables[label] = table
        rms = table["rms_lateral_error_m"].to_numpy()
        a, b = table.iloc[0], table.iloc[-1]
        rows.append({
            "map": str(m), "law": first.get("law", "p"), "label": label, "trials": len(table),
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
    _prepare(cfg, targets)
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 8.0), sharex=True)
    keys = (("max_lateral_error_m", "max lateral [m]"),
            ("max_lateral_error_after_ic_m", "max lateral after start blend [m]"),
            ("max_heading_error_deg", "max heading [deg]"))
    for ax, (key, name) in zip(axes, keys, strict=True):
        for label, table in tables.items():
            ax.plot(table["trial"], table[key], "o-", label=label)
        ax.set_ylabel(name)
        ax.set_ylim(bottom=0.0)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize="small")
    axes[0].set_title("Learning curves")
    axes[-1].set_xlabel("trial")
    _save(fig, targets[0], cfg.fmt)
    atomic_write_text(targets[1], pd.DataFrame(rows).to_csv(index=False, lineterminator="\n"))
    return ReportResult(rows, [str(p) for p in targets])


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
    if table["speed_mps"].nunique() > 1:
        names.append("speed_vs_trial")
    targets = [out / f"{n}.{cfg.fmt}" for n in names] + [out / "summary.csv"]
    _prepare(cfg, targets)
    steps = {t: read_steps(vmap, t) for t in table["trial"]}
    figures = {
        "error_vs_trial": lambda: _error_vs_trial(table),
        "error_vs_distance": lambda: _error_vs_distance(steps),
        "path": lambda: _path(vmap, steps),
        "speed_vs_trial": lambda: _speed_vs_trial(table),
    }
    for name, path in zip(names, targets, strict=False):
        _save(figures[name](), path, cfg.fmt)
    atomic_write_text(targets[-1], table.to_csv(index=False, lineterminator="\n"))
    return ReportResult(table.to_dict(orient="records"), [str(p) for p in targets])
