"""The docs stay true (issue 17): docs/FORMAT.md names every field the writers produce and none
they do not, README's benchmark figures sit in the block `make bench` rewrites, and what the
README says about exit codes and links holds.

Run after merging other branches too: a new field in a writer fails here until FORMAT.md
documents it, a documented field no writer produces fails until it is removed."""

import json
import re

import numpy as np
import pandas as pd
import pytest

from tests.helpers.cli import vtr
from tests.helpers.docs import NAME, documented
from tests.helpers.paths import REPO
from tests.helpers.scenarios import SMALL_SCENARIO
from vtr_cli.repeat import RepeatConfig, SpeedAuto, repeat
from vtr_cli.store.mapstore import Vertices, load_map, write_map
from vtr_cli.teach import TeachConfig, teach
from vtr_cli.tune import write_tuning

README = (REPO / "README.md").read_text()


def check(title: str, produced: set[str], rows: dict[str, str] | None = None) -> None:
    rows = documented(title) if rows is None else rows
    assert not (produced - set(rows)), f"{title}: written but not in FORMAT.md: " \
                                       f"{sorted(produced - set(rows))}"
    assert not (set(rows) - produced), f"{title}: in FORMAT.md but never written: " \
                                       f"{sorted(set(rows) - produced)}"


def check_nested(title: str, key: str, produced: set[str]) -> None:
    """Every key of a nested object (``ilc_params``, ...) is named in its row."""
    row = documented(title)[key]
    missing = produced - set(NAME.findall(row))
    assert not missing, f"{title} {key}: keys not named in FORMAT.md: {sorted(missing)}"


@pytest.fixture(scope="module")
def written(replay, tmp_path_factory):
    """Maps and trials that exercise every writer's optional fields: a simulator map (trials
    with --speed auto and a tuning.json), a log map (a recorded pass repeated, the sim trial
    recorded with --record), a log map with teach gaps."""
    d, sim_rec_map, log_map, _ = replay
    t = tmp_path_factory.mktemp("docs")
    (t / "s.toml").write_text(SMALL_SCENARIO)
    sim_map = t / "sim-map"
    teach(TeachConfig(map_dir=sim_map, scenario_path=t / "s.toml"))
    repeat(RepeatConfig(map_dir=sim_map, scenario_path=t / "s.toml", trial=1,
                        speed_auto=SpeedAuto()))
    write_tuning(sim_map, {"law": "p", "lookahead": 3})
    repeat(RepeatConfig(map_dir=sim_map, scenario_path=t / "s.toml", trial=2))
    # a map whose vertices past the fifth are teach gaps: the trial's maximum lies in them
    vmap = load_map(log_map)
    v = vmap.vertices
    tracked = np.arange(len(v)) < 5
    gapped = t / "gapped"
    write_map(gapped, vmap.info, Vertices(*(getattr(v, f) for f in (
        "stamp_ns", "distance_m", "x_m", "y_m", "z_m", "qx", "qy", "qz", "qw")), tracked),
        keyframes=[vmap.keyframes[i] for i in range(len(v))])
    assert vtr("repeat", d / "trial1.mcap", "--map", gapped, "--trial", 1).returncode == 0
    return [sim_map, sim_rec_map, log_map, gapped]


def _trials(maps):
    return [t for m in maps for t in sorted((m / "trials").iterdir())]


def test_map_json_fields(written):
    docs = [json.loads((m / "map.json").read_text()) for m in written]
    check("map.json", set().union(*docs))
    for key in ("source", "camera", "keyframes"):
        produced = set().union(*(d[key] for d in docs if isinstance(d.get(key), dict)))
        if key == "source":  # a log map taught from a simulator log names its recording
            produced |= set().union(*(d["source"].get("recorded_by", {}) for d in docs))
        check_nested("map.json", key, produced)


def test_vertices_columns(written):
    cols = set()
    for m in written:
        cols |= set(pd.read_csv(m / "vertices.csv", skiprows=1).columns)
    check("vertices.csv", cols)


def test_summary_fields(written):
    docs = [json.loads((t / "summary.json").read_text()) for t in _trials(written)]
    check("trials/NNNN/summary.json", set().union(*docs))
    for key in ("controller", "ilc_params", "plant_model", "speed_auto"):
        check_nested("trials/NNNN/summary.json", key,
                     set().union(*(d[key] for d in docs if key in d)))


def test_steps_columns_and_meta(written):
    cols, meta = set(), set()
    for t in _trials(written):
        cols |= set(pd.read_csv(t / "steps.csv").columns)
        meta |= set(json.loads((t / "steps.meta.json").read_text()))
    check("trials/NNNN/steps.csv", cols)
    check("trials/NNNN/steps.meta.json", meta)


def test_memory_columns(written):
    cols = set()
    for t in _trials(written):
        cols |= set(pd.read_csv(t / "memory.csv", skiprows=1).columns)
    check("trials/NNNN/memory.csv", cols)


def test_tuning_fields(written):
    check("tuning.json", set(json.loads((written[0] / "tuning.json").read_text())))


