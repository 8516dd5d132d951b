"""A number held as text in map.json (``source.recorded_by``: teach's copy of a log's ``vtr_sim``
MCAP metadata, whose values are strings) is a plain JSON number, as ``str()`` of an int or a
float writes it: Python's ``float()`` / ``int()`` also take " 5 ", "1_0", "+5", "5." or
Arabic-Indic digits, none of which vtr writes (hygiene 6, stop 23's left-alone list)."""

import json
import re

import numpy as np
import pytest

from tests.helpers.scenarios import SMALL_SCENARIO
from vtr_cli import validation as sc
from vtr_cli.errors import MapFormatError
from vtr_cli.logs.reader import open_log
from vtr_cli.logs.writer import LogWriter
from vtr_cli.model.vertices import Vertices
from vtr_cli.sim.recorder import sim_metadata
from vtr_cli.sim.scenario import parse_scenario
from vtr_cli.store.mapstore import MAP_FILE, load_map, new_map_info, write_map
from vtr_cli.store.table import dump_json

# what float() or int() read and JSON does not: blanks, digit group marks, a sign or a point
# without digits on both sides, non-ASCII digits, words
NOT_PLAIN = [" 5 ", "5 ", "\t5", "5\n", "1_0", "+5", "5.", ".5", "05", "١٢", "５",
             "nan", "inf", "Infinity", "1e999", "0x10", "", "-", "1e", "1.5.2"]


@pytest.mark.parametrize("text", NOT_PLAIN)
def test_a_number_text_that_is_no_plain_json_number_is_refused(text):
    assert not sc.number_text(text)


@pytest.mark.parametrize("text", [" 5 ", "1_0", "+5", "05", "٣", "5 "])
def test_an_integer_text_that_is_no_plain_json_integer_is_refused(text):
    assert not sc.integer_text(text)


# every value vtr writes as such text is str() of a Python int or float (LogWriter.metadata)
WRITTEN = [0, 7, -3, 10**18, 12.0, 13.5, 1 / 3, -0.0, 1e-05, 2.5e16, 5e-324, 1.7976931348623157e308]


@pytest.mark.parametrize("value", WRITTEN)
def test_what_vtr_writes_is_a_number_text(value):
    text = str(value)
    assert sc.number_text(text) and json.loads(text) == value
    assert sc.integer_text(text) == isinstance(value, int)


def recorded_by(tmp_path, hour: float) -> dict:
    """A ``vtr_sim`` record as teach copies it: written by ``vtr sim record``'s own writer
    into an MCAP and read back from it."""
    log = tmp_path / "meta.mcap"
    with LogWriter(log, force=True) as w:
        w.metadata("vtr_sim", sim_metadata(parse_scenario(SMALL_SCENARIO), "teach", 0, hour))
    return open_log(log).metadata()["vtr_sim"]


def set_hour(f, text: str) -> None:
    """map.json ``f`` with ``recorded_by.time_of_day_h`` set to ``text`` (checksum made anew:
    a crafted document has a valid one)."""
    doc = json.loads(f.read_text())
    doc.pop("sha256", None)
    doc["source"]["recorded_by"]["time_of_day_h"] = text
    f.write_text(dump_json(doc))


@pytest.mark.parametrize("hour", [12.0, 7.25, 1 / 3 + 9])
def test_a_map_of_a_recorded_log_reads_and_a_padded_number_is_refused(tmp_path, hour):
    """A map whose ``recorded_by`` is what the writer made reads; the same map with its
    ``time_of_day_h`` padded or grouped is refused naming map.json and the key."""
    s = np.array([0.0, 0.2, 0.4])
    v = Vertices.planar(np.array([0, 1, 2]) * 10**9, s, s, 0 * s, 0 * s)
    rec = recorded_by(tmp_path, hour)
    write_map(tmp_path / "m", new_map_info({"kind": "log", "log": "x.mcap", "recorded_by": rec},
                                           v, 0.2, 3.5), v)
    assert float(load_map(tmp_path / "m").info.source["recorded_by"]["time_of_day_h"]) == hour
    f = tmp_path / "m" / MAP_FILE
    for bad in (f" {rec['time_of_day_h']} ", "1_2", "+12"):
        set_hour(f, bad)
        with pytest.raises(MapFormatError, match=re.escape(
                "'source.recorded_by.time_of_day_h' is ")) as e:
            load_map(tmp_path / "m")
        assert str(e.value).startswith(str(f)) and "a string of a number" in str(e.value)


@pytest.mark.parametrize("change", [{"time_of_day_h": "+12"}, {"time_of_day": "12.0"}])
def test_teach_refuses_a_vtr_sim_record_its_map_could_not_hold(tmp_path, change):
    """Review 6: teach copied a log's ``vtr_sim`` record into map.json unchecked, so a record
    the map reader refuses (a value it no longer reads, as "+12" since this check, or a key
    it does not know) gave a map that every later command refused, after the whole teach,
    with "re-create the map with `vtr teach`" (which made the same map). It is refused
    before any work, naming the log and the key; nothing is written."""
    from vtr_cli.commands.teach import TeachConfig, teach
    from vtr_cli.errors import LogError

    log = tmp_path / "meta.mcap"
    rec = sim_metadata(parse_scenario(SMALL_SCENARIO), "teach", 0, 12.0)
    with LogWriter(log, force=True) as w:
        w.metadata("vtr_sim", {**rec, **change})
    key = next(iter(change))
    with pytest.raises(LogError, match=re.escape(f"{log}: its vtr_sim metadata")) as e:
        teach(TeachConfig(map_dir=tmp_path / "m", log=log))
    assert f"'{key}'" in str(e.value) and "\n" not in str(e.value)
    assert not (tmp_path / "m").exists()
