"""Benchmarks of vtr (``make bench``): figures printed, nothing asserted.

- command start-up: ``vtr --help``, ``vtr info --map``, ``vtr report`` as whole processes, and
  the heavy packages each imports,
- simulated closed-loop control steps per second (experiment 1 and 2 scenarios),
- teach (operator drive + vertex cutting) steps per second,
- ILC memory update time (per-vertex errors + eq. 2 + eq. 3 ramp) for 250, 2,500 and 25,000
  vertices, to show it grows linearly,
- nearest-vertex search cost per call for maps of 250 to 250,000 vertices (constant),
- simulator stereo rendering (640x480 pair) and reading the sample teach log (pairs per second),
- reading the same KITTI log as MCAP, ROS 1 bag (plain, lz4, bz2), rosbag2 sqlite3 and a 3-way
  split bag (messages and decoded stereo pairs per second, and the ratio to MCAP),
- teach throughput, closed-loop steps per second with vision in the simulator,
- repeat throughput on the sample repeat log (frames per second),
- learning-law updates (p, q-filtered, norm-optimal) and the convergence check for 250 to
  25,000 vertices (linear: the lifted model is a band, norm-optimal a block-tridiagonal solve),
- per-frame cost of finding the nearest vertex and its keyframe on maps of 250 to 25,000
  vertices (constant: keyframes are loaded in blocks, lazily),
- in a block of its own, teach-only relocalization by the hour of the repeat (the light).
- in a block of its own, experiences: both sample experiments taught at 11:00 and
  repeated 8 trials an hour apart with vision in the loop, with experiences and with the teach
  keyframes only: per trial the share localized, the localization error, the true maximum
  lateral error, the per-frame relocalization cost (on the same frames), what ILC cut, and
  the map's experiences after the 8 trials.
- in a block of its own, the paper's two experiments (truth localization, the sample seed and
  others) and the safe-learning runs the README describes.
"""

from __future__ import annotations

import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from vtr_cli.control.ilc import learn, vertex_errors
from vtr_cli.geometry import NearestVertexTracker
from vtr_cli.logs.reader import Log, open_log
from vtr_cli.logs.stereo import StereoStream, detect_stereo, resolve_calibration
from vtr_cli.params import IlcParams
from vtr_cli.sim.camera import StereoCamera, World
from vtr_cli.sim.drive import drive_repeat, drive_teach
from vtr_cli.sim.route import build_route
from vtr_cli.sim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


