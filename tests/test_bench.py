"""bench/bench.py's command line: ``--only NAME`` runs and rewrites one README block alone, and
every block the README has is one it can name."""

import re

import pytest

from tests.helpers.paths import REPO

README = (REPO / "README.md").read_text()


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
    readme = tmp_path / "README.md"
    readme.write_text(README)
    for name in blocks:
        ran.clear()
        assert bench.main(["--only", name, "--readme", str(readme)]) == 0
        assert ran == [name]
        lines, _ = bench.parse_readme_block(readme.read_text(), *blocks[name][1:])
        assert lines == [f"{name} figures"]
    # without --only every block runs, in the order of BLOCKS
    ran.clear()
    assert bench.main([]) == 0 and ran == list(blocks)


def test_every_readme_bench_block_has_a_name():
    """A block in the README that --only could not name could never be rewritten alone."""
    from bench import bench

    starts = re.findall(r"<!-- (bench[\w ]*): start", README)
    assert sorted(starts) == sorted(start.removeprefix("<!-- ").removesuffix(": start")
                                    for _, start, _ in bench.BLOCKS.values())
    names = re.search(r"Each block below is named (.*?): `python", README, re.S).group(1)
    assert re.findall(r"`(\w+)`", names) == list(bench.BLOCKS)
