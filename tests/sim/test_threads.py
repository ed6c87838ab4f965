"""Numba threads that fit the machine: COVCON_THREADS, shares, bounds, the affinity mask,
the load of other processes, and results that do not depend on the thread count."""

import os

import numba
import numpy as np
import pytest

from covcon import sim
from covcon.sim import _threads

TOP = numba.config.NUMBA_NUM_THREADS


@pytest.fixture
def cores(monkeypatch):
    """Pretend the affinity mask holds ``n`` cores and numba may start ``top`` threads."""

    def set_(n: int, top: int = 64) -> None:
        monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(n)),
                            raising=False)
        monkeypatch.setattr(_threads, "_numba_max", lambda: top)

    return set_


@pytest.mark.parametrize(("raw", "n"), [("1", 1), ("3", 3), (" 2 ", 2), ("", None)])
def test_covcon_threads_valid(raw, n):
    assert sim.env_threads({"COVCON_THREADS": raw}) == n
    assert sim.env_threads({}) is None


@pytest.mark.parametrize("raw", ["0", "-2", "abc", "1.5"])
def test_covcon_threads_invalid_is_a_clear_error(raw):
    with pytest.raises(ValueError, match=r"COVCON_THREADS=.*positive integer"):
        sim.fit_threads(env={"COVCON_THREADS": raw})


def test_covcon_threads_wins_over_the_rule_and_the_load(cores):
    cores(8)
    env = {"COVCON_THREADS": "3"}
    assert sim.fit_threads(env=env) == 3
    assert sim.fit_threads(share=8, busy=7.0, env=env) == 3
    assert sim.ThreadFit(env=env).fixed == 3
    assert sim.ThreadFit(2, env=env).fixed == 2  # an explicit count wins over it


def test_share_divides_the_usable_cores(cores):
    cores(8)
    assert [sim.fit_threads(s, env={}) for s in (1, 2, 3, 4, 8, 9, 100)] == \
        [8, 4, 2, 2, 1, 1, 1]
    with pytest.raises(ValueError, match="share"):
        sim.fit_threads(0, env={})


def test_busy_cores_of_other_processes_are_left_to_them(cores):
    cores(8)
    assert sim.fit_threads(busy=0.4, env={}) == 8  # noise
    assert sim.fit_threads(busy=1.0, env={}) == 7
    assert sim.fit_threads(2, busy=2.0, env={}) == 3
    assert sim.fit_threads(busy=0.5, env={}) == sim.fit_threads(busy=1.49, env={}) == 7
    assert sim.fit_threads(busy=2.5, env={}) == 5
    assert sim.fit_threads(busy=12.0, env={}) == 1
    cores(2)
    assert sim.fit_threads(busy=0.9, env={}) == 1  # one CPU hog beside us: no threading


def test_bounds_never_zero_never_above_numba(cores):
    cores(16, top=4)
    assert sim.usable_cores() == 4
    assert sim.fit_threads(env={}) == 4
    assert sim.fit_threads(env={"COVCON_THREADS": "32"}) == 4
    assert sim.ThreadFit(32).fixed == 4
    cores(0)  # an empty mask (cannot be, but never 0 threads)
    assert sim.usable_cores() >= 1
    assert sim.fit_threads(share=1000, busy=1000.0, env={}) == 1


def test_affinity_mask_is_respected(cores, monkeypatch):
    monkeypatch.setattr(os, "cpu_count", lambda: 64)
    cores(3)
    assert sim.usable_cores() == 3
    assert sim.fit_threads(env={}) == 3
    monkeypatch.delattr(os, "sched_getaffinity", raising=False)  # no mask: cpu_count
    assert sim.usable_cores() == 64


def test_busy_cores_reads_the_machine():
    busy = sim.busy_cores(0.05)
    assert 0.0 <= busy <= os.cpu_count() + 0.5


def test_thread_fit_sets_this_threads_numba_threads(cores):
    before = numba.get_num_threads()
    try:
        assert sim.ThreadFit(1).apply() == 1
        assert numba.get_num_threads() == 1
        cores(TOP, top=TOP)
        fit = sim.ThreadFit(share=lambda: 1, period=60.0, first_window=0.0, env={})
        n = fit.apply()
        assert 1 <= n <= TOP and numba.get_num_threads() == n
        assert fit.apply() == n  # within the period: nothing read again
    finally:
        numba.set_num_threads(before)


@pytest.mark.skipif(TOP < 2, reason="numba may start one thread only")
def test_results_are_bit_identical_with_one_and_two_threads():
    field = sim.Field.rectangle(0.0, 0.0, 1.0, 1.0)
    mix = sim.GaussianMixture([(0.25, 0.3), (0.8, 0.7)], sigma=0.15)
    rng = np.random.default_rng(5)
    p, w = rng.random((30, 2)), rng.uniform(0.5, 1.5, 30)
    before = numba.get_num_threads()
    out = []
    try:
        for n in (1, 2):
            numba.set_num_threads(n)
            c = sim.partition(p, field, mix, kind="mw", weights=w, resolution=128)
            out.append((c.mass.copy(), c.centroid.copy()))
    finally:
        numba.set_num_threads(before)
    assert out[0][0].tobytes() == out[1][0].tobytes()
    assert out[0][1].tobytes() == out[1][1].tobytes()


def test_thread_fit_leaves_the_cores_other_processes_keep_busy(cores):
    """A clock read twice: the mask's cores ran 1.5 s of CPU in 1 s, this process 0.5 s:
    others kept one core busy, so 2 usable cores leave 1 thread, shared by no one."""
    cores(2, top=min(2, TOP))  # numba may start fewer
    reads = iter([(0.0, 10.0, 2.0), (1.0, 11.5, 2.5), (2.0, 12.0, 3.0)])
    fit = sim.ThreadFit(share=1, period=0.0, first_window=0.0, env={})
    fit._clock.read = lambda: next(reads)
    before = numba.get_num_threads()
    try:
        assert fit.apply() == 1  # (1.5 - 0.5) / 1 s = 1 core busy
        assert fit.apply() == min(2, TOP)  # (0.5 - 0.5) / 1 s: quiet again
    finally:
        numba.set_num_threads(before)


def test_without_proc_stat_the_machine_counts_as_quiet(cores, monkeypatch, tmp_path):
    monkeypatch.setattr(_threads, "_STAT", tmp_path / "no-such-file")
    cores(TOP, top=TOP)
    assert sim.busy_cores(0.0) == 0.0
    before = numba.get_num_threads()
    try:
        fit = sim.ThreadFit(period=0.0, first_window=5.0, env={})  # no window to wait for
        assert fit.apply() == fit.apply() == TOP
    finally:
        numba.set_num_threads(before)