def best_of(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def bench_sim() -> None:
    print("closed-loop simulation (truth + noise localization, 5 plant sub-steps per step)")
    for name in ("exp1-side-slope.toml", "exp2-valley-speed.toml"):
        sc = load_scenario(ROOT / "sample_data" / name)
        t0 = time.perf_counter()
        taught = drive_teach(sc)
        teach_s = time.perf_counter() - t0
        v = taught.vertices
        ff = np.zeros(len(v))
        runs = []
        for trial in (1, 2, 3):
            t0 = time.perf_counter()
            run = drive_repeat(sc, v, trial, sc.speed_for_trial(1), ff, sc.controller, sc.ilc)
            runs.append((len(run.steps), time.perf_counter() - t0))
        steps, secs = max(runs, key=lambda r: r[0] / r[1])
        rate = sc.robot.control_rate_hz
        print(f"  {sc.name:24s} repeat {steps / secs:8.0f} steps/s ({steps / secs / rate:5.0f}x "
              f"real time at {rate:g} Hz); teach {taught.steps / teach_s:8.0f} steps/s, "
              f"{len(v)} vertices")


def bench_ilc() -> None:
    print("ILC update (per-vertex errors from the step table + eq. 2 + eq. 3 ramp)")
    params = IlcParams()
    rng = np.random.default_rng(0)
    base = None
    for n in (250, 2_500, 25_000):
        steps = 6 * n  # about 6 control steps per 0.2 m vertex at 0.35 m/s and 10 Hz
        step_vertex = np.sort(rng.integers(0, n, steps))
        e_l = rng.normal(0, 0.05, steps)
        e_h = rng.normal(0, 0.03, steps)
        omega = rng.normal(0, 0.05, n)

        def update(sv=step_vertex, el=e_l, eh=e_h, om=omega, n=n) -> None:
            learn(om, vertex_errors(sv, el, n), vertex_errors(sv, eh, n), params)

        secs = best_of(update, 7 if n < 25_000 else 5)
        base = base or secs / n
        print(f"  {n:7d} vertices: {secs * 1e3:8.3f} ms  ({secs / n * 1e9:6.0f} ns/vertex, "
              f"{secs / n / base:4.1f}x the per-vertex cost at 250)")


def bench_laws() -> None:
    """The learning laws' update and the convergence check, for 250 to 25,000 vertices."""
    from vtr_cli.control.convergence import check_update
    from vtr_cli.control.laws import apply_law
    from vtr_cli.control.lifted import PlantModel, lifted_band, linearization
    from vtr_cli.params import ControllerParams

    print("learning-law update (lifted band of the closed loop, its horizon a time + the law) "
          "and convergence check")
    rng = np.random.default_rng(1)
    plant = PlantModel(10.0, 0.1, 0.3, 0.85)
    for n, speed in ((250, 0.35), (2_500, 0.35), (25_000, 0.35), (25_000, 1.0)):
        d = np.arange(n) * 0.2
        e_l, e_h = rng.normal(0, 0.05, n), rng.normal(0, 0.03, n)
        omega = rng.normal(0, 0.05, n)
        ds, v, h = linearization(d, np.full(n, speed), e_h)
        t0 = time.perf_counter()
        band = lifted_band(ds, v, h, ControllerParams(), plant)
        band_s = time.perf_counter() - t0
        times = {}
        for law in ("p", "q-filtered", "norm-optimal"):
            p = IlcParams(law=law)
            t0 = time.perf_counter()
            apply_law(omega, e_l, e_h, p, np.zeros(n, dtype=bool), d, v, band)
            times[law] = time.perf_counter() - t0
        t0 = time.perf_counter()
        check_update(d, v, h, ControllerParams(), IlcParams(), plant, band)
        check_s = time.perf_counter() - t0
        print(f"  {n:6d} vertices at {speed:4.2f} m/s (band of {band.shape[1]:3d}): "
              f"band {band_s:6.3f} s; update p {times['p'] * 1e3:7.1f} ms, "
              f"q-filtered {times['q-filtered'] * 1e3:7.1f} ms, norm-optimal "
              f"{times['norm-optimal']:6.3f} s (with the band "
              f"{band_s + times['norm-optimal']:6.3f} s); check {check_s:5.2f} s")


def _learning_job(job: tuple) -> tuple:
    """One learning run of ``bench_learning`` in its own process (truth localization): teach,
    then the trials, in a temporary folder; ``job`` is (kind, law, route, seed)."""
    import logging
    import tempfile

    sys.path.insert(0, str(ROOT))  # the goal's routes are the tests' (one definition)
    from tests.helpers.paths import EXP1, EXP2
    from tests.helpers.scenarios import RANDOM, ROUTES, SMALL_SCENARIO, with_seed
    from vtr_cli.commands.repeat import RepeatConfig, SpeedAuto, repeat
    from vtr_cli.commands.teach import TeachConfig, teach
    from vtr_cli.store.mapstore import load_map
    from vtr_cli.store.trials import read_memory

    logging.getLogger("vtr_cli").setLevel(logging.ERROR)
    kind, law, route, seed = job
    texts = {"exp1": EXP1.read_text(), "exp2": EXP2.read_text(), "random": RANDOM,
             "small": SMALL_SCENARIO, **{k: v for k, v in ROUTES.items() if v is not None}}
    kw = {"goal": {"speed_mps": 1.0}, "creep": {"speed_auto": SpeedAuto()},
          "steady": {"speed_mps": 0.7}, "paper": {}, "ramp": {}, "random": {},
          "floor": {"speed_mps": 1.0}}[kind]
    n = {"goal": 10, "creep": 13, "steady": 6, "paper": 6, "ramp": 10, "random": 20,
         "floor": 6}[kind]
    with tempfile.TemporaryDirectory(prefix="vtr-bench-") as tmp:
        scen, m = Path(tmp) / "s.toml", Path(tmp) / "m"
        text = texts[route]
        scen.write_text(text if seed is None else with_seed(text, seed))
        teach(TeachConfig(map_dir=m, scenario_path=scen))
        runs, extra = [], []
        for t in range(1, n + 1):
            runs.append(repeat(RepeatConfig(map_dir=m, scenario_path=scen, trial=t,
                                            localization="truth", law=law, **kw)))
            if kind == "random":
                extra.append(math.degrees(float(np.sqrt(np.mean(
                    read_memory(load_map(m), t).omega_ff_radps ** 2)))))
        if kind == "floor":
            extra = _same_memory_again(scen, load_map(m), n, law)
    return job, [(r.speed_mps, r.interventions, r.max_lateral_error_after_ic_m,
                  r.max_heading_error_after_ic_deg, r.convergence_spectral_radius)
                 for r in runs], extra


FLOOR_DRIVES = 20  # how often the floor run drives one memory again


def _same_memory_again(scen: Path, vmap, trial: int, law: str) -> list:
    """The memory after ``trial`` driven ``FLOOR_DRIVES`` more times at 1.0 m/s, as trials of
    their own (their own start offset and noise; nothing learned, nothing stored): what does
    not repeat from trial to trial. Returns the past-blend maxima, the largest standard
    deviation over the drives of one vertex's worst lateral error, and that vertex's
    distance (m)."""
    import dataclasses

    from vtr_cli.sim.drive import drive_repeat
    from vtr_cli.store.trials import read_memory

    sc = load_scenario(scen)
    ilc = dataclasses.replace(sc.ilc, law=law)
    mem = read_memory(vmap, trial)
    n, maxima = len(vmap.vertices), []
    worst = np.full((FLOOR_DRIVES, n), np.nan)
    for k in range(FLOOR_DRIVES):
        steps = drive_repeat(sc, vmap.vertices, 100 + k, 1.0, mem.omega_ff_radps,
                             sc.controller, ilc, ff_speed_mps=mem.speed_mps,
                             understeer_s2pm2=sc.robot.understeer).steps
        vertex = steps["vertex"].to_numpy()
        lat = np.abs(steps["lateral_error_m"].to_numpy(dtype=float))
        past = vertex >= ilc.k_ic
        maxima.append(float(np.nanmax(lat[past])))
        np.fmax.at(worst[k], vertex[past], lat[past])
    every = np.flatnonzero(np.isfinite(worst).all(axis=0))  # vertices every drive measured
    spread = np.full(n, -1.0)
    spread[every] = worst[:, every].std(axis=0)
    v = int(np.argmax(spread))
    return [maxima, float(spread[v]), float(vmap.vertices.distance_m[v])]


def bench_learning() -> None:
    """Issue 14's figures, from runs (truth localization; the README quotes this block): the
    goal at 1.0 m/s from a cold start and ``--speed auto``'s creep held at 1.0 m/s, per law,
    route and seed; experiment 1 (6 trials at 0.35 m/s), a steady 0.7 m/s on experiment 2's
    route and experiment 2's speed ramp per law; norm-optimal on a random disturbance; the
    ``vtr ilc tune`` sweeps."""
    import itertools
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from vtr_cli.commands.ilc_tune import TuneConfig, _single_threaded_children, tune

    laws = ("p", "q-filtered", "norm-optimal")
    routes = ("exp2", "unseen-winding", "unseen-heavy")
    seeds = (None, 21, 37)
    jobs = [(k, law, r, s) for k in ("goal", "creep")
            for law, r, s in itertools.product(laws, routes, seeds)]
    jobs += [("paper", law, "exp1", None) for law in laws]
    jobs += [("steady", law, "exp2", None) for law in laws]
    jobs += [("ramp", law, "exp2", None) for law in laws]
    jobs += [("random", "norm-optimal", "random", None)]
    jobs += [("floor", "norm-optimal", "unseen-winding", 21)]
    t0 = time.perf_counter()
    with _single_threaded_children(), ProcessPoolExecutor(
            mp_context=multiprocessing.get_context("spawn")) as pool:
        got = {job: (runs, extra) for job, runs, extra in pool.map(_learning_job, jobs)}
    print(f"learning (truth localization; {len(jobs)} runs, "
          f"{time.perf_counter() - t0:.0f} s on {os.cpu_count()} cores)")
    seed_name = "sample seed / 21 / 37"
    print(f"  10 trials at 1.0 m/s from trial 1: worst past-blend max lateral error in trials "
          f"6-10 ({seed_name}); interventions in trial 1; last trial with one")
    for law, r in itertools.product(laws, routes):
        runs = [got["goal", law, r, s][0] for s in seeds]
        worst = " / ".join(f"{max(x[2] for x in rs[5:]):.3f}" for rs in runs)
        first = "/".join(str(rs[0][1]) for rs in runs)
        last = "/".join(str(max((i + 1 for i, x in enumerate(rs) if x[1]), default=0))
                        for rs in runs)
        print(f"    {law:12s} {r:14s} {worst} m (interventions {first}, last in trial {last})")
    print("  --speed auto held at 1.0 m/s for 6 trials: mean past-blend max of the last three "
          f"over the first three, and its range over the six ({seed_name})")
    for law, r in itertools.product(laws, routes):
        parts = []
        for s in seeds:
            rs = got["creep", law, r, s][0]
            first = next((i for i, x in enumerate(rs) if x[0] == 1.0), None)
            held = rs[first:first + 6] if first is not None else []
            if len(held) < 6 or any(x[0] != 1.0 for x in held):
                parts.append("not held at 1.0 m/s")
                continue
            e = [x[2] for x in held]
            parts.append(f"{sum(e[3:]) / sum(e[:3]):.2f}x ({min(e):.3f}-{max(e):.3f} m)")
        print(f"    {law:12s} {r:14s} " + " / ".join(parts))
    def per_law(title: str, kind: str, route: str, line) -> None:
        print(title)
        for law in laws:
            print(f"    {law:12s} " + line(got[kind, law, route, None][0]))

    per_law("  experiment 1, 6 trials at 0.35 m/s: past-blend max lateral trial 1 -> 2 -> 6 "
            "(heading 1 -> 6), last update's spectral radius", "paper", "exp1",
            lambda rs: f"{rs[0][2]:.3f} -> {rs[1][2]:.3f} -> {rs[5][2]:.3f} m "
                       f"({rs[0][2] / rs[5][2]:.1f}x; heading {rs[0][3]:.1f} -> "
                       f"{rs[5][3]:.1f} deg), radius {rs[5][4]:.3f}")
    per_law("  experiment 2's route at a steady 0.7 m/s, 6 trials: past-blend max lateral 1 -> 6",
            "steady", "exp2",
            lambda rs: f"{rs[0][2]:.3f} -> {rs[5][2]:.3f} m ({rs[0][2] / rs[5][2]:.1f}x)")
    per_law("  experiment 2 with its speed ramp (0.35 -> 1.0 m/s over 10 trials): past-blend max "
            "lateral at trial 6 and trial 10, their speeds", "ramp", "exp2",
            lambda rs: f"{rs[5][2]:.3f} m at {rs[5][0]:.2f} m/s, {rs[9][2]:.3f} m at "
                       f"{rs[9][0]:.2f} m/s (interventions after trial 5: "
                       f"{sum(x[1] for x in rs[5:])})")
    ff = got["random", "norm-optimal", "random", None][1]
    print(f"  a random (non-repeating) side-slope, norm-optimal, 20 trials: feedforward "
          f"{min(ff):.1f}-{max(ff):.1f} deg/s RMS (trials 1-5 {np.mean(ff[:5]):.1f}, 16-20 "
          f"{np.mean(ff[-5:]):.1f})")
    maxima, spread, at_m = got["floor", "norm-optimal", "unseen-winding", 21][1]
    print(f"  what does not repeat: norm-optimal's memory after 6 trials (winding, seed 21) "
          f"driven {FLOOR_DRIVES} more times at 1.0 m/s: past-blend max {min(maxima):.3f}-"
          f"{max(maxima):.3f} m (median {np.median(maxima):.3f}); the vertex that varies most "
          f"({at_m:.1f} m): {spread:.3f} m standard deviation of its worst lateral error")
    print("  vtr ilc tune (27 candidates x 6 trials, both cores): best settings, their "
          "lateral / heading reduction past the blend, radius, wall time")
    for name in ("exp1-side-slope.toml", "exp2-valley-speed.toml"):
        for law in ("p", "norm-optimal"):
            t0 = time.perf_counter()
            res = tune(TuneConfig(ROOT / "sample_data" / name, law, trials=6))
            secs = time.perf_counter() - t0
            best = res.rows[0]
            gains = ", ".join(f"{k} {v:g}" for k, v in res.best.items() if k != "law")
            print(f"    {name[:4]} {law:12s} {gains} ({best['lateral_reduction']:.1f}x, "
                  f"{best['heading_reduction']:.1f}x, radius {best['spectral_radius']:.3f}); "
                  f"{secs:.0f} s")


def _experiments_job(job: tuple) -> tuple:
    """One run of ``bench_experiments`` in its own process (truth localization): teach, then
    ``n`` trials, in a temporary folder; ``job`` is (route, seed, extra [ilc] lines, n, ilc,
    speed_mps, law); route "log" is experiment 1 driven on the map taught from the sample teach
    log (1 Hz frames). Per trial: speed, interventions, max / RMS lateral, max / RMS heading, max
    lateral past the IC blend, the update's spectral radius, the memory's feedforward RMS
    (deg/s)."""
    import logging
    import tempfile

    sys.path.insert(0, str(ROOT))  # the routes are the tests' (one definition)
    from tests.helpers.paths import EXP1, EXP2
    from tests.helpers.scenarios import RANDOM, SMALL_SCENARIO, with_seed
    from vtr_cli.commands.repeat import RepeatConfig, repeat
    from vtr_cli.commands.teach import TeachConfig, teach
    from vtr_cli.store.mapstore import load_map
    from vtr_cli.store.trials import read_memory

    logging.getLogger("vtr_cli").setLevel(logging.ERROR)
    route, seed, ilc_lines, n, ilc, speed, law = job
    text = {"exp1": EXP1.read_text(), "exp2": EXP2.read_text(), "random": RANDOM,
            "small": SMALL_SCENARIO, "log": EXP1.read_text()}[route]
    text = text if seed is None else with_seed(text, seed)
    with tempfile.TemporaryDirectory(prefix="vtr-bench-") as tmp:
        scen, m = Path(tmp) / "s.toml", Path(tmp) / "m"
        scen.write_text(text + (f"\n[ilc]\n{ilc_lines}\n" if ilc_lines else ""))
        if route == "log":
            teach(TeachConfig(map_dir=m, log=ROOT / "sample_data" / "exp1-teach.mcap"))
        else:
            teach(TeachConfig(map_dir=m, scenario_path=scen))
        rows = []
        for t in range(1, n + 1):
            r = repeat(RepeatConfig(map_dir=m, scenario_path=scen, trial=t, ilc=ilc,
                                    speed_mps=speed, localization="truth", law=law))
            ff = (math.degrees(float(np.sqrt(np.mean(
                read_memory(load_map(m), t).omega_ff_radps ** 2)))) if ilc else math.nan)
            rows.append((r.speed_mps, r.interventions, r.max_lateral_error_m,
                         r.rms_lateral_error_m, r.max_heading_error_deg, r.rms_heading_error_deg,
                         r.max_lateral_error_after_ic_m, r.convergence_spectral_radius, ff))
    return job, rows


EXP1_SEEDS = (1, 2, 3, 11, 12, 13, 14, 15)  # experiment 1's other seeds
EXP2_SEEDS = (1, 2, 3, 11, 12, 13)  # experiment 2's other seeds
LONG_TRIALS = 40  # the long run of the paper's law on experiment 1


def bench_experiments() -> None:
    """The paper's two experiments on the sample scenarios (truth localization; the README's
    section on them quotes this block): experiment 1's 6 trials and experiment 2's speed ramp
    against a run without ILC, on the sample seed and others; and the safe-learning runs: the
    paper's gains held for 40 trials, gamma_u = 0.9, greedy gains on the tests' small route,
    a random (non-repeating) disturbance with gamma_u = 1 and 0.5, and each law for 40 trials on
    the map taught from the sample teach log."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from vtr_cli.commands.ilc_tune import _single_threaded_children

    exp1 = [("exp1", s, "", 6, True, None, None) for s in (None, *EXP1_SEEDS)]
    exp2 = [("exp2", s, "", 10, True, None, None) for s in (None, *EXP2_SEEDS)]
    bare = [("exp2", s, "", 1, False, 1.0, None) for s in (None, *EXP2_SEEDS)]
    long = ("exp1", None, "", LONG_TRIALS, True, None, None)
    forget = ("exp1", None, "gamma_u = 0.9", 6, True, None, None)
    greedy = ("small", None, "gamma_l = 2.5\ngamma_h = 5.0", 3, True, None, None)
    rand = [("random", None, f"gamma_u = {gu}", 20, True, None, None) for gu in (1.0, 0.5)]
    logmap = [("log", None, "", LONG_TRIALS, True, None, law)
              for law in ("p", "q-filtered", "norm-optimal")]
    jobs = [*logmap, long, *exp1, *exp2, *bare, forget, greedy, *rand]  # the longest first
    t0 = time.perf_counter()
    with _single_threaded_children(), ProcessPoolExecutor(
            mp_context=multiprocessing.get_context("spawn")) as pool:
        got = dict(pool.map(_experiments_job, jobs))

    def radius(rs: list) -> str:
        """The range of a run's spectral radii (NaN where no update was checked)."""
        r = [x[7] for x in rs]
        return f"{np.nanmin(r):.3f}-{np.nanmax(r):.3f}"

    print(f"the paper's two experiments (truth localization; {len(jobs)} runs, "
          f"{time.perf_counter() - t0:.0f} s on {os.cpu_count()} cores)")
    print("  experiment 1 (exp1-side-slope.toml, sample seed), 6 trials at 0.35 m/s, gamma_u = 1")
    print("  | trial | max lateral [m] | RMS lateral [m] | max heading [deg] | "
          "RMS heading [deg] | max lateral past the IC blend [m] | interventions |")
    print("  |---|---|---|---|---|---|---|")
    rs = got[exp1[0]]
    for t, x in enumerate(rs, 1):
        print(f"  | {t} | {x[2]:.3f} | {x[3]:.3f} | {x[4]:.1f} | {x[5]:.2f} | {x[6]:.3f} | "
              f"{x[1]} |")
    print(f"  trial 1 -> 6: max lateral {rs[0][2] / rs[5][2]:.1f}x, max heading "
          f"{rs[0][4] / rs[5][4]:.1f}x, past the IC blend {rs[0][6] / rs[5][6]:.1f}x lower; "
          f"spectral radius {radius(rs)}")
    lat = [got[j][0][2] / got[j][5][2] for j in exp1[1:]]
    head = [got[j][0][4] / got[j][5][4] for j in exp1[1:]]
    print(f"  seeds {', '.join(map(str, EXP1_SEEDS))}: trial 1 -> 6 max lateral "
          f"{min(lat):.1f}-{max(lat):.1f}x, max heading {min(head):.1f}-{max(head):.1f}x lower; "
          f"interventions {sum(x[1] for j in exp1 for x in got[j])}")
    print("  experiment 2 (exp2-valley-speed.toml, sample seed), speed 0.35 -> 1.0 m/s over 10 "
          "trials, against a fresh map without ILC at 1.0 m/s")
    print("  | | speed [m/s] | max lateral [m] | max heading [deg] | interventions |")
    print("  |---|---|---|---|---|")
    rs, b = got[exp2[0]], got[bare[0]][0]
    for name, x in (("trial 1", rs[0]), ("trial 10 (learned)", rs[9]), ("no ILC, fresh map", b)):
        print(f"  | {name} | {x[0]:.2f} | {x[2]:.3f} | {x[4]:.1f} | {x[1]} |")
    print(f"  at 1.0 m/s, learned against no ILC: max lateral {b[2] / rs[9][2]:.1f}x, max "
          f"heading {b[4] / rs[9][4]:.1f}x lower; interventions in the 10 trials "
          f"{sum(x[1] for x in rs)}")
    lat = [got[n][0][2] / got[j][9][2] for j, n in zip(exp2[1:], bare[1:], strict=True)]
    head = [got[n][0][4] / got[j][9][4] for j, n in zip(exp2[1:], bare[1:], strict=True)]
    print(f"  seeds {', '.join(map(str, EXP2_SEEDS))}: max lateral {min(lat):.1f}-"
          f"{max(lat):.1f}x, max heading {min(head):.1f}-{max(head):.1f}x lower; interventions "
          f"learned {sum(x[1] for j in exp2[1:] for x in got[j])}, without ILC "
          f"{'/'.join(str(got[n][0][1]) for n in bare[1:])}")
    print("  safe learning: spectral radius of the update, past-blend max lateral")

    def long_run(title: str, rs: list) -> None:
        marks = ", ".join(f"{t} {rs[t - 1][6]:.3f}" for t in (1, 4, 8, 12, 16, 20, 30, LONG_TRIALS))
        late = next((t for t, x in enumerate(rs, 1) if x[1]), None)
        print(f"    {title}, {LONG_TRIALS} trials: radius {radius(rs)}; "
              f"trial {marks} m; first intervention "
              f"{'none' if late is None else f'in trial {late}'}")

    long_run("experiment 1, the paper's law", got[long])
    for j in logmap:
        long_run(f"experiment 1 on the sample teach log's map (1 Hz), {j[6]}", got[j])
    rs = got[forget]
    print(f"    experiment 1, gamma_u = 0.9, 6 trials: radius {radius(rs)}; "
          f"past-blend max {rs[0][6]:.3f} -> {rs[5][6]:.3f} m")
    rs = got[greedy]
    print(f"    the tests' 9 m route (SMALL_SCENARIO), gamma_l = 2.5, gamma_h = 5, 3 trials: "
          f"radius {' / '.join(f'{x[7]:.2f}' for x in rs)}; past-blend max "
          f"{' -> '.join(f'{x[6]:.2f}' for x in rs)} m; interventions "
          f"{'/'.join(str(x[1]) for x in rs)}")
    for j in rand:
        ff = [x[8] for x in got[j]]
        print(f"    a random side-slope (drawn anew each trial), {j[2]}, 20 trials: feedforward "
              f"{ff[0]:.1f} deg/s RMS after trial 1, {min(ff):.1f}-{max(ff):.1f} over all, "
              f"trials 16-20 {np.mean(ff[-5:]):.1f}; RMS lateral at most "
              f"{max(x[3] for x in got[j]):.3f} m")


def bench_nearest() -> None:
    print("nearest-vertex windowed search, per call (robot moving 0.035 m per call)")
    for n in (250, 25_000, 250_000):
        s = np.arange(n) * 0.2
        tracker = NearestVertexTracker(s, 0.1 * np.sin(s / 5.0))
        xs = np.arange(0.0, min(s[-1], 2000.0), 0.035)
        calls = xs.size
        t0 = time.perf_counter()
        for x in xs:
            tracker.update(x, 0.05)
        secs = time.perf_counter() - t0
        print(f"  {n:7d} vertices: {secs / calls * 1e6:6.2f} us/call")


def bench_camera() -> None:
    from vtr_cli.sim.camera import Lighting
    from vtr_cli.sim.sun import sun_at

    print("simulator stereo camera, 640x480 pair (ground, detail, boxes, walls, background; "
          "shading, shadows, auto-exposure)")
    sc = load_scenario(ROOT / "sample_data" / "exp1-side-slope.toml")
    route = build_route(sc.segments)
    t0 = time.perf_counter()
    world = World(route, sc.world)
    world_s = time.perf_counter() - t0
    # 3.95 h: just after sunrise (3.93 h), 100 m shadows blurred over hundreds of ground pixels
    for hour in (12.0, 19.0, 3.95):
        t0 = time.perf_counter()
        light = Lighting(world, sun_at(sc.light.latitude_deg, sc.light.day_of_year, hour))
        light_s = time.perf_counter() - t0
        cam = StereoCamera(world, sc.camera, light)
        rng = np.random.default_rng(0)
        idx = range(0, route.x_m.size, 8)
        times = []
        for i in idx:
            t0 = time.perf_counter()
            cam.render_pair(route.x_m[i], route.y_m[i], route.yaw_rad[i], rng, 1.05, 2.0)
            times.append(time.perf_counter() - t0)
        times.sort()
        hh, mm = divmod(round(hour * 60), 60)
        print(f"  {hh:02d}:{mm:02d} median {1e3 * times[len(times) // 2]:.1f} ms, 95th percentile "
              f"{1e3 * times[int(0.95 * len(times))]:.1f} ms per pair over {len(times)} poses "
              f"(world built once in {world_s:.2f} s, the pass's light in {light_s:.2f} s)")


# the packages a command may take long to import: each only where the command needs it
HEAVY_PACKAGES = ("cv2", "matplotlib", "numba", "scipy", "rosbags", "mcap", "pandas")


def _command_start(args: list[str], runs: int = 5) -> tuple[float, float, list[str]]:
    """(median wall s, median CPU s of the process, heavy packages it imported) of ``vtr ARGS``
    run as a user runs it (``python -m vtr_cli``), its output thrown away."""
    import re
    import resource
    import subprocess

    walls, cpus = [], []
    for _ in range(runs):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "vtr_cli", *args], capture_output=True,
                       env=os.environ | {"MPLBACKEND": "Agg"}, check=False)
        walls.append(time.perf_counter() - t0)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
    err = subprocess.run([sys.executable, "-X", "importtime", "-m", "vtr_cli", *args],
                         capture_output=True, text=True, env=os.environ | {"MPLBACKEND": "Agg"},
                         check=False).stderr
    names = set(re.findall(r"^import time:\s+\d+ \|\s+\d+ \| {1,}(\w+)$", err, re.M))
    return float(np.median(walls)), float(np.median(cpus)), [h for h in HEAVY_PACKAGES
                                                             if h in names]


