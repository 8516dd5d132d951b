"""The step tables frozen before the one step loop replaced the two drive loops:
each is compared byte for byte with what the code writes today. A sim-made table is kept
whole under ``golden/`` (its diff shows what moved); a table derived from third-party data
(KITTI) only as its SHA-256 in ``golden/SHA256SUMS`` (the data is never committed).

``VTR_GOLDEN_WRITE=1`` writes today's tables instead of comparing: only when a change of
behaviour is intended, and said in the commit body."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

GOLDEN = Path(__file__).resolve().parents[1] / "loop" / "golden"
SUMS = GOLDEN / "SHA256SUMS"


def _sums() -> dict[str, str]:
    if not SUMS.exists():
        return {}
    return {name: digest for digest, name in
            (line.split(maxsplit=1) for line in SUMS.read_text().splitlines() if line.strip())}


def assert_golden(name: str, steps_csv: Path, whole: bool = True) -> None:
    """``steps_csv`` (a trial's ``steps.csv``) is byte for byte the frozen table ``name``:
    kept whole (``whole``) or as its SHA-256 (third-party data)."""
    data = Path(steps_csv).read_bytes()
    write = os.environ.get("VTR_GOLDEN_WRITE") == "1"
    if whole:
        frozen = GOLDEN / name
        if write:
            frozen.write_bytes(data)
            return
        assert frozen.exists(), f"{frozen} missing: VTR_GOLDEN_WRITE=1 to freeze it"
        if data != frozen.read_bytes():
            got = data.decode().splitlines()
            want = frozen.read_text().splitlines()
            first = next((k for k, (a, b) in enumerate(zip(got, want, strict=False)) if a != b),
                         min(len(got), len(want)))
            raise AssertionError(
                f"{steps_csv} differs from {frozen} ({len(got)} vs {len(want)} lines); first at "
                f"line {first + 1}:\n  got  {got[first] if first < len(got) else '<end>'}\n"
                f"  want {want[first] if first < len(want) else '<end>'}")
        return
    digest = hashlib.sha256(data).hexdigest()
    sums = _sums()
    if write:
        sums[name] = digest
        SUMS.write_text("".join(f"{d}  {n}\n" for n, d in sorted(sums.items())))
        return
    assert name in sums, f"{name} missing from {SUMS}: VTR_GOLDEN_WRITE=1 to freeze it"
    assert digest == sums[name], f"{steps_csv}: sha256 {digest}, frozen {sums[name]}"
