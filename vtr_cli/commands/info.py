"""``vtr info LOG``: what a log holds (like ``ros2 bag info``), then the stereo pair and
calibration vtr would use, or what is missing for ``vtr teach``; ``vtr info --map DIR``: what a
map holds (vertices, keyframes, trials, and the experiences of each vertex with their bytes)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from vtr_cli.errors import VtrError
from vtr_cli.store.mapstore import load_map
from vtr_cli.store.trials import list_trials

if TYPE_CHECKING:
    from vtr_cli.logs.stereo import StereoOptions


@dataclass(frozen=True)
class InfoConfig:
    """``stereo``: how to choose the pair (None: the defaults, ``StereoOptions()``)."""

    log: Path
    stereo: StereoOptions | None = None


@dataclass(frozen=True)
class InfoResult:
    """``stereo`` is None, and ``missing_for_teach`` the reason, when teach could not run."""

    log: str
    storage: str
    files: list[str]
    size_bytes: int
    indexed: bool
    start_ns: int | None
    end_ns: int | None
    duration_s: float
    messages: int
    topics: list[dict]
    stereo: dict | None
    missing_for_teach: str | None = None

    def to_dict(self) -> dict:
        return {"log": self.log, "storage": self.storage, "files": self.files,
                "size_bytes": self.size_bytes, "indexed": self.indexed, "start_ns": self.start_ns,
                "end_ns": self.end_ns, "duration_s": self.duration_s, "messages": self.messages,
                "topics": self.topics, "stereo": self.stereo,
                "missing_for_teach": self.missing_for_teach}


def _stereo(log, options: StereoOptions) -> dict:
    """The stereo pair, its calibration and how its frames pair (errors as teach gives them)."""
    from vtr_cli.logs.messages import COMPRESSED_IMAGE
    from vtr_cli.logs.stereo import (
        DEFAULT_PAIR_TOLERANCE_NS,
        PairStats,
        check_paired,
        choose_stereo,
        pair_messages,
    )

    topics, cal = choose_stereo(log, options)
    first = next(iter(log.messages([topics.left])))
    encoding = getattr(first.msg, "format" if topics.image_type == COMPRESSED_IMAGE
                       else "encoding", "?")
    stats = PairStats()
    for _ in pair_messages(log, topics, DEFAULT_PAIR_TOLERANCE_NS, stats):
        pass
    check_paired(log, topics, stats)
    return {"left": topics.left, "right": topics.right, "left_info": topics.left_info,
            "right_info": topics.right_info, "type": topics.image_type, "encoding": encoding,
            **cal.to_dict(), "baseline_source": cal.baseline_source or cal.source,
            "pairs": stats.pairs, "unpaired_left": stats.unpaired_left,
            "unpaired_right": stats.unpaired_right, "skipped_messages": log.skipped}


def info(cfg: InfoConfig) -> InfoResult:
    """Storage, files, size, time range, topics with types, counts and mean rates; then the
    detected stereo pair and its calibration, or (``missing_for_teach``) why teach would stop.
    The log readers are imported here, not with the module: ``info --map`` reads no log."""
    from vtr_cli.logs.reader import open_log
    from vtr_cli.logs.stereo import StereoOptions

    options = cfg.stereo if cfg.stereo is not None else StereoOptions()
    log = open_log(cfg.log, strict=options.strict)
    span = log.time_range_ns()
    duration_s = log.duration_ns() / 1e9
    topics = [{"topic": t.name, "type": t.type, "count": t.count,
               "rate_hz": t.count / duration_s if duration_s > 0 else None}
              for t in log.topics()]
    try:
        stereo, missing = _stereo(log, options), None
    except VtrError as exc:  # the log is listed all the same; the CLI says it as teach would
        stereo, missing = None, str(exc)
    return InfoResult(str(log.path), log.storage, [str(f) for f in log.files],
                      sum(f.stat().st_size for f in log.files), log.indexed,
                      span[0] if span else None, span[1] if span else None, duration_s,
                      sum(t.count for t in log.topics()), topics, stereo, missing)


@dataclass(frozen=True)
class MapInfoConfig:
    map_dir: Path


@dataclass(frozen=True)
class MapInfoResult:
    """A map's identity and contents; ``experiences`` lists, per vertex that has any, its
    experiences (id, the trial that added it, features, bytes, frames matched, last trial
    matched) and their bytes."""

    map: str
    map_id: str
    format_version: int
    vertices: int
    length_m: float
    keyframes: int
    trials: list[int]
    experiences_total: int
    experiences_bytes: int
    vertices_with_experiences: int
    experiences: list[dict]

    def to_dict(self) -> dict:
        return asdict(self)


def map_info(cfg: MapInfoConfig) -> MapInfoResult:
    """What the map at ``cfg.map_dir`` holds, its experiences per vertex."""
    vmap = load_map(cfg.map_dir)
    store = vmap.experiences
    per_vertex = [{"vertex": v, "bytes": sum(e.bytes for e in es),
                   "experiences": [{**asdict(e), "bytes": e.bytes} for e in es]}
                  for v, es in sorted(store.by_vertex.items())]
    kf = vmap.info.keyframes
    return MapInfoResult(str(vmap.path), vmap.info.map_id, vmap.version, len(vmap.vertices),
                         float(vmap.info.length_m), int(kf.get("count", 0)) if kf else 0,
                         list_trials(vmap), len(store), store.bytes, len(per_vertex), per_vertex)