def bench_startup() -> None:
    """What a command costs before it does its work: ``vtr --help``, ``vtr info --map`` and
    ``vtr report`` on a map taught from the sample log with one trial, whole processes."""
    import tempfile

    from vtr_cli.commands.repeat import RepeatConfig, repeat
    from vtr_cli.commands.teach import TeachConfig, teach

    print("command start-up (whole process, median of 5; heavy packages each one imports)")
    with tempfile.TemporaryDirectory(prefix="vtr-bench-") as tmp:
        m = Path(tmp) / "m"
        teach(TeachConfig(map_dir=m, log=ROOT / "sample_data" / "exp1-teach.mcap"))
        repeat(RepeatConfig(map_dir=m, trial=1, log=ROOT / "sample_data" / "exp1-repeat.mcap"))
        for name, args in (("vtr --help", ["--help"]),
                           ("vtr info --map MAP", ["info", "--map", str(m)]),
                           ("vtr report --map MAP", ["report", "--map", str(m), "--out",
                                                     str(Path(tmp) / "r"), "--force"])):
            wall, cpu, heavy = _command_start(args)
            print(f"  {name:22s} {wall:5.2f} s wall, {cpu:5.2f} s CPU; imports "
                  f"{', '.join(heavy) or 'none of ' + ', '.join(HEAVY_PACKAGES)}")


