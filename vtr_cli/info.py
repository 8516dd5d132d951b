"""``vtr info LOG``: what a log holds and which stereo pair and calibration vtr would use."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from vtr_cli.logs.messages import COMPRESSED_IMAGE
from vtr_cli.logs.reader import Log
from vtr_cli.logs.stereo import (
    DEFAULT_PAIR_TOLERANCE_NS,
    PairStats,
    StereoOptions,
    check_paired,
    choose_stereo,
    pair_messages,
)


@dataclass(frozen=True)
class InfoConfig:
    log: Path
    stereo: StereoOptions = field(default_factory=StereoOptions)


@dataclass(frozen=True)
class InfoResult:
    log: str
    indexed: bool
    duration_s: float
    topics: list[dict]
    stereo: dict

    def to_dict(self) -> dict:
        return {"log": self.log, "indexed": self.indexed, "duration_s": self.duration_s,
                "topics": self.topics, "stereo": self.stereo}


def info(cfg: InfoConfig) -> InfoResult:
    """Topics, types, counts, duration, the detected stereo pair and its calibration."""
    log = Log(cfg.log, strict=cfg.stereo.strict)
    topics, cal = choose_stereo(log, cfg.stereo)
    first = next(iter(log.messages([topics.left])))
    encoding = getattr(first.msg, "format" if topics.image_type == COMPRESSED_IMAGE
                       else "encoding", "?")
    stats = PairStats()
    for _ in pair_messages(log, topics, DEFAULT_PAIR_TOLERANCE_NS, stats):
        pass
    check_paired(log, topics, stats)
    stereo = {"left": topics.left, "right": topics.right, "left_info": topics.left_info,
              "right_info": topics.right_info, "type": topics.image_type, "encoding": encoding,
              **cal.to_dict(), "pairs": stats.pairs, "unpaired_left": stats.unpaired_left,
              "unpaired_right": stats.unpaired_right, "skipped_messages": log.skipped}
    return InfoResult(str(log.path), log.indexed, log.duration_ns() / 1e9,
                      [{"topic": t.name, "type": t.type, "count": t.count} for t in log.topics()],
                      stereo)
