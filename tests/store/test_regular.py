"""Regular files only (issue 29): every file vtr reads from a map, a dataset or an option is
opened by ``vtr_cli.store.regular`` without blocking, without leaving its folder through a link,
and within a size bound checked before reading; and a table's header is bounded before the
table is parsed."""

import os
import signal
import tracemalloc

import pandas as pd
import pytest

from vtr_cli.errors import MapFormatError
from vtr_cli.store.regular import read_regular, read_regular_text
from vtr_cli.store.table import MAX_HEADER_CHARS, read_table, write_table


@pytest.fixture
def alarm():
    """Fail (not hang) a test whose read blocks: 10 s is ample for a few small files."""
    def hung(*_):
        raise TimeoutError("blocked on a file that is not a regular file")
    old = signal.signal(signal.SIGALRM, hung)
    signal.alarm(10)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


def test_a_fifo_is_refused_without_blocking(tmp_path, alarm):
    f = tmp_path / "vertices.csv"
    os.mkfifo(f)  # no writer: open() without O_NONBLOCK waits for one for ever
    with pytest.raises(MapFormatError, match="vertices.csv: not a regular file"):
        read_regular(f, "table", 1 << 20, MapFormatError)


def test_a_folder_or_a_missing_file_is_one_error(tmp_path):
    with pytest.raises(MapFormatError, match="not a regular file"):
        read_regular(tmp_path, "table", 1 << 20, MapFormatError)
    with pytest.raises(MapFormatError, match="nope.csv: missing; re-create"):
        read_regular(tmp_path / "nope.csv", "table", 1 << 20, MapFormatError,
                     missing="missing; re-create it")


def test_a_link_out_of_the_folder_is_refused_and_one_inside_is_read(tmp_path):
    outside = tmp_path / "outside.txt"
    outside.write_text("precious")
    root = tmp_path / "map"
    root.mkdir()
    (root / "out.json").symlink_to(outside)
    with pytest.raises(MapFormatError, match="out.json: a link out of the map"):
        read_regular(root / "out.json", "document", 1 << 20, MapFormatError, root, folder="map")
    (root / "real.json").write_text("{}")
    (root / "in.json").symlink_to(root / "real.json")
    assert read_regular_text(root / "in.json", "document", 1 << 20, MapFormatError, root) == "{}"
    # an option's file (no folder): the link the user named is followed to its file
    assert read_regular_text(root / "out.json", "document", 1 << 20, MapFormatError) == \
        "precious"


def test_a_file_over_its_bound_is_refused_before_it_is_read(tmp_path):
    f = tmp_path / "big.json"
    with open(f, "wb") as fh:
        fh.truncate(64 << 20)  # sparse: 64 MiB that take no disk
    tracemalloc.start()
    try:
        with pytest.raises(MapFormatError, match="exceeds vtr's limit of 1048576 bytes"):
            read_regular(f, "document", 1 << 20, MapFormatError)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 1 << 20  # nothing of the file was read


def test_a_table_header_of_200000_names_is_refused_before_it_is_parsed(tmp_path):
    """Issue 29: a 1.5 MB vertices.csv whose header names 200,000 columns took 1.9 GB and
    45 s in the CSV parser before its one-line error."""
    f = tmp_path / "vertices.csv"
    write_table(f, "vtr-vertices", 1, {}, pd.DataFrame({"vertex_id": [0, 1]}))
    head, _, rest = f.read_text().partition("\n")
    names = ",".join(f"c{i}" for i in range(200_000))
    f.write_text(head.replace(', "sha256"', ', "x_sha256"') + "\n" + names + "\n"
                 + rest.partition("\n")[2])
    assert len(names) > MAX_HEADER_CHARS
    tracemalloc.start()
    try:
        with pytest.raises(MapFormatError, match="column header of .* characters"):
            read_table(f, "vtr-vertices", 1, ("vertex_id",), MapFormatError)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 32 << 20  # the file's text a few times over; the parser took 1.9 GB


def test_a_table_header_of_unknown_names_within_the_bound_is_refused_by_name(tmp_path):
    f = tmp_path / "vertices.csv"
    write_table(f, "vtr-vertices", 1, {}, pd.DataFrame({"vertex_id": [0], "vertex_idd": [1]}))
    with pytest.raises(MapFormatError, match="unknown column 'vertex_idd'"):
        read_table(f, "vtr-vertices", 1, ("vertex_id",), MapFormatError)