def bench_log_read() -> None:
    log_path = ROOT / "sample_data" / "exp1-teach.mcap"
    if not log_path.exists():
        print("log reading: sample_data/exp1-teach.mcap missing (make samples)")
        return
    log = Log(log_path)
    topics = detect_stereo(log)
    stream = StereoStream(log, topics, resolve_calibration(log, topics))
    t0 = time.perf_counter()
    n = sum(1 for _ in stream)
    secs = time.perf_counter() - t0
    print(f"log reading (sample teach log, JPEG, decode + pair): {n / secs:.0f} pairs/s")


def bench_bag_read() -> None:
    """Reading speed of each log format vtr reads, on one log written in each (issue 13: a db3
    or ROS 1 bag within 20 % of MCAP): a first read, and a later pass of the same run, which
    reads what a ROS 1 bag's compressed chunks were decompressed to in the first."""
    import tempfile

    from vtr_cli.commands.convert import ConvertConfig, convert
    from vtr_cli.logs.bags import SCRATCH

    sys.path.insert(0, str(ROOT))  # the bags are written by rosbags, as the tests write them
    from tests.helpers.bags import FORMATS, write_format

    kitti = ROOT.parent / "shared" / "data" / "kitti-straight"
    if not kitti.is_dir():
        print("log formats: KITTI data missing (see the README for where to download it)")
        return
    print("reading one log in each format (KITTI, 51 raw 1226x370 pairs; best of 3)")
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(convert(ConvertConfig("kitti", kitti, Path(tmp) / "kitti.mcap")).log)
        ref = None
        for fmt in FORMATS:
            path = write_format(src, fmt, Path(tmp))
            log = open_log(path)
            topics = detect_stereo(log)
            cal = resolve_calibration(log, topics)
            def read(log=log, t=topics):
                return sum(1 for _ in log.messages([t.left, t.right]))

            read_s = best_of(lambda f=read: (SCRATCH.clear(), f()), 3)  # nothing kept yet
            again_s = best_of(read, 3)
            pair_s = best_of(lambda log=log, t=topics, c=cal: (SCRATCH.clear(), sum(
                1 for _ in StereoStream(log, t, c))), 3)
            n = sum(t.count for t in log.topics() if t.name in (topics.left, topics.right))
            mb = sum(f.stat().st_size for f in log.files) / 2**20
            ref = ref or (read_s, pair_s)
            print(f"  {fmt:17s} {log.storage:7s} {mb:5.1f} MB: {n / read_s:5.0f} images/s read "
                  f"({n / again_s:5.0f} in a later pass), {n / 2 / pair_s:5.0f} pairs/s decoded "
                  f"+ paired ({ref[1] / pair_s:4.2f}x MCAP's speed)")


TEACH_RUNS = 3  # teaches of each log in bench_teach (each followed by a floor pass), the median
FLOOR_FEATURES = 1000  # the floor: OpenCV's ORB at its defaults with this many features an image


def orb_floor(log: Log) -> tuple[float, float]:
    """The single-core floor teach is measured against: cv2.ORB (FLOOR_FEATURES, its default
    pyramid) detecting and describing the left and the right image of every pair of ``log``,
    on one thread (OpenCV's own threads off). Returns (pairs per wall-clock second, CPU
    seconds a pair), decoding not counted: what one core gives for the features alone."""
    import cv2

    topics = detect_stereo(log)
    cal = resolve_calibration(log, topics)
    orb = cv2.ORB_create(FLOOR_FEATURES)
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    wall = cpu = 0.0
    n = 0
    try:
        for f in StereoStream(log, topics, cal):
            t0, c0 = time.perf_counter(), time.process_time()
            orb.detectAndCompute(f.left, None)
            orb.detectAndCompute(f.right, None)
            wall += time.perf_counter() - t0
            cpu += time.process_time() - c0
            n += 1
    finally:
        cv2.setNumThreads(threads)
    return n / wall, cpu / n