def test_every_written_file_reads_back(written):
    """What the writers produce (above: exactly what FORMAT.md documents) reads back whole, now
    that readers refuse an unknown key: map.json with its sections, vertices, keyframes,
    experiences, every trial's summary, steps and memory, tuning.json."""
    from vtr_cli.store.trials import list_trials, read_memory, read_steps, read_summary
    from vtr_cli.tuning import read_tuning

    for m in written:
        vmap = load_map(m)
        if vmap.keyframes is not None:
            assert len(vmap.keyframes[0]) > 0
        for e in list(vmap.experiences.entries)[:1]:
            assert len(vmap.experiences.keyframe(e)) > 0
        for t in list_trials(vmap):
            assert read_summary(vmap, t)["trial"] == t
            assert len(read_steps(vmap, t)) > 0 and read_memory(vmap, t).trial == t
    assert read_tuning(written[0]) == {"law": "p", "lookahead": 3}


def test_keyframe_arrays(written):
    with np.load(sorted((written[2] / "keyframes").iterdir())[0]) as block:
        check("keyframes/block_NNNNNN.npz", set(block.files))


def test_readme_names_no_missing_file_and_no_local_data_path():
    """README's file names are in the repository; data paths are placeholders, not this
    machine's ../shared folder."""
    assert "../shared" not in README and "shared/data" not in README
    for ref in re.findall(r"`([\w./-]+\.(?:md|toml|py|json))`", README):
        if ref.endswith(".md") or ref.split("/")[0] in ("docs", "sample_data", "vtr_cli",
                                                        "bench", "tests"):
            assert (REPO / ref).exists() or list(REPO.rglob(ref)), \
                f"README names {ref}, which is not in the repository"


def test_exit_codes_section_names_every_cause_of_3():
    """Each cause of exit 3 the code has is in README's exit-code list."""
    m = re.search(r"^Exit codes:(.*?)(?:\n\n)", README, re.M | re.S)
    assert m, "README has no 'Exit codes:' paragraph"
    text = m.group(1)
    for cause in ("intervention", "not finished", "lost", "stereo partner", "corrupt",
                  "visual odometry", "refused", "ilc check"):
        assert cause in text, f"exit 3 cause {cause!r} missing from README's exit codes"


def test_readme_benchmarks_are_the_block_make_bench_writes():
    from bench.bench import README_END, README_START, parse_readme_block, readme_block

    lines, stamp = parse_readme_block(README)
    assert re.match(r"\d{4}-\d\d-\d\d, \d+ cores, load average [\d.]+ at the start$", stamp)
    assert lines[0].startswith("vtr benchmarks (python") and len(lines) > 20
    a, b = README.index(README_START), README.index(README_END) + len(README_END)
    assert README[a:b] == readme_block(lines, stamp)  # not edited since make bench wrote it
    # no benchmark figure outside the block: speeds, rates and timings live only there
    rest = README[:a] + README[b:]
    for unit in ("frames/s", "pairs/s", "steps/s", "steps per second", "ms for", "us per call"):
        assert unit not in rest, f"a benchmark figure ({unit}) outside the bench block"


def test_readme_light_table_is_the_block_make_bench_writes():
    """The teach-only localization by hour (issue 15) is the light block bench.py writes: one
    row per hour from 11:00 to 19:00."""
    from bench.bench import LIGHT_END, LIGHT_HOURS, LIGHT_START, parse_readme_block, readme_block

    lines, stamp = parse_readme_block(README, LIGHT_START, LIGHT_END)
    assert re.match(r"\d{4}-\d\d-\d\d, \d+ cores, load average [\d.]+ at the start$", stamp)
    a, b = README.index(LIGHT_START), README.index(LIGHT_END) + len(LIGHT_END)
    assert README[a:b] == readme_block(lines, stamp, LIGHT_START, LIGHT_END)
    rows = [ln for ln in lines if re.match(r"  \| \d\d:00 \|", ln)]
    assert [int(r.split("|")[1].split(":")[0]) for r in rows] == list(LIGHT_HOURS)


def test_readme_experiences_block_is_the_one_make_bench_writes():
    """The comparison with `--experiences 0` (issue 15) is a block of its own that bench.py
    writes whole: nothing in it edited by hand."""
    from bench.bench import EXPERIENCES_END, EXPERIENCES_START, parse_readme_block, readme_block

    lines, stamp = parse_readme_block(README, EXPERIENCES_START, EXPERIENCES_END)
    a, b = README.index(EXPERIENCES_START), README.index(EXPERIENCES_END) + len(EXPERIENCES_END)
    assert README[a:b] == readme_block(lines, stamp, EXPERIENCES_START, EXPERIENCES_END)


