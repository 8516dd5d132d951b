"""Nothing lost: vtr teach / repeat killed (SIGKILL) at seeded random moments, concurrent
repeats on one map, a full disk and a read-only map folder. After each, the map and its memory
are in the old state or the new one, never half; every trial is complete or absent."""

import errno
import hashlib
import os
import shutil
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from tests.helpers.cli import VTR
from tests.helpers.crash import KILLED, killed_at
from tests.helpers.marks import FULL
from vtr_cli.commands.repeat import RepeatConfig, repeat
from vtr_cli.commands.teach import TeachConfig, teach
from vtr_cli.errors import VtrError
from vtr_cli.store.lock import map_lock
from vtr_cli.store.mapstore import load_map
from vtr_cli.store.trials import (
    list_trials,
    read_memory,
    read_steps,
    read_summary,
    recover_trials,
)

KILLS = 60 if FULL else 12


def _cmd(*args):
    base = [str(VTR)] if VTR.exists() else [sys.executable, "-m", "vtr_cli"]
    return base + [str(a) for a in args]


def state(m):
    """What must survive whole: the map's identity and every trial's files, by content."""
    vmap = load_map(m)
    trials = list_trials(vmap)
    out = {"map_id": vmap.info.map_id, "trials": trials}
    for t in trials:  # each one complete and readable
        read_summary(vmap, t)
        read_steps(vmap, t)
        read_memory(vmap, t)
        out[t] = hashlib.sha256((m / "trials" / f"{t:04d}" / "memory.csv").read_bytes()).digest()
    return out


@pytest.fixture(scope="module")
def base(sim_trial, tmp_path_factory):
    d = tmp_path_factory.mktemp("crash")
    shutil.copy(sim_trial / "s.toml", d / "s.toml")
    shutil.copytree(sim_trial / "map", d / "map")
    t0 = time.perf_counter()
    subprocess.run(_cmd("repeat", "--sim", d / "s.toml", "--map", d / "map", "--trial", 2,
                        "--force"), check=True, capture_output=True)
    d.joinpath("repeat_s").write_text(str(time.perf_counter() - t0))
    shutil.rmtree(d / "map" / "trials" / "0002")
    return d