def bench_teach() -> None:
    """Teach throughput against the single-core cv2.ORB floor measured in the same run (a
    teach, then a floor pass, TEACH_RUNS times: load from other processes falls on both), and
    where a frame's time goes (read + decode, each feature stage, tracking)."""
    import tempfile

    from vtr_cli.commands.convert import ConvertConfig, convert
    from vtr_cli.commands.teach import TeachConfig, teach
    from vtr_cli.vision.features import StereoFeatures
    from vtr_cli.vision.vo import StereoVO

    print("teach from a stereo log (ORB, stereo matching, PnP + RANSAC, keyframe map) against "
          f"the floor: cv2.ORB ({FLOOR_FEATURES} features, left + right) on one core")
    with tempfile.TemporaryDirectory() as tmp:
        from vtr_cli.commands.record import RecordConfig, record

        sim_log = Path(tmp) / "exp1-10hz.mcap"
        record(RecordConfig(ROOT / "sample_data" / "exp1-side-slope.toml", sim_log))
        logs = [("sample teach log, 640x480 JPEG", ROOT / "sample_data" / "exp1-teach.mcap", 1.0),
                ("experiment 1 recorded at 10 Hz, 640x480 raw", sim_log, 10.0)]
        kitti = ROOT.parent / "shared" / "data" / "kitti-straight"
        if kitti.is_dir():
            convert(ConvertConfig("kitti", kitti, Path(tmp) / "kitti.mcap"))
            logs.append(("KITTI, 1226x370 raw", Path(tmp) / "kitti.mcap", 10.0))
        # the feature front end's first use in a process (imports, OpenCV's first calls) is
        # a one-off, not a pair's cost: paid here, on the sample log's first pair, and shown
        log = open_log(logs[0][1])
        topics = detect_stereo(log)
        cal = resolve_calibration(log, topics)
        first = next(iter(StereoStream(log, topics, cal)))
        t0, cpu0 = time.perf_counter(), time.process_time()
        StereoFeatures(cal, parallel=False)(first.left, first.right)
        print(f"  the feature front end's first use in a process: "
              f"{time.perf_counter() - t0:.2f} s ({time.process_time() - cpu0:.2f} s CPU)")
        for name, path, rate in logs:
            if not path.exists():
                continue
            log = open_log(path)  # first: the readers' imports are not the teach's CPU
            # TEACH_RUNS teaches of the log, each followed by a floor pass, the medians shown
            # with the ranges: one run's rate (even its CPU a pair) varies by 10-30 % on this
            # virtual machine, quiet or not. CPU: every thread's (the feature workers,
            # OpenCV's and the tracking): on a shared machine the wall-clock rate falls with
            # the load, the CPU a pair does not
            runs, floors = [], []
            for k in range(TEACH_RUNS):
                cpu0 = time.process_time()
                res = teach(TeachConfig(map_dir=Path(tmp) / f"map-{path.stem}-{k}", log=path))
                runs.append((res.frames_per_s, (time.process_time() - cpu0) / res.frames))
                floors.append(orb_floor(log))
            rates = sorted(r for r, _ in runs)
            rate_s = float(np.median(rates))
            teach_cpu = float(np.median([c for _, c in runs]))
            floor_rates = sorted(r for r, _ in floors)
            floor_s = float(np.median(floor_rates))
            floor_cpu = float(np.median([c for _, c in floors]))
            ratio = float(np.median([r / f for (r, _), (f, _) in zip(runs, floors, strict=True)]))
            topics = detect_stereo(log)
            cal = resolve_calibration(log, topics)
            # each stage's CPU time around its own call in one pass, one frame after another,
            # on one thread (not as a difference of two runs: teach's feature threads overlap
            # its tracking); the features' stages by StereoFeatures' own timer. The pairs are
            # read as they are used: a 10 Hz log's pairs do not all fit in memory at once.
            vo = StereoVO(cal)
            feats = StereoFeatures(cal, parallel=False, timed=True)
            read_s = feat_s = track_s = 0.0
            counts = []
            frames = iter(StereoStream(log, topics, cal))
            while True:
                t0 = time.process_time()
                f = next(frames, None)
                t1 = time.process_time()
                if f is None:
                    break
                pts = feats(f.left, f.right)
                t2 = time.process_time()
                r = vo.track(pts)
                t3 = time.process_time()
                if r.tracked:  # as teach does at a vertex (every frame here: an upper bound)
                    vo.set_reference(r.points, r.T_world_cam)
                read_s, feat_s, track_s = read_s + t1 - t0, feat_s + t2 - t1, track_s + t3 - t2
                counts.append(len(pts))
            n = len(counts)
            stages = ", ".join(f"{k} {1e3 * v / n:.1f}" for k, v in feats.stage_s.items())
            print(f"  {name}: {rate_s:5.1f} pairs/s (median of {TEACH_RUNS} teaches, "
                  f"{rates[0]:.1f}-{rates[-1]:.1f}; {rate_s / rate:4.1f}x "
                  f"real time at {rate:g} Hz) against the floor's {floor_s:5.1f} "
                  f"({floor_rates[0]:.1f}-{floor_rates[-1]:.1f}): {ratio:.2f}x the floor "
                  f"(median of the runs' ratios); CPU a pair: teach {1e3 * teach_cpu:.1f} ms "
                  f"(all threads; {teach_cpu * rate_s:.2f} cores busy), floor "
                  f"{1e3 * floor_cpu:.1f} ms; per pair, one thread, CPU: read+decode "
                  f"{1e3 * read_s / n:.1f} ms, features+stereo {1e3 * feat_s / n:.1f} ms "
                  f"({stages}), tracking {1e3 * track_s / n:.1f} ms, "
                  f"{np.mean(counts):.0f} stereo points")


def bench_real_sequences() -> None:
    """Teach on each real KITTI sequence of ../shared/data: the taught path against poses.txt."""
    import math
    import tempfile

    from vtr_cli.commands.convert import ConvertConfig, convert
    from vtr_cli.commands.export_path import ExportConfig, export_path
    from vtr_cli.commands.teach import TeachConfig, teach

    data = ROOT.parent / "shared" / "data"
    names = [n for n in ("kitti-straight", "kitti-05-turn") if (data / n).is_dir()]
    if not names:
        print("real sequences: ../shared/data absent")
        return
    print("teach on real sequences (end drift and heading against poses.txt; the disparity "
          "offset the VO estimated)")
    print("  | sequence | frames | distance | end drift | heading error | VO failures | "
          "disparity offset | pairs/s |")
    print("  |---|---|---|---|---|---|---|---|")
    for name in names:
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            convert(ConvertConfig("kitti", data / name, tmp / "k.mcap"))
            res = teach(TeachConfig(map_dir=tmp / "m", log=tmp / "k.mcap"))
            export_path(ExportConfig(tmp / "m", "kitti", "camera", tmp / "est.txt"))
            est = np.loadtxt(tmp / "est.txt").reshape(-1, 3, 4)
        gt = np.loadtxt(data / name / "poses.txt").reshape(-1, 3, 4)
        dist = float(np.sum(np.linalg.norm(np.diff(gt[:, :, 3], axis=0), axis=1)))
        drift = np.linalg.norm(est[-1, :, 3] - gt[-1, :, 3]) / dist
        yaw = math.degrees(math.atan2(est[-1, 0, 2], est[-1, 2, 2])
                           - math.atan2(gt[-1, 0, 2], gt[-1, 2, 2]))
        print(f"  | {name} | {res.frames} | {dist:.1f} m | {100 * drift:.2f} % | "
              f"{abs(yaw):.2f} deg | {res.vo_failures} | {res.disparity_offset_px:+.2f} px | "
              f"{res.frames_per_s:.0f} |")


def _zncc_disparity(left, right, pl, d0, half=5, span=2.0, step=0.025):
    """Disparity at each left point by ZNCC of an 11x11 patch over a 0.025 px grid (bicubic),
    no parabola: an estimate free of the refinement's pixel locking."""
    import cv2

    g = np.arange(-half, half + 1, dtype=np.float32)
    gx, gy = np.meshgrid(g, g)
    lx = (pl[:, 0, None] + gx.ravel()[None]).astype(np.float32)
    ly = (pl[:, 1, None] + gy.ravel()[None]).astype(np.float32)

    def unit(img, x):
        p = cv2.remap(img, x, ly, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)
        p = p.astype(np.float32) - p.mean(axis=1, keepdims=True)
        return p / (np.linalg.norm(p, axis=1, keepdims=True) + 1e-9)

    L = unit(left, lx)
    best, disp = np.full(len(pl), -2.0), np.zeros(len(pl))
    for o in np.arange(-span, span + 1e-9, step):
        score = (L * unit(right, (lx - (d0 + o)[:, None]).astype(np.float32))).sum(axis=1)
        up = score > best
        best[up], disp[up] = score[up], (d0 + o)[up]
    return disp, best


def _offset_fit(frames, cal, gt) -> tuple[float, float, float]:
    """The stereo disparity offset (px; true = measured + offset) the images alone give, with
    no vtr code and poses.txt unused: Shi-Tomasi corners, KLT disparity and KLT tracks to the
    next frame (0.1 px forward-backward), each step's pose by PnP; the offset minimizing the
    tracks' reprojection error over all steps (profile over a 0.05 px grid, parabola). Also
    the median per-step translation over poses.txt's at offset 0 and at the fitted one."""
    import cv2

    K = np.array([[cal.fx_px, 0, cal.cx_px], [0, cal.fy_px, cal.cy_px], [0, 0, 1.0]])
    fb = cal.fx_px * cal.baseline_m
    lk = dict(winSize=(15, 15), maxLevel=3,
              criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 0.003))

    def klt(a, b, p, guess=None):
        flags = 0 if guess is None else cv2.OPTFLOW_USE_INITIAL_FLOW
        q, s1, _ = cv2.calcOpticalFlowPyrLK(a, b, p, None if guess is None else guess.copy(),
                                            flags=flags, **lk)
        back, s2, _ = cv2.calcOpticalFlowPyrLK(b, a, q, None, **lk)
        return q, (s1.ravel() > 0) & (s2.ravel() > 0) & (np.linalg.norm(back - p, axis=1) < 0.1)

    def landmarks(p, d):
        z = fb / d
        return np.column_stack([(p[:, 0] - cal.cx_px) * z / cal.fx_px,
                                (p[:, 1] - cal.cy_px) * z / cal.fy_px, z])

    rv, tv, steps = np.zeros((3, 1)), np.zeros((3, 1)), []
    for i in range(len(frames) - 1):
        (left, right), nxt = frames[i], frames[i + 1][0]
        p = cv2.goodFeaturesToTrack(left, 4000, 0.003, 6, blockSize=5).reshape(-1, 2)
        pr, ok = klt(left, right, p)
        d = p[:, 0] - pr[:, 0]
        ok &= (np.abs(pr[:, 1] - p[:, 1]) < 0.5) & (d > 3)
        p, d = p[ok], d[ok]
        X = landmarks(p, d)
        guess = cv2.projectPoints(X, rv, tv, K, None)[0].reshape(-1, 2).astype(np.float32)
        q, ok = klt(left, nxt, p, guess)
        p, d, q, X = p[ok], d[ok], q[ok], X[ok]
        _, rv, tv, inl = cv2.solvePnPRansac(X, q, K, None, rv.copy(), tv.copy(),
                                            useExtrinsicGuess=i > 0, iterationsCount=300,
                                            reprojectionError=1.0, confidence=0.999)
        inl = inl.ravel()
        rv, tv = cv2.solvePnPRefineLM(X[inl], q[inl], K, None, rv, tv)
        steps.append((p[inl], d[inl], q[inl], rv.copy(), tv.copy()))

    def cost(offset):
        sq, n, lengths = 0.0, 0, []
        for p, d, q, r0, t0 in steps:
            X = landmarks(p, d + offset)
            r, t = cv2.solvePnPRefineLM(X, q, K, None, r0.copy(), t0.copy())
            sq += float(np.sum((cv2.projectPoints(X, r, t, K, None)[0].reshape(-1, 2) - q) ** 2))
            n += len(q)
            lengths.append(np.linalg.norm(cv2.Rodrigues(r)[0].T @ t.ravel()))
        return sq / n, np.array(lengths)

    grid = np.arange(-1.0, 1.0 + 1e-9, 0.05)
    c = np.array([cost(g)[0] for g in grid])
    k = int(np.clip(np.argmin(c), 1, len(grid) - 2))
    best = grid[k] + 0.025 * (c[k - 1] - c[k + 1]) / (c[k - 1] - 2 * c[k] + c[k + 1])
    truth = np.linalg.norm(np.diff(gt[:, :, 3], axis=0), axis=1)
    return (float(best), float(np.median(cost(0.0)[1] / truth)),
            float(np.median(cost(best)[1] / truth)))


