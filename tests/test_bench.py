"""bench/bench.py's command line: ``--only NAME`` runs and rewrites one block of the benchmarks
page alone (docs/benchmarks.md, which ``make bench`` writes), and every block it has is one
bench.py can name."""


import pytest

from tests.helpers.paths import REPO

PAGE = (REPO / "docs" / "benchmarks.md").read_text()


def test_only_an_unknown_block_is_refused_naming_the_known_ones(capsys):
    from bench import bench

    with pytest.raises(SystemExit) as e:
        bench.main(["--only", "nope"])
    assert e.value.code == 2  # usage
    err = capsys.readouterr().err
    assert "'nope'" in err and all(f"'{name}'" in err for name in bench.BLOCKS), err


def test_only_runs_and_rewrites_that_block_alone(tmp_path, monkeypatch):
    from bench import bench

    ran = []
    blocks = {name: (lambda name=name: (ran.append(name), print(f"{name} figures")),
                     start, end) for name, (_, start, end) in bench.BLOCKS.items()}
    monkeypatch.setattr(bench, "BLOCKS", blocks)
    readme = tmp_path / "benchmarks.md"
    readme.write_text(PAGE)
    for name in blocks:
        ran.clear()
        assert bench.main(["--only", name, "--readme", str(readme)]) == 0
        assert ran == [name]
        lines, _ = bench.parse_readme_block(readme.read_text(), *blocks[name][1:])
        assert lines == [f"{name} figures"]
    # without --only every block runs, in the order of BLOCKS
    ran.clear()
    assert bench.main([]) == 0 and ran == list(blocks)


def test_make_bench_writes_the_benchmarks_page():
    """make bench rewrites docs/benchmarks.md, whose blocks the tests check
    (tests/test_user_docs.py)."""
    makefile = (REPO / "Makefile").read_text()
    bench = makefile[makefile.index("\nbench:"):].split("\n\n", 1)[0]
    assert "bench/bench.py --readme docs/benchmarks.md" in bench
