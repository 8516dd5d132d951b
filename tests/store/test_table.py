"""Versioned tables: the plain-CSV steps table with its sidecar (vtr-steps v2), old header-line
tables still read, strict JSON documents."""

import json
import math

import numpy as np
import pandas as pd
import pytest

from vtr_cli.errors import MapFormatError
from vtr_cli.store.table import (
    dump_json,
    dump_table,
    dumps_strict,
    read_json,
    read_table,
    sidecar_path,
    write_table,
)

FRAME = pd.DataFrame({"step": [0, 1, 2], "lateral_error_m": [0.1, math.nan, 1 / 3],
                      "status": ["localized", "lost", "localized"]})
OTHER = ("lateral_error_m", "status")  # its columns besides the required one


def test_sidecar_table_is_plain_csv_and_round_trips(tmp_path):
    f = tmp_path / "steps.csv"
    write_table(f, "vtr-steps", 2, {"map_id": "m", "rows": 3}, FRAME, sidecar=True)
    plain = pd.read_csv(f)  # pandas, spreadsheets, PlotJuggler: no header line to skip
    assert list(plain.columns) == list(FRAME.columns) and len(plain) == 3
    meta, back = read_table(f, "vtr-steps", 2, ("step",), MapFormatError, OTHER)
    assert meta["map_id"] == "m" and sidecar_path(f).name == "steps.meta.json"
    pd.testing.assert_frame_equal(back, FRAME)  # repr floats: exact
    with pytest.raises(MapFormatError, match="newer"):
        read_table(f, "vtr-steps", 1, ("step",), MapFormatError, OTHER)


def test_an_edited_or_orphaned_sidecar_table_is_refused(tmp_path):
    f = tmp_path / "steps.csv"
    write_table(f, "vtr-steps", 2, {"rows": 3}, FRAME, sidecar=True)
    f.write_text(f.read_text().replace("0.1,", "0.2,"))
    with pytest.raises(MapFormatError, match="steps.meta.json"):
        read_table(f, "vtr-steps", 2, ("step",), MapFormatError, OTHER)
    sidecar_path(f).unlink()
    with pytest.raises(MapFormatError, match="no format header"):
        read_table(f, "vtr-steps", 2, ("step",), MapFormatError, OTHER)


def test_header_line_tables_of_version_1_still_read(tmp_path):
    f = tmp_path / "steps.csv"
    f.write_text(dump_table("vtr-steps", 1, {"rows": 3}, FRAME))
    meta, back = read_table(f, "vtr-steps", 2, ("step",), MapFormatError, OTHER)
    assert meta["version"] == 1
    pd.testing.assert_frame_equal(back, FRAME)


def test_a_column_the_reader_does_not_know_is_refused(tmp_path):
    f = tmp_path / "steps.csv"
    write_table(f, "vtr-steps", 2, {"rows": 3}, FRAME, sidecar=True)
    with pytest.raises(MapFormatError, match=r"unknown column 'lateral_error_m' \(did you mean "
                       r"'lateral_error_m_ff'\?\)"):
        read_table(f, "vtr-steps", 2, ("step",), MapFormatError, ("lateral_error_m_ff",
                                                                   "status"))


def test_json_documents_are_strict_and_old_nan_ones_still_read(tmp_path):
    doc = {"format": "vtr-trial", "version": 1, "a": math.nan, "b": [np.float32("inf"), 1],
           "c": np.int64(3), "d": {"e": np.float64(0.5)}}
    text = dump_json(doc)
    strict = json.loads(text, parse_constant=lambda c: pytest.fail(f"not JSON: {c}"))
    assert strict["a"] is None and strict["b"] == [None, 1] and strict["c"] == 3
    f = tmp_path / "s.json"
    f.write_text(text)
    assert read_json(f, "vtr-trial", 1, MapFormatError, "fix")["d"] == {"e": 0.5}
    # written before null: NaN in the text, its checksum of that text
    from vtr_cli.store.table import _canonical, _sha256
    old = {"format": "vtr-trial", "version": 1, "a": math.nan}
    f.write_text(json.dumps({**old, "sha256": _sha256(_canonical(old))}))
    assert math.isnan(read_json(f, "vtr-trial", 1, MapFormatError, "fix")["a"])
    assert dumps_strict({"x": math.inf}) == '{"x": null}'


@pytest.mark.parametrize("version", [True, 1.0, "1", None, 0])
def test_a_document_version_that_is_not_a_positive_integer_is_refused(tmp_path, version):
    """A document's version is an integer: ``true`` passed as 1 (bool is an int in Python),
    where every other number of a document refuses a bool."""
    f = tmp_path / "doc.json"
    f.write_text(json.dumps({"format": "vtr-test", "version": version}))
    with pytest.raises(MapFormatError, match=r"doc\.json: bad format version"):
        read_json(f, "vtr-test", 1, MapFormatError, "fix it")