def bench_disparity_check() -> None:
    """Is vtr's stereo disparity biased? At its own left keypoints (every 5th frame), against
    OpenCV's SGBM, a ZNCC fine search and KLT; and, by a VO sharing no vtr code, the per-step
    translation ratio images / poses.txt and the disparity offset the images alone ask for."""
    import cv2

    from vtr_cli.logs.stereo import read_calibration
    from vtr_cli.vision.features import StereoFeatures

    data = ROOT.parent / "shared" / "data"
    names = [n for n in ("kitti-straight", "kitti-05-turn") if (data / n).is_dir()]
    if not names:
        print("disparity check: ../shared/data absent")
        return
    print("disparity check at vtr's stereo points (vtr minus each; median px over every 5th "
          "frame)")
    for name in names:
        files = [sorted((data / name / s).glob("*.png")) for s in ("image_l", "image_r")]
        frames = [(cv2.imread(str(a), 0), cv2.imread(str(b), 0))
                  for a, b in zip(*files, strict=True)]
        h, w = frames[0][0].shape
        cal = read_calibration([data / name / "calib.txt"], w, h)
        sf = StereoFeatures(cal, parallel=False)
        sgbm = cv2.StereoSGBM_create(0, 128, 7, P1=8 * 49, P2=32 * 49, disp12MaxDiff=1,
                                     uniquenessRatio=10, speckleWindowSize=100, speckleRange=2,
                                     mode=cv2.STEREO_SGBM_MODE_HH)
        rows = []
        for left, right in frames[::5]:
            pts = sf(left, right)
            pl = pts.uv.astype(np.float32)
            d = cal.fx_px * cal.baseline_m / pts.xyz[:, 2]
            sg = sgbm.compute(left, right).astype(np.float32) / 16
            x0, y0 = np.floor(pl[:, 0]).astype(int), np.floor(pl[:, 1]).astype(int)
            q = np.stack([sg[y0, x0], sg[y0, x0 + 1], sg[y0 + 1, x0], sg[y0 + 1, x0 + 1]])
            fx, fy = pl[:, 0] - x0, pl[:, 1] - y0
            d_sg = ((q[0] * (1 - fx) + q[1] * fx) * (1 - fy) + (q[2] * (1 - fx) + q[3] * fx) * fy)
            sg_ok = (q.min(axis=0) > 0) & (np.ptp(q, axis=0) < 0.5)  # no depth edge there
            d_z, score = _zncc_disparity(left, right, pl, np.round(d).astype(np.float32))
            guess = np.column_stack([pl[:, 0] - d, pl[:, 1]]).astype(np.float32)
            pk, st, _ = cv2.calcOpticalFlowPyrLK(
                left, right, pl, guess, winSize=(11, 11), maxLevel=0,
                flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
                criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 0.001))
            rows.append(np.column_stack([pts.level, d, np.where(sg_ok, d_sg, np.nan),
                                         np.where(score > 0.9, d_z, np.nan),
                                         np.where(st.ravel() > 0, pl[:, 0] - pk[:, 0], np.nan),
                                         pk[:, 1] - pl[:, 1]]))
        a = np.concatenate(rows)

        def med(sel, col, a=a):
            diff = a[sel, 1] - a[sel, col]
            diff = diff[np.abs(diff) < 1]
            return f"{np.median(diff):+.3f}"

        gt = np.loadtxt(data / name / "poses.txt").reshape(-1, 3, 4)
        print(f"  {name}: {len(a)} points; SGBM {med(slice(None), 2)}, ZNCC "
              f"{med(slice(None), 3)}, KLT {med(slice(None), 4)} (KLT's row offset "
              f"{np.nanmedian(a[:, 5]):+.2f} px); per level ZNCC "
              + " ".join(med(a[:, 0] == lv, 3) for lv in range(4))
              + "; per disparity (1-10, 10-40, 40+ px) SGBM "
              + " ".join(med((a[:, 1] >= lo) & (a[:, 1] < hi), 2)
                         for lo, hi in ((1, 10), (10, 40), (40, 1e9))))
        offset, before, after = _offset_fit(frames, cal, gt)
        print(f"    a VO sharing no vtr code (Shi-Tomasi, KLT, PnP): step / poses.txt {before:.4f}"
              f" (median); the disparity offset its tracks' reprojection error asks for "
              f"(poses.txt unused) {offset:+.2f} px, and at it step / poses.txt {after:.4f}")


def bench_vision_loop() -> None:
    """Closed-loop steps per second with vision: render, features, relocalize, control."""
    import tempfile

    from vtr_cli.commands.record import RecordConfig, record
    from vtr_cli.commands.repeat import RepeatConfig, repeat
    from vtr_cli.commands.teach import TeachConfig, teach

    scen = ROOT / "sample_data" / "exp1-side-slope.toml"
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "teach.mcap"
        record(RecordConfig(scen, log, rate_hz=5.0))
        teach(TeachConfig(map_dir=Path(tmp) / "map", log=log))
        res = repeat(RepeatConfig(map_dir=Path(tmp) / "map", scenario_path=scen, trial=1))
        rate = res.steps / res.wall_time_s
        p50, p99 = 1000 * res.localization_error_p50_m, 1000 * res.localization_error_p99_m
        print(f"repeat with vision in the loop (experiment 1, trial 1): {rate:.0f} control "
              f"steps/s ({rate / 10:.1f}x real time at 10 Hz), localized "
              f"{100 * res.localized_fraction:.1f} %, localization error p50 {p50:.1f} mm, "
              f"p99 {p99:.1f} mm")


def bench_log_repeat() -> None:
    """Repeat on the sample repeat log: frames relocalized per second against its teach map."""
    import tempfile

    from vtr_cli.commands.repeat import RepeatConfig, repeat
    from vtr_cli.commands.teach import TeachConfig, teach

    with tempfile.TemporaryDirectory() as tmp:
        teach(TeachConfig(map_dir=Path(tmp) / "map", log=ROOT / "sample_data" / "exp1-teach.mcap"))
        runs = [repeat(RepeatConfig(map_dir=Path(tmp) / "map", trial=t, force=True,
                                    log=ROOT / "sample_data" / "exp1-repeat.mcap"))
                for t in (1, 1, 1)]
        best = max(runs, key=lambda r: r.frames_per_s)
        print(f"repeat on the sample repeat log (640x480 JPEG, {best.steps} frames): "
              f"{best.frames_per_s:.0f} frames/s (best of 3; read, decode, features, "
              f"relocalize, control), localized {100 * best.localized_fraction:.0f} %")


LIGHT = "\n[light]\ntime_of_day_h = 11.0\nhours_per_trial = 1.0\n"
EXPERIENCE_TRIALS = 8
EXPERIENCE_NAMES = ("exp1-side-slope.toml", "exp2-valley-speed.toml")


def _experience_teach(name: str, folder: str) -> str:
    """Sample experiment ``name`` with LIGHT (teach 11:00, an hour a trial) written to
    ``folder``, recorded at 5 Hz and taught; the folder."""
    from vtr_cli.commands.record import RecordConfig, record
    from vtr_cli.commands.teach import TeachConfig, teach

    d = Path(folder) / name.split(".")[0]
    d.mkdir()
    (d / "s.toml").write_text((ROOT / "sample_data" / name).read_text() + LIGHT)
    record(RecordConfig(d / "s.toml", d / "teach.mcap", rate_hz=5.0))
    teach(TeachConfig(map_dir=d / "map", log=d / "teach.mcap"))
    return str(d)


