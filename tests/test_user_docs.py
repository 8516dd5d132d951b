"""The README and the user guide stay true: their links resolve, the options, exit codes and keys
they name are the code's, and their generated parts (the set-up times, the benchmark blocks) are
what their generators write. Prose is not pinned: it may be reworded freely."""

import dataclasses
import re
from pathlib import Path

import click
import pytest

from tests.helpers.paths import REPO

README = REPO / "README.md"
GUIDE = sorted((REPO / "docs" / "guide").glob("*.md"))
BENCH_PAGE = REPO / "docs" / "benchmarks.md"
DESIGN = sorted((REPO / "docs" / "design").glob("*.md"))
USER = [README, *GUIDE]  # what a user reads to use vtr
ALL = [*USER, BENCH_PAGE, *DESIGN, REPO / "docs" / "FORMAT.md"]
# a generated block: <!-- NAME: start (...) --> ... <!-- NAME: end -->
BLOCK = re.compile(r"<!-- ([\w ]+): start.*?<!-- \1: end -->", re.S)
# a measured figure: a ratio (4.5x), an error in m or deg to the mm / 0.01 deg, a rate in deg/s
TYPED_FIGURE = re.compile(r"\d+(?:\.\d+)?x\b|\d\.\d{2,}(?: m(?![/\w])| deg)|\d+(?:\.\d+)? deg/s")
# options of other tools the docs mention (rosbag, bench.py, make)
OTHER_TOOLS = {"--split", "--readme", "--only"}
HELP = "--help"  # every command has it; the docs say so once


def prose(path: Path) -> str:
    """A page without its generated blocks."""
    return BLOCK.sub("", path.read_text())


def slug(heading: str) -> str:
    """GitHub's anchor of a markdown heading."""
    s = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return s.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    return {slug(m) for m in re.findall(r"^#+ (.*)$", path.read_text(), re.M)}


def vtr_options() -> dict[str, set[str]]:
    """Every vtr subcommand ("convert kitti", ...) -> its option names."""
    from vtr_cli.cli import main

    out: dict[str, set[str]] = {}

    def walk(cmd: click.Command, name: str) -> None:
        out[name] = {o for p in cmd.params if isinstance(p, click.Option)
                     for o in (*p.opts, *p.secondary_opts)}
        for sub_name, sub in getattr(cmd, "commands", {}).items():
            walk(sub, f"{name} {sub_name}".strip())

    walk(main, "")
    return out


@pytest.mark.parametrize("page", ALL, ids=lambda p: str(p.relative_to(REPO)))
def test_links_resolve(page):
    """Every relative link of a page names a file of the repository, and its #anchor a heading
    of that file."""
    for target in re.findall(r"\]\(([^)\s]+)\)", page.read_text()):
        if re.match(r"[a-z]+://", target):
            continue
        file, _, anchor = target.partition("#")
        dest = (page.parent / file).resolve() if file else page
        assert dest.exists(), f"{page.name} links to {target}, which does not exist"
        if anchor:
            assert anchor in anchors(dest), f"{page.name} links to {target}: no such heading"


@pytest.mark.parametrize("page", ALL, ids=lambda p: str(p.relative_to(REPO)))
def test_named_files_exist_and_no_machine_paths_or_issue_notes(page):
    """File names in backticks are in the repository; data paths are placeholders, not this
    machine's ../shared folder; no issue or note a user cannot see is referred to."""
    text = prose(page)
    assert "../shared" not in text and "shared/data" not in text
    refs = re.findall(r"\b[Ii]ssue \d+|\bissue notes\b|\breview \d+\b", text)
    assert not refs, f"{page.name} refers to {refs}"
    for ref in re.findall(r"`([\w./-]+\.(?:md|toml|py|json|png))`", text):
        if ref.split("/")[0] in ("docs", "sample_data", "vtr_cli", "bench", "tests"):
            assert (REPO / ref).exists(), f"{page.name} names {ref}, not in the repository"