def test_readme_experiences_block_has_every_trial_of_both_experiments():
    """Its rows: trials 1-8 of each sample experiment, with the cost and the map's size."""
    from bench.bench import (
        EXPERIENCE_NAMES,
        EXPERIENCE_TRIALS,
        EXPERIENCES_END,
        EXPERIENCES_START,
        parse_readme_block,
    )

    lines, stamp = parse_readme_block(README, EXPERIENCES_START, EXPERIENCES_END)
    assert re.match(r"\d{4}-\d\d-\d\d, \d+ cores, load average [\d.]+ at the start$", stamp)
    rows = [ln for ln in lines if re.match(r"  \| \d+ \| \d\d:00 \|", ln)]
    trials = list(range(1, EXPERIENCE_TRIALS + 1))
    assert [int(r.split("|")[1]) for r in rows] == trials * len(EXPERIENCE_NAMES)
    for name in EXPERIENCE_NAMES:
        exp = name.split(".")[0]
        assert any(ln.startswith(f"  {exp}: relocalization per frame") for ln in lines)
        assert any(ln.startswith(f"  {exp}: the map after {EXPERIENCE_TRIALS} trials")
                   for ln in lines)


# a measured figure: a ratio (4.5x), an error in m or deg to the mm / 0.01 deg, a rate in deg/s
TYPED_FIGURE = re.compile(r"\d+(?:\.\d+)?x\b|\d\.\d{2,}(?: m(?![/\w])| deg)|\d+(?:\.\d+)? deg/s")


def test_readme_experiments_block_is_the_one_make_bench_writes():
    """The paper's two experiments and the safe-learning runs are a block bench.py writes whole
    (the team rule: a figure in the docs comes from a run that writes it): experiment 1's six
    trials and experiment 2's three rows, and no measured ratio or error typed in the prose of
    the two sections that describe them."""
    from bench.bench import EXPERIMENTS_END, EXPERIMENTS_START, parse_readme_block, readme_block

    lines, stamp = parse_readme_block(README, EXPERIMENTS_START, EXPERIMENTS_END)
    assert re.match(r"\d{4}-\d\d-\d\d, \d+ cores, load average [\d.]+ at the start$", stamp)
    a, b = README.index(EXPERIMENTS_START), README.index(EXPERIMENTS_END) + len(EXPERIMENTS_END)
    assert README[a:b] == readme_block(lines, stamp, EXPERIMENTS_START, EXPERIMENTS_END)
    assert [int(ln.split("|")[1]) for ln in lines if re.match(r"  \| \d \|", ln)] == [*range(1, 7)]
    assert [ln.split("|")[1].strip() for ln in lines if re.match(r"  \| [a-z][^|]*\| \d", ln)] == [
        "trial 1", "trial 10 (learned)", "no ILC, fresh map"]
    sections = [README[README.index(h):].split("\n#", 1)[0]
                for h in ("### Safe learning", "## The paper's two experiments")]
    for text in sections:
        prose = text.split(EXPERIMENTS_START)[0] + text.partition(EXPERIMENTS_END)[2]
        typed = TYPED_FIGURE.findall(prose)
        assert not typed, f"figures typed outside the experiments block: {typed}"


def test_readme_learning_prose_quotes_the_learning_block_not_typed_figures():
    """README's "Learning at 1.0 m/s" held measured figures typed by hand (issue 14's "1.24x"
    of --speed auto's creep; the P law's 0.31-0.49 m, norm-optimal's 0.033-0.052 m, experiment
    1's 50.7 / 23.1 deg/s, ...): its figures are the learning block's, pointed to. The only
    figures left in its prose are issue 14's goal (tests/test_experiments_goal.py's bounds)."""
    from tests.helpers.scenarios import GOAL_M, GOAL_NORM_OPTIMAL_M

    section = README[README.index("### Learning at 1.0 m/s"):].split("\n#", 1)[0]
    section = " ".join(section.split())  # the sentences unwrapped
    assert "`S` scaled with `v^2`" in section and "the learning block" in section
    goal = {f"{GOAL_M:.2f} m", f"{GOAL_NORM_OPTIMAL_M:.2f} m"}
    typed = [f for f in TYPED_FIGURE.findall(section) if f not in goal]
    assert not typed, f"figures typed in README's Learning at 1.0 m/s: {typed}"
    assert (f"every law within {GOAL_M:.2f} m, norm-optimal within {GOAL_NORM_OPTIMAL_M:.2f} m"
            in section)


def test_readme_documents_the_light():
    """Every [light] key is in README's scenario tables, and --time-of-day is described."""
    import dataclasses

    from vtr_cli.sim.scenario import LightParams

    for f in dataclasses.fields(LightParams):
        assert f"`[light] {f.name}`" in README, f"README does not document [light] {f.name}"
    assert README.count("--time-of-day") >= 2  # vtr repeat --sim and vtr sim record


def test_layout_names_every_module():
    """README's layout section lists every module of the package, each in its folder."""
    layout = README[README.index("## Layout"):README.index("## Status")]
    for f in sorted((REPO / "vtr_cli").rglob("*.py")):
        if f.name in ("__init__.py", "__main__.py"):
            continue
        rel = f.relative_to(REPO / "vtr_cli")
        named = f"vtr_cli/{rel}" in layout or (
            len(rel.parts) == 2 and re.search(
                rf"^vtr_cli/{rel.parts[0]}/ (?:.*\n {{20,}})*.*\b{re.escape(f.name)}", layout,
                re.M))
        assert named, f"README's layout does not name vtr_cli/{rel}"