def _kill_at(args, delay_s):
    p = subprocess.Popen(_cmd(*args), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(delay_s)
    p.send_signal(signal.SIGKILL)
    return p.wait()


def test_repeat_killed_at_random_moments(base, tmp_path):
    rng = np.random.default_rng(21)
    run_s = float((base / "repeat_s").read_text())
    old = state(base / "map")
    outcomes = {"old": 0, "new": 0}
    for k in range(KILLS):
        m = tmp_path / f"m{k}"
        shutil.copytree(base / "map", m)
        rc = _kill_at(("repeat", "--sim", base / "s.toml", "--map", m, "--trial", 2),
                      rng.uniform(0.3, 1.1) * run_s)
        now = state(m)
        if now["trials"] == [1]:
            assert now == old
            outcomes["old"] += 1
        else:
            assert now["trials"] == [1, 2] and now[1] == old[1] and now["map_id"] == old["map_id"]
            outcomes["new"] += 1
        # and the map works on: the next run cleans up what the killed one left
        p = subprocess.run(_cmd("repeat", "--sim", base / "s.toml", "--map", m, "--trial",
                                now["trials"][-1] + 1), capture_output=True, text=True)
        assert p.returncode == 0, (rc, p.stderr)
        assert not [q for q in (m / "trials").iterdir() if q.name.startswith(".tmp-")]
    assert outcomes["old"] > 0 and outcomes["new"] > 0  # the kills spanned the write


def test_teach_force_killed_at_random_moments(base, tmp_path):
    rng = np.random.default_rng(22)
    old = state(base / "map")
    for k in range(KILLS // 2):
        m = tmp_path / f"m{k}"
        shutil.copytree(base / "map", m)
        _kill_at(("teach", "--sim", base / "s.toml", "--map", m, "--force"),
                 rng.uniform(0.2, 1.2))
        now = state(m)  # the old map with its trials, or the new one without: never neither
        assert now == old or (now["map_id"] != old["map_id"] and now["trials"] == [])
        # the killed process's staged folder beside the map goes with the next teach there
        subprocess.run(_cmd("teach", "--sim", base / "s.toml", "--map", m, "--force"),
                       check=True, capture_output=True)
        assert not list(tmp_path.glob(f".tmp-m{k}-*"))


def test_concurrent_repeats_one_runs_the_others_refuse_or_wait(base, tmp_path):
    m = tmp_path / "m"
    shutil.copytree(base / "map", m)
    old = state(m)
    procs = [subprocess.Popen(_cmd("repeat", "--sim", base / "s.toml", "--map", m, "--trial", 2),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(4)]
    results = [(p.wait(), p.stderr.read()) for p in procs]
    assert sorted(rc for rc, _ in results) == [0, 1, 1, 1], results
    for rc, err in results:
        if rc == 1:  # one clear line: the lock's holder, or (if it came after) the trial exists
            assert ("in use by vtr process" in err or "trial 2 exists" in err), err
            assert "Traceback" not in err
    now = state(m)
    assert now["trials"] == [1, 2] and now[1] == old[1]

    # with --wait they queue: trials 3, 4, 5 all land, each learned from the one before
    procs = []
    for t in (3, 4, 5):
        procs.append(subprocess.Popen(_cmd("repeat", "--sim", base / "s.toml", "--map", m,
                                           "--trial", t, "--wait", 60),
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
        time.sleep(0.15)  # started in this order; the lock decides who runs when
    results = [(p.wait(), p.stderr.read()) for p in procs]
    now = state(m)
    assert now["trials"] == list(range(1, 3 + sum(rc == 0 for rc, _ in results)))
    for rc, err in results:
        assert rc == 0 or "needs trial" in err, err  # a later number may win the race


@pytest.mark.parametrize("code,where", [(errno.ENOSPC, "disk full"),
                                        (errno.EROFS, "read-only map folder")])
def test_write_failures_leave_the_old_data(base, tmp_path, monkeypatch, code, where):
    m = tmp_path / "m"
    shutil.copytree(base / "map", m)
    old = state(m)
    import vtr_cli.store.atomic as atomic
    import vtr_cli.store.mapstore as mapstore

    calls = []

    def fail(*_a, **_k):
        calls.append(1)
        raise OSError(code, os.strerror(code))

    with monkeypatch.context() as mp:
        mp.setattr(atomic.tempfile, "mkdtemp", fail)  # a trial is staged first
        with pytest.raises(VtrError, match="cannot write the trial .* unchanged"):
            repeat(RepeatConfig(map_dir=m, scenario_path=base / "s.toml", trial=2))
        with pytest.raises(VtrError, match="cannot write"):  # --force re-run: trial 1 set aside
            repeat(RepeatConfig(map_dir=m, scenario_path=base / "s.toml", trial=1, force=True))
    assert len(calls) == 2
    # the map document itself fails (patched where the map store looks it up: the name it
    # imported, which the former patch of atomic.atomic_write_text never reached)
    monkeypatch.setattr(mapstore, "atomic_write_text", fail)
    with pytest.raises(VtrError, match="cannot write the map"):
        teach(TeachConfig(map_dir=m, scenario_path=base / "s.toml", force=True))
    assert len(calls) == 3
    assert state(m) == old, where
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m"]  # no staged folder left


def test_repeat_force_killed_at_every_write(base, tmp_path):
    # issue 16 item 11: a `repeat --trial 1 --force` (discarding trials 1-2) killed at each of
    # its writes in turn; the next run finds the map in the old state or the new, never neither,
    # and says what it restored or completed
    src = tmp_path / "src"
    shutil.copytree(base / "map", src)
    repeat(RepeatConfig(map_dir=src, scenario_path=base / "s.toml", trial=2))
    old = state(src)
    assert old["trials"] == [1, 2]
    outcomes = {"old": 0, "new": 0}
    point = 0
    while True:
        point += 1
        m = tmp_path / f"m{point}"
        shutil.copytree(src, m)
        rc = killed_at(point, lambda m=m: repeat(RepeatConfig(
            map_dir=m, scenario_path=base / "s.toml", trial=1, force=True)))
        if rc == 0:
            break  # past its last write: every point has been tried
        assert rc == KILLED
        with map_lock(m):  # what the next run does first (a killed holder's lock is free)
            recover_trials(load_map(m))
        now = state(m)
        if now == old:
            outcomes["old"] += 1
        else:  # the new trial 1, and trial 2 discarded with the old trial 1
            assert now["trials"] == [1] and now["map_id"] == old["map_id"], (point, now)
            outcomes["new"] += 1
        assert not [q.name for q in (m / "trials").iterdir() if q.name.startswith(".")], point
        shutil.rmtree(m)
    assert point > 10 and outcomes["old"] > 0 and outcomes["new"] > 0, (point, outcomes)


def test_teach_force_killed_at_every_write(base, tmp_path):
    old = state(base / "map")
    point = 0
    while True:
        point += 1
        d = tmp_path / f"d{point}"
        d.mkdir()
        m = d / "map"
        shutil.copytree(base / "map", m)
        rc = killed_at(point, lambda m=m: teach(TeachConfig(
            map_dir=m, scenario_path=base / "s.toml", force=True)))
        if rc == 0:
            break
        assert rc == KILLED
        now = state(m)  # the old map with its trials, or the new one without: never neither
        assert now == old or (now["map_id"] != old["map_id"] and now["trials"] == []), point
        teach(TeachConfig(map_dir=m, scenario_path=base / "s.toml", force=True))
        assert sorted(p.name for p in d.iterdir()) == ["map"], point  # staged leftovers gone
        shutil.rmtree(d)
    assert point > 5


def test_two_teaches_to_one_new_path(base, tmp_path, monkeypatch):
    # issue 16 item 10: both passed the check before either wrote; both printed a map_id
    import vtr_cli.store.mapstore as mapstore

    real = mapstore._check_target
    monkeypatch.setattr(mapstore, "_check_target",
                        lambda *a: (real(*a), time.sleep(0.5)))  # widen check-to-swap
    m = tmp_path / "new"
    results = []

    def one():
        try:
            results.append(teach(TeachConfig(map_dir=m, scenario_path=base / "s.toml")).map_id)
        except VtrError as exc:
            results.append(exc)

    threads = [threading.Thread(target=one) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    won = [r for r in results if isinstance(r, str)]
    lost = [r for r in results if not isinstance(r, str)]
    assert len(won) == 1 and len(lost) == 1, results
    assert "in use by vtr process" in str(lost[0]) or "already there" in str(lost[0])
    assert load_map(m).info.map_id == won[0]


def test_teach_force_against_a_waiting_repeat(base, tmp_path):
    # issue 16 item 10: a repeat waiting (--wait) on the lock of the map that teach --force
    # swapped ran on the new map beside a new repeat: both trials 1, one silently replaced
    m = tmp_path / "m"
    shutil.copytree(base / "map", m)
    s = base / "s.toml"
    with map_lock(m):  # a running repeat (this process) holds the map
        waiting = subprocess.Popen(_cmd("repeat", "--sim", s, "--map", m, "--trial", 1,
                                        "--force", "--wait", 60), stdout=subprocess.PIPE,
                                   stderr=subprocess.PIPE, text=True)
        time.sleep(2.0)  # it has started and polls the lock
    for _ in range(100):  # the map replaced as soon as the lock is free (before the waiter)
        try:
            new_id = teach(TeachConfig(map_dir=m, scenario_path=s, force=True)).map_id
            break
        except VtrError as exc:
            assert "in use by vtr process" in str(exc)
            time.sleep(0.01)
    try:  # and at once a new repeat of trial 1 on the new map, waiting its turn
        mine = repeat(RepeatConfig(map_dir=m, scenario_path=s, trial=1, wait_s=60))
    except VtrError as exc:
        mine = exc
    rc, err = waiting.wait(), waiting.stderr.read()
    ok = [rc == 0, not isinstance(mine, VtrError)]
    now = state(m)
    assert now["map_id"] == new_id and now["trials"] == [1]
    if all(ok):  # one after the other, and the later one said it discarded the other's trial
        assert "discarding trials 1-1 (--force)" in err, err
    else:
        assert any(ok), (rc, err, mine)