def _experience_chain(job: tuple[str, int]) -> dict:
    """Trials 1-EXPERIENCE_TRIALS with vision in the loop on a copy of the map in folder
    ``job[0]``, keeping ``job[1]`` experiences a vertex (0: teach only): per trial its figures
    and the per-frame relocalization cost. With experiences, every frame is also relocalized
    against the teach keyframes alone (the frame's own features, back to back, the order
    alternating): the cost ratio on the same frames at the same machine load. Then trial 1's
    speed and the last's without ILC (truth localization): what ILC cut."""
    import copy
    import shutil
    from collections import deque

    from vtr_cli.commands.repeat import RepeatConfig, repeat
    from vtr_cli.store.mapstore import load_map
    from vtr_cli.vision import reloc

    folder, n = Path(job[0]), job[1]
    m = shutil.copytree(folder / "map", folder / f"map-{n}")
    cost = {"with": 0.0, "teach": 0.0, "frames": 0}
    shadow: dict[int, reloc.Relocalizer] = {}
    localize = reloc.Relocalizer.localize

    def timed(self, pts, vertex, *args, **kwargs):
        if n == 0:  # teach only: its own cost is the chain's
            t0 = time.perf_counter()
            r = localize(self, pts, vertex, *args, **kwargs)
            cost["teach"] += time.perf_counter() - t0
            cost["frames"] += 1
            return r
        if id(self) not in shadow:  # the same relocalizer without the experiences
            shadow[id(self)] = copy.copy(self)
            shadow[id(self)].experiences, shadow[id(self)].recent = None, deque(maxlen=1)
        first = cost["frames"] % 2
        for which in ((0, 1) if first else (1, 0)):
            t0 = time.perf_counter()
            if which:
                r = localize(self, pts, vertex, *args, **kwargs)
                cost["with"] += time.perf_counter() - t0
            else:
                localize(shadow[id(self)], pts, vertex, *args, **kwargs)
                cost["teach"] += time.perf_counter() - t0
        cost["frames"] += 1
        return r

    reloc.Relocalizer.localize = timed
    trials = []
    try:
        for t in range(1, EXPERIENCE_TRIALS + 1):
            cost.update({"with": 0.0, "teach": 0.0, "frames": 0})
            r = repeat(RepeatConfig(map_dir=m, scenario_path=folder / "s.toml", trial=t,
                                    experiences=n))
            trials.append({"hour": r.time_of_day_h, "localized": r.localized_fraction,
                           "p50_m": r.localization_error_p50_m, "completed": r.completed,
                           "true_max_m": r.true_max_lateral_error_m, "speed_mps": r.speed_mps,
                           "interventions": r.interventions, "frames": cost["frames"],
                           "with_s": cost["with"], "teach_s": cost["teach"]})
    finally:
        reloc.Relocalizer.localize = localize
    no_ilc = []  # with experiences only (the acceptance), at trial 1's and the last's speed
    for i, speed in enumerate((trials[0]["speed_mps"], trials[-1]["speed_mps"]) if n else ()):
        fresh = shutil.copytree(folder / "map", folder / f"no-ilc-{i}")
        no_ilc.append(repeat(RepeatConfig(map_dir=fresh, scenario_path=folder / "s.toml",
                                          trial=1, ilc=False, localization="truth",
                                          speed_mps=speed)).max_lateral_error_m)
    vmap = load_map(m)
    store = vmap.experiences
    return {"trials": trials, "no_ilc_m": no_ilc, "experiences": len(store),
            "at_vertices": len(store.by_vertex), "vertices": len(vmap.vertices),
            "bytes": store.bytes}


def bench_experiences() -> None:
    """Issue 15's scenario: each sample experiment taught at 11:00 and repeated for
    EXPERIENCE_TRIALS trials an hour apart with vision in the loop, with experiences (the
    default, 4 a vertex) and with the teach keyframes only (``--experiences 0``): per trial
    the share localized, the localization error, the true maximum lateral error; what ILC cut;
    the per-frame relocalization cost on the same frames; the map's experiences at the end
    (the four chains run in parallel, one process each)."""
    import tempfile
    from concurrent.futures import ProcessPoolExecutor

    from vtr_cli.store.experiences import DEFAULT_PER_VERTEX

    modes = (DEFAULT_PER_VERTEX, 0)
    last = 11 + EXPERIENCE_TRIALS
    print(f"experiences: taught at 11:00 from a 5 Hz recording, trials 1-"
          f"{EXPERIENCE_TRIALS} an hour apart (12:00-{last}:00), vision in the loop; with "
          f"experiences (--experiences {DEFAULT_PER_VERTEX}) and teach keyframes only "
          "(--experiences 0): localized share, localization error p50 against the truth, "
          "true max lateral error; cost: relocalization per frame with experiences / teach "
          "only, the same frames back to back")
    with tempfile.TemporaryDirectory() as tmp, ProcessPoolExecutor(
            max_workers=len(EXPERIENCE_NAMES) * len(modes)) as pool:
        folders = list(pool.map(_experience_teach, EXPERIENCE_NAMES, [tmp] * 2))
        jobs = [(f, n) for f in folders for n in modes]
        got = dict(zip(jobs, pool.map(_experience_chain, jobs), strict=True))
    for name, f in zip(EXPERIENCE_NAMES, folders, strict=True):
        exp, base = got[f, modes[0]], got[f, 0]
        print(f"  {name.split('.')[0]}")
        print("  | trial | hour | speed | experiences: localized, error p50, true max lateral | "
              "teach only: localized, error p50, true max lateral | cost |")
        print("  |---|---|---|---|---|---|")
        for t, (a, b) in enumerate(zip(exp["trials"], base["trials"], strict=True), 1):
            cells = [f"{100 * x['localized']:5.1f} %, {1e3 * x['p50_m']:4.1f} mm, "
                     f"{x['true_max_m']:.3f} m{'' if x['completed'] else ' (not completed)'}"
                     + (f" ({x['interventions']} interventions)" if x["interventions"] else "")
                     for x in (a, b)]
            print(f"  | {t} | {a['hour']:02.0f}:00 | {a['speed_mps']:.2f} m/s | {cells[0]} | "
                  f"{cells[1]} | {a['with_s'] / a['teach_s']:.2f}x |")
        ts = exp["trials"]
        ratio = sum(x["with_s"] for x in ts) / sum(x["teach_s"] for x in ts)
        frames = sum(x["frames"] for x in ts)
        own = sum(x["teach_s"] for x in base["trials"]) / max(
            sum(x["frames"] for x in base["trials"]), 1)
        print(f"  {name.split('.')[0]}: relocalization per frame with experiences "
              f"{1e3 * sum(x['with_s'] for x in ts) / frames:.1f} ms, teach only on the same "
              f"frames {1e3 * sum(x['teach_s'] for x in ts) / frames:.1f} ms: {ratio:.2f}x "
              f"over {frames} frames (the teach-only trials' own: {1e3 * own:.1f} ms)")
        print(f"  {name.split('.')[0]}: true max lateral error without ILC (truth "
              f"localization) {exp['no_ilc_m'][0]:.3f} m at trial 1's speed, "
              f"{exp['no_ilc_m'][1]:.3f} m at the last's; with ILC and experiences the last "
              f"trial's {ts[-1]['true_max_m']:.3f} m "
              f"({exp['no_ilc_m'][1] / ts[-1]['true_max_m']:.1f}x less)")
        print(f"  {name.split('.')[0]}: the map after {EXPERIENCE_TRIALS} trials: "
              f"{exp['experiences']} experiences at {exp['at_vertices']} of {exp['vertices']} "
              f"vertices, {exp['bytes'] / 2**20:.1f} MiB")


def bench_map_scale() -> None:
    """Nearest vertex + its keyframe per frame on synthetic maps of 250 to 25,000 vertices."""
    import tempfile

    from vtr_cli.model.keyframe import Keyframe
    from vtr_cli.model.vertices import Vertices
    from vtr_cli.store.mapstore import load_map, new_map_info, write_map

    print("per-frame map access (nearest vertex + its keyframe, 300 features each; blocks of 64 "
          "vertices, 8 cached), robot driving the route at 0.035 m per frame")
    rng = np.random.default_rng(0)
    kf = Keyframe(rng.uniform(0, 640, (300, 2)).astype(np.float32),
                  rng.integers(0, 256, (300, 32), dtype=np.uint8),
                  rng.uniform(-5, 5, (300, 3)).astype(np.float32))
    with tempfile.TemporaryDirectory() as tmp:
        for n in (250, 2_500, 25_000):
            d = np.arange(n) * 0.2
            v = Vertices.planar(np.arange(n), d, d, 0.1 * np.sin(d / 5.0), np.zeros(n))
            write_map(Path(tmp) / f"m{n}", new_map_info({"kind": "bench"}, v, 0.2, 3.5), v,
                      keyframes=[kf] * n)
            t0 = time.perf_counter()
            vmap = load_map(Path(tmp) / f"m{n}")
            open_s = time.perf_counter() - t0
            tracker = NearestVertexTracker(vmap.vertices.x_m, vmap.vertices.y_m)
            xs = np.arange(0.0, min(d[-1], 500.0), 0.035)
            t0 = time.perf_counter()
            worst = 0.0
            for x in xs:
                t1 = time.perf_counter()
                i = tracker.update(x, 0.0)
                vmap.keyframes[i]
                worst = max(worst, time.perf_counter() - t1)
            per = (time.perf_counter() - t0) / xs.size
            print(f"  {n:6d} vertices ({d[-1] / 1000:5.2f} km): {per * 1e6:6.1f} us/frame mean, "
                  f"{worst * 1e3:5.2f} ms worst (a block load); opening the map {open_s:.2f} s")