def test_documented_options_are_vtr_s():
    """Every ``--option`` the README and the guide name is an option of some vtr command."""
    known = set().union(*vtr_options().values()) | OTHER_TOOLS | {HELP}
    for page in USER:
        named = set(re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", prose(page)))
        assert not named - known, f"{page.name} names options vtr lacks: {named - known}"


def test_every_vtr_option_is_documented():
    """Every option of every vtr command is named somewhere in the README or the guide."""
    text = "\n".join(prose(p) for p in USER)
    named = set(re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", text))
    missing = {f"vtr {cmd} {o}" for cmd, opts in vtr_options().items() for o in opts
               if o.startswith("--") and o not in named and o != "--help"}
    assert not missing, f"options not in the README or the guide: {sorted(missing)}"


def test_the_exit_codes_are_the_code_s():
    """The README's and the guide's exit codes are errors.py's."""
    from vtr_cli import errors

    code = {errors.EXIT_OK: "ok", errors.EXIT_ERROR: "error", errors.EXIT_USAGE: "usage",
            errors.EXIT_DEGRADED: "finished degraded"}
    for page in (README, REPO / "docs" / "guide" / "errors.md"):
        m = re.search(r"Exit codes: (.*?)\.", " ".join(prose(page).split()))
        assert m, f"{page.name} has no 'Exit codes:' list"
        said = {int(n): word for n, word in
                re.findall(r"\b(\d) (ok|error|usage|finished degraded)\b", m.group(1))}
        assert said == code, (page.name, said)


def test_the_guide_names_every_cause_of_exit_3():
    """Each cause of exit 3 the code reports is in the guide's exit-code section."""
    text = prose(REPO / "docs" / "guide" / "errors.md")
    section = " ".join(text[text.index("## Exit codes"):].split("\n## ", 1)[0].split())
    for cause in ("intervention", "not finished", "lost", "stereo partner", "corrupt",
                  "visual odometry", "refused", "ilc check"):
        assert cause in section, f"exit 3 cause {cause!r} missing from the guide"


def test_the_light_keys_are_the_scenario_s():
    """Every [light] key of the scenario parser is in the light page's table."""
    from vtr_cli.sim.scenario import LightParams

    text = (REPO / "docs" / "guide" / "light-and-experiences.md").read_text()
    for f in dataclasses.fields(LightParams):
        assert f"`[light] {f.name}`" in text, f"[light] {f.name} is not documented"


def test_the_layout_names_every_module():
    """The code layout lists every module of the package, each in its folder."""
    layout = (REPO / "docs" / "design" / "layout.md").read_text()
    for f in sorted((REPO / "vtr_cli").rglob("*.py")):
        if f.name in ("__init__.py", "__main__.py"):
            continue
        rel = f.relative_to(REPO / "vtr_cli")
        named = f"vtr_cli/{rel}" in layout or (
            len(rel.parts) == 2 and re.search(
                rf"^vtr_cli/{rel.parts[0]}/ (?:.*\n {{20,}})*.*\b{re.escape(f.name)}", layout,
                re.M))
        assert named, f"the layout does not name vtr_cli/{rel}"


def test_no_typed_figure_in_the_readme_or_the_benchmarks_prose():
    """Measured figures live in the generated blocks: the README's and the benchmarks page's
    prose hold none (a ratio, an error to the millimetre, a rate), nor a speed."""
    for page in (README, BENCH_PAGE):
        text = prose(page)
        assert not TYPED_FIGURE.findall(text), (page.name, TYPED_FIGURE.findall(text))
        for unit in ("frames/s", "pairs/s", "steps/s", "steps per second", "us per call"):
            assert unit not in text, f"a benchmark figure ({unit}) in {page.name}'s prose"


def test_the_learning_guide_quotes_only_the_code_s_bounds():
    """The learning page's figures are bounds the code or its tests hold (the goal, option
    defaults), not measurements typed by hand."""
    from tests.helpers.scenarios import GOAL_M, GOAL_NORM_OPTIMAL_M
    from vtr_cli.cli import repeat

    default = {p.name: p.default for p in repeat.params}
    allowed = {f"{GOAL_M:.2f} m", f"{GOAL_NORM_OPTIMAL_M:.2f} m",
               f"{default['max_lateral_error']:.2f} m"}
    typed = set(TYPED_FIGURE.findall(prose(REPO / "docs" / "guide" / "learning.md")))
    assert typed <= allowed, typed - allowed


def _blocks(page: Path) -> dict[str, str]:
    return {m.group(1): m.group(0) for m in BLOCK.finditer(page.read_text())}


def test_the_benchmark_blocks_are_what_bench_writes():
    """Every block of the benchmarks page is one bench.py names and writes, unedited."""
    from bench.bench import BLOCKS, parse_readme_block, readme_block

    text = BENCH_PAGE.read_text()
    found = _blocks(BENCH_PAGE)
    assert sorted(found) == sorted(s.removeprefix("<!-- ").removesuffix(": start")
                                   for _, s, _ in BLOCKS.values())
    for _, start, end in BLOCKS.values():
        lines, stamp = parse_readme_block(text, start, end)
        assert re.match(r"\d{4}-\d\d-\d\d, \d+ cores, load average [\d.]+ at the start$", stamp)
        a, b = text.index(start), text.index(end) + len(end)
        assert text[a:b] == readme_block(lines, stamp, start, end)


def test_the_benchmark_blocks_hold_what_their_runs_print():
    """The light block has one row an hour, the experiences block every trial of both
    experiments, the experiments block experiment 1's six trials and experiment 2's rows."""
    from bench.bench import (
        EXPERIENCE_NAMES,
        EXPERIENCE_TRIALS,
        EXPERIENCES_END,
        EXPERIENCES_START,
        EXPERIMENTS_END,
        EXPERIMENTS_START,
        LIGHT_END,
        LIGHT_HOURS,
        LIGHT_START,
        README_END,
        README_START,
        parse_readme_block,
    )

    text = BENCH_PAGE.read_text()
    lines, _ = parse_readme_block(text, README_START, README_END)
    assert lines[0].startswith("vtr benchmarks (python")
    lines, _ = parse_readme_block(text, LIGHT_START, LIGHT_END)
    rows = [ln for ln in lines if re.match(r"  \| \d\d:00 \|", ln)]
    assert [int(r.split("|")[1].split(":")[0]) for r in rows] == list(LIGHT_HOURS)
    lines, _ = parse_readme_block(text, EXPERIENCES_START, EXPERIENCES_END)
    rows = [ln for ln in lines if re.match(r"  \| \d+ \| \d\d:00 \|", ln)]
    trials = list(range(1, EXPERIENCE_TRIALS + 1))
    assert [int(r.split("|")[1]) for r in rows] == trials * len(EXPERIENCE_NAMES)
    for name in EXPERIENCE_NAMES:
        exp = name.split(".")[0]
        assert any(ln.startswith(f"  {exp}: relocalization per frame") for ln in lines)
    lines, _ = parse_readme_block(text, EXPERIMENTS_START, EXPERIMENTS_END)
    assert [int(ln.split("|")[1]) for ln in lines if re.match(r"  \| \d \|", ln)] == [*range(1, 7)]
    assert [ln.split("|")[1].strip() for ln in lines if re.match(r"  \| [a-z][^|]*\| \d", ln)] == [
        "trial 1", "trial 10 (learned)", "no ILC, fresh map"]


def test_the_set_up_times_are_what_setup_times_writes():
    """The README's set-up block is bench/setup_times.py's, unedited, one line per step it
    times, and the learning figure it copies is in the repository, small."""
    from bench.bench import parse_readme_block, readme_block
    from bench.setup_times import FIGURE, SETUP_END, SETUP_START, STEPS

    text = README.read_text()
    lines, stamp = parse_readme_block(text, SETUP_START, SETUP_END)
    assert re.match(r"\d{4}-\d\d-\d\d, \d+ cores, load average [\d.]+ at the start$", stamp)
    a, b = text.index(SETUP_START), text.index(SETUP_END) + len(SETUP_END)
    assert text[a:b] == readme_block(lines, stamp, SETUP_START, SETUP_END)
    assert [ln.split("  ")[0] for ln in lines] == [cmd for cmd, _ in STEPS]
    assert f"]({FIGURE.as_posix()})" in text
    assert (REPO / FIGURE).stat().st_size < 500_000  # a figure, not a data set in the repo


def test_the_repeat_guide_states_the_gates_the_code_applies():
    """The relocalization gates the repeat guide gives (the offset and heading from the vertex
    matched, the jump from the predicted pose, the acceleration allowed) are the code's."""
    import math

    from vtr_cli.control.deadreckon import MAX_ACCEL_MPS2
    from vtr_cli.model.localization import MAX_PRIOR_JUMP_M
    from vtr_cli.vision.reloc import MAX_HEADING_RAD, MAX_OFFSET_M, MAX_PRIOR_TURN_RAD

    text = " ".join(prose(REPO / "docs" / "guide" / "repeat.md").split())
    for figure in (f"{MAX_OFFSET_M:g} m", f"{math.degrees(MAX_HEADING_RAD):g} deg",
                   f"{MAX_PRIOR_JUMP_M:g} m", f"{MAX_ACCEL_MPS2:g} m/s^2",
                   f"{math.degrees(MAX_PRIOR_TURN_RAD):g} deg"):
        assert figure in text, f"the repeat guide does not give the gate {figure}"


def test_the_scenario_guide_s_error_example_is_what_vtr_says(tmp_path):
    """The bad-scenario example of the scenario guide is the parser's message for that file
    (it had gone stale: a zone kind was added after it was written)."""
    from tests.helpers.scenarios import SMALL_SCENARIO
    from vtr_cli.errors import ScenarioError
    from vtr_cli.sim.scenario import load_scenario

    text = " ".join((REPO / "docs" / "guide" / "scenarios.md").read_text().split())
    example = re.search(r"`vtr: error: (s\.toml: zones\[0\]\.kind is unknown: '(\w+)'[^`]*)`",
                        text)
    assert example, "the scenario guide has no error example"
    (tmp_path / "s.toml").write_text(SMALL_SCENARIO.replace('kind = "side-slope"',
                                                            f'kind = "{example.group(2)}"'))
    with pytest.raises(ScenarioError) as err:
        load_scenario(tmp_path / "s.toml")
    assert str(err.value).endswith(example.group(1)), (str(err.value), example.group(1))