LIGHT_HOURS = tuple(range(11, 20))  # issue 15: teach at 11:00, repeats to 19:00
LIGHT_TEACH_H = 11.0


def _light_teach(name: str, folder: str) -> str:
    """Record sample experiment ``name`` at 5 Hz at LIGHT_TEACH_H and teach a map in
    ``folder`` from it; the map's folder."""
    from vtr_cli.commands.record import RecordConfig, record
    from vtr_cli.commands.teach import TeachConfig, teach

    log = Path(folder) / f"{name}.mcap"
    record(RecordConfig(ROOT / "sample_data" / name, log, rate_hz=5.0,
                        time_of_day_h=LIGHT_TEACH_H))
    teach(TeachConfig(map_dir=Path(folder) / name, log=log))
    return str(Path(folder) / name)


def _light_run(job: tuple[str, str, float]) -> tuple[str, float, float, float, str]:
    """One repeat (trial 1, vision in the loop) at ``hour`` on its own copy of a map taught
    at LIGHT_TEACH_H: (experiment, hour, localized fraction, localization error p50 [m], where
    a trial that did not finish stopped: the localized fraction is of the steps it drove)."""
    import shutil
    import tempfile

    from vtr_cli.commands.repeat import RepeatConfig, repeat
    from vtr_cli.store.mapstore import load_map
    from vtr_cli.store.trials import read_steps

    name, taught, hour = job
    with tempfile.TemporaryDirectory() as tmp:
        shutil.copytree(taught, Path(tmp) / "map")
        res = repeat(RepeatConfig(map_dir=Path(tmp) / "map", trial=1, localization="vision",
                                  scenario_path=ROOT / "sample_data" / name,
                                  time_of_day_h=float(hour)))
        vmap = load_map(Path(tmp) / "map")
        stop = "" if res.completed else (
            f", lost at {read_steps(vmap, 1)['distance_m'].max():.1f} of "
            f"{vmap.vertices.distance_m[-1]:.1f} m")
    return name, float(hour), res.localized_fraction, res.localization_error_p50_m, stop


def bench_light() -> None:
    """Teach-only relocalization by the hour of the repeat (issue 15): each sample experiment
    taught at 11:00 from a 5 Hz recording, its trial 1 repeated with vision in the loop at
    every hour to 19:00 against the teach keyframes alone (the runs are independent: they
    run in parallel, one process each, which also takes a fair share of a loaded machine)."""
    import tempfile
    from concurrent.futures import ProcessPoolExecutor

    from vtr_cli.sim.scenario import load_scenario
    from vtr_cli.sim.sun import sun_at

    names = ("exp1-side-slope.toml", "exp2-valley-speed.toml")
    print(f"teach-only localization by the hour of the repeat (taught at {LIGHT_TEACH_H:g}:00 "
          "from a 5 Hz recording; trial 1 with vision in the loop; solar time; localized: of "
          "the steps driven, up to where a lost robot stopped)")
    with tempfile.TemporaryDirectory() as tmp, \
            ProcessPoolExecutor(max_workers=len(names) * len(LIGHT_HOURS)) as pool:
        maps = list(pool.map(_light_teach, names, [tmp] * len(names)))
        jobs = [(n, m, h) for n, m in zip(names, maps, strict=True) for h in LIGHT_HOURS]
        got = {(n, h): (f, e, stop) for n, h, f, e, stop in pool.map(_light_run, jobs)}
    light = load_scenario(ROOT / "sample_data" / names[0]).light
    print("  | hour | sun elevation | " + " | ".join(
        f"{n.split('-')[0]} localized (error p50)" for n in names) + " |")
    print("  |---|---|" + "---|" * len(names))
    for h in LIGHT_HOURS:
        el = sun_at(light.latitude_deg, light.day_of_year, h).elevation_deg
        cells = " | ".join(f"{100 * f:5.1f} % ({1e3 * e:.1f} mm){stop}"
                           for f, e, stop in (got[n, float(h)] for n in names))
        print(f"  | {h:02d}:00 | {el:4.1f} deg | {cells} |")


README_START = "<!-- bench: start"
README_END = "<!-- bench: end -->"
# the light table (issue 15) has a block of its own: its runs take long, and it can be
# rewritten alone (--only light) without re-running the other benchmarks
LIGHT_START = "<!-- bench light: start"
LIGHT_END = "<!-- bench light: end -->"
# the experiences comparison (issue 15): 32 vision trials, a block of its own (--only experiences)
EXPERIENCES_START = "<!-- bench experiences: start"
EXPERIENCES_END = "<!-- bench experiences: end -->"
# issue 14's learning figures: 63 runs of 6-20 trials and four tune sweeps, a block of its own
LEARNING_START = "<!-- bench learning: start"
LEARNING_END = "<!-- bench learning: end -->"
# the paper's two experiments and the safe-learning runs (README's section on the experiments)
EXPERIMENTS_START = "<!-- bench experiments: start"
EXPERIMENTS_END = "<!-- bench experiments: end -->"


def readme_block(lines: list[str], stamp: str, start: str = README_START,
                 end: str = README_END) -> str:
    """The README's benchmark block: the figures as this script printed them, in a text fence,
    between markers that name the run (date, cores, load) so that a loaded machine shows."""
    return (f"{start} ({stamp}; written by `make bench`, do not edit by hand) -->\n"
            "```text\n" + "\n".join(lines) + "\n```\n" + end)


def parse_readme_block(text: str, start: str = README_START, end: str = README_END
                       ) -> tuple[list[str], str]:
    """(lines, stamp) of the block in a README's ``text``; ValueError when it has none."""
    a, b = text.index(start), text.index(end)
    head, _, body = text[a:b].partition("\n")
    stamp = head[len(start) + 2:].rsplit("; written by", 1)[0]
    return body.removeprefix("```text\n").removesuffix("```\n").splitlines(), stamp


def write_readme(path: Path, lines: list[str], stamp: str, start: str = README_START,
                 end: str = README_END) -> None:
    """Replace a benchmark block of the README at ``path`` (atomically)."""
    from vtr_cli.store.atomic import atomic_write_text

    text = path.read_text(encoding="utf-8")
    a, b = text.index(start), text.index(end) + len(end)
    atomic_write_text(path, text[:a] + readme_block(lines, stamp, start, end) + text[b:])


class _Tee:
    """stdout that also keeps every line printed."""

    def __init__(self, out):
        self.out, self.lines, self._part = out, [], ""

    def write(self, text: str) -> int:
        self.out.write(text)
        self._part += text
        *done, self._part = self._part.split("\n")
        self.lines += done
        return len(text)

    def flush(self) -> None:
        self.out.flush()


def main(argv: list[str] | None = None) -> int:
    """Run every benchmark block (:data:`BLOCKS`); ``--readme README.md`` also rewrites that
    file's blocks with what they printed; ``--only NAME`` runs (and rewrites) one block alone."""
    import argparse
    import contextlib
    import datetime
    import os

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--readme", type=Path, metavar="PAGE",
                        help="rewrite this page's benchmark blocks (make bench: "
                             "docs/benchmarks.md)")
    parser.add_argument("--only", choices=list(BLOCKS), metavar="NAME",
                        help=f"run one block alone: {', '.join(BLOCKS)}")
    args = parser.parse_args(argv)
    for name, (run, start, end) in BLOCKS.items():
        if args.only not in (None, name):
            continue
        stamp = (f"{datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d}, {os.cpu_count()} "
                 f"cores, load average {os.getloadavg()[0]:.1f} at the start")
        tee = _Tee(sys.stdout)
        with contextlib.redirect_stdout(tee):
            run()
        if args.readme is not None:
            write_readme(args.readme, tee.lines, stamp, start, end)
            print(f"rewrote the {name} benchmark block of {args.readme}", file=sys.stderr)
    return 0


def _run_all() -> None:
    print(f"vtr benchmarks (python {sys.version.split()[0]}, numpy {np.__version__})")
    bench_startup()
    bench_sim()
    bench_ilc()
    bench_laws()
    bench_nearest()
    bench_camera()
    bench_log_read()
    bench_bag_read()
    bench_teach()
    bench_real_sequences()
    bench_disparity_check()
    bench_vision_loop()
    bench_log_repeat()
    bench_map_scale()


# the README's benchmark blocks by the name --only takes: what prints each, between which markers
# (a block of its own can be rewritten alone, without re-running the others' long runs)
BLOCKS = {
    "main": (_run_all, README_START, README_END),
    "light": (bench_light, LIGHT_START, LIGHT_END),
    "experiences": (bench_experiences, EXPERIENCES_START, EXPERIENCES_END),
    "learning": (bench_learning, LEARNING_START, LEARNING_END),
    "experiments": (bench_experiments, EXPERIMENTS_START, EXPERIMENTS_END),
}


if __name__ == "__main__":
    raise SystemExit(main())
