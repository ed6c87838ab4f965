"""Each view's own cell in one pass (``sim.view_cells``) against one focused partition per
view, and the engine's one-pass path against its per-view reference: equal to the bit."""

import numpy as np
import pytest

from covcon import sim
from covcon.sim import Field, GaussianMixture, Uniform, partition, view_cells

SQUARE = Field.rectangle(0.0, 0.0, 1.0, 1.0)
MIX = GaussianMixture([(0.25, 0.3), (0.8, 0.7), (0.4, 0.85)], sigma=0.15)
KINDS = ("voronoi", "mw", "gv", "gmw")


def check_against_per_view(views, kind, focus, weights, radii, present=None, density=MIX,
                           comm_range=None, resolution=None):
    """view_cells equals ``partition(..., focus=...)`` of each view's agents to the bit."""
    w = weights if kind in ("mw", "gmw") else None
    r = radii if kind in ("gv", "gmw") else None
    got = view_cells(views, SQUARE, density, focus, kind=kind, weights=w, radii=r,
                     comm_range=comm_range, resolution=resolution, present=present)
    for v, f in enumerate(focus):
        sel = np.flatnonzero(present[v]) if present is not None else np.arange(views.shape[1])
        i = int(np.searchsorted(sel, f))
        ref = partition(views[v, sel], SQUARE, density, kind=kind,
                        weights=None if w is None else w[sel], radii=None if r is None else
                        r[v, sel], comm_range=comm_range, resolution=resolution, focus=i)
        assert got.mass[v] == ref.mass[i], v
        assert np.array_equal(got.centroid[v], ref.centroid[i]), v
        assert got.second_moment[v] == ref.second_moment[i], v
    return got


def random_views(rng, lattice):
    """Views that share most agents: each moves some, holds its focus exactly, may drop
    agents; on a lattice, pixel centres fall exactly on boundaries (ties) and agents can
    coincide."""
    n = int(rng.integers(1, 30))
    nv = int(rng.integers(1, 7))

    def place(k):
        if lattice:  # odd pixel multiples on a 32-pixel raster: midpoints on pixel centres
            return (np.floor(rng.random((k, 2)) * 16) * 2 + 0.5) / 32
        return rng.random((k, 2))

    base = place(n)
    r0 = rng.integers(0, 3, n) / 32.0 * (rng.random(n) < 0.5)
    views = np.repeat(base[None], nv, axis=0)
    radii = np.repeat(r0[None], nv, axis=0)
    focus = rng.integers(0, n, nv)
    present = rng.random((nv, n)) < 0.8
    for v in range(nv):
        moved = rng.choice(n, int(rng.integers(0, n + 1)), replace=False)
        views[v, moved] = place(len(moved))
        radii[v, moved] = rng.choice([0.0, 0.02, 1 / 32, 0.3], len(moved))
        if n > 1 and rng.random() < 0.2:  # the focus agent where another one is
            views[v, focus[v]] = views[v, (focus[v] + 1) % n]
        else:
            views[v, focus[v]] = place(1)[0]
        radii[v, focus[v]] = 0.0 if rng.random() < 0.8 else 1 / 32
        present[v, focus[v]] = True
    weights = rng.choice([0.5, 1.0, 2.0], n) if lattice else rng.uniform(0.4, 1.6, n)
    return views, radii, focus, present, weights


@pytest.mark.parametrize("lattice", [False, True])
@pytest.mark.parametrize("kind", KINDS)
def test_one_pass_equals_one_focused_partition_per_view(kind, lattice):
    rng = np.random.default_rng(KINDS.index(kind) + 10 * lattice)
    for trial in range(12):
        views, radii, focus, present, weights = random_views(rng, lattice)
        check_against_per_view(views, kind, focus, weights, radii,
                               present=present if trial % 3 == 0 else None,
                               density=Uniform() if trial % 2 else MIX,
                               comm_range=0.5 if trial % 4 == 1 else None,
                               resolution=32 if lattice else 48)


@pytest.mark.parametrize("kind", KINDS)
def test_one_pass_over_the_threads_equals_the_per_view_path(kind, monkeypatch):
    """The threaded kernel (each view in one thread) gives the same bits as the serial one."""
    from covcon.sim import _partition
    monkeypatch.setattr(_partition, "PARALLEL_VIEWS", 1)
    rng = np.random.default_rng(100 + KINDS.index(kind))
    for trial in range(6):
        views, radii, focus, present, weights = random_views(rng, False)
        check_against_per_view(views, kind, focus, weights, radii,
                               present=present if trial % 3 == 0 else None,
                               density=MIX, resolution=48)


def test_one_pass_covers_every_case_of_a_cell():
    """Large discs over the focus agent (an empty cell), a focus agent alone in a big empty
    region (tiles it owns whole) and a crowd (pixel by pixel), at the default resolution."""
    rng = np.random.default_rng(7)
    n = 200
    p = rng.random((n, 2)) * 0.6
    p[0] = (0.9, 0.9)  # alone in the empty corner: a large cell
    views = np.repeat(p[None], 6, axis=0)
    radii = np.full((6, n), 0.01)
    radii[1] = 0.2  # everyone's disc holds its neighbours: empty cells
    focus = np.array([0, 1, 2, 0, 5, 7])
    radii[np.arange(6), focus] = 0.0
    w = rng.uniform(0.8, 1.2, n)
    for kind in ("gv", "gmw"):
        got = check_against_per_view(views, kind, focus, w, radii)
        assert got.mass[1] == 0.0 and got.mass[0] > 0.05 * MIX.integrate(SQUARE)


def test_one_pass_where_a_covering_agent_rules_the_focus_out_only_near_it():
    """gmw: the disc of a lighter agent holds the heavier focus agent, whose cell is then
    the far side of a curve (empty near itself): ruled out tile by tile, not everywhere."""
    p = np.array([[0.5, 0.5], [0.52, 0.5], [0.1, 0.9], [0.85, 0.15]])
    views = np.repeat(p[None], 3, axis=0)
    radii = np.array([[0.0, 0.05, 0.0, 0.01], [0.0, 0.05, 0.02, 0.0], [0.01, 0.05, 0.0, 0.0]])
    focus = np.array([0, 0, 0])
    w = np.array([2.0, 1.0, 1.2, 0.9])
    got = check_against_per_view(views, "gmw", focus, w, radii, density=Uniform())
    assert np.all(got.mass > 0.05)  # a large cell, away from the agent itself


def test_one_pass_keeps_the_exact_ties_with_the_one_agent_contesting_the_focus():
    """gmw: the disc of a heavier agent h holds the lighter focus f, so f is guaranteed
    nothing; yet where h's upper distance equals f's exactly, h owns the pixel tied with f
    (h first by index) and f gets half. On a 256-pixel raster with dyadic positions and
    radii the tie falls on pixel centres: one agent contesting the focus does not rule it
    out (two do)."""
    c = (np.array([56, 64]) + 0.5) / 256  # h, f on the row of pixel centres 128
    p = np.column_stack([c, np.full(2, 128.5 / 256)])
    views = p[None]
    radii = np.array([[40 / 256, 0.0]])  # u_h = d_h + 40/256 = 2 d_f at 48/256 from f
    got = check_against_per_view(views, "gmw", np.array([1]), np.array([1.0, 0.5]), radii,
                                 density=Uniform(), resolution=256)
    assert got.mass[0] > 0.0  # only the tied pixel centres


def test_view_cells_checks_its_input():
    v = np.full((2, 3, 2), 0.5)
    v[:, 1] = 0.2
    v[:, 2] = 0.8
    f = np.array([0, 1])
    with pytest.raises(ValueError, match="views must have shape"):
        view_cells(v[0], SQUARE, MIX, f)
    with pytest.raises(ValueError, match="focus"):
        view_cells(v, SQUARE, MIX, np.array([0, 3]))
    with pytest.raises(ValueError, match="radii must have shape"):
        view_cells(v, SQUARE, MIX, f, kind="gv", radii=np.zeros(3))
    with pytest.raises(ValueError, match="weights apply"):
        view_cells(v, SQUARE, MIX, f, weights=np.ones(3))
    with pytest.raises(ValueError, match="hold its focus"):
        view_cells(v, SQUARE, MIX, f, present=np.array([[False, True, True]] * 2))
    bad = v.copy()
    bad[1, 2] = (1.5, 0.5)
    with pytest.raises(ValueError, match="outside the field"):
        view_cells(bad, SQUARE, MIX, f)
    held = np.array([[True, True, False], [True, True, True]])
    bad[1, 2] = (0.8, 0.8)
    bad[0, 2] = (np.nan, np.nan)  # not held: never looked at
    got = view_cells(bad, SQUARE, MIX, f, present=held)
    assert np.all(np.isfinite(got.centroid))
    with pytest.raises(ValueError):
        got.mass[0] = 1.0


def fault_schedule_run(kind, seed, per_view_path, steps=8):
    """A team with faulty agents, asymmetric link delays and a fault schedule that changes
    between steps; returns what each step computed."""
    rng = np.random.default_rng(seed)
    n = 14
    field = Field.rectangle(0, 0, 10, 10)
    model = sim.make_model("double", v_max=2.0)
    agents = tuple(sim.AgentParams(id=f"a{i}", model=model, alpha=float(rng.uniform(0.5, 2)),
                                   health=float(rng.uniform(0.3, 1.0)),
                                   faulty=bool(rng.random() < 0.3),
                                   delay=float(rng.choice([0.1, 0.2, 0.3])))
                   for i in range(n))
    params = sim.Params(field=field, density=GaussianMixture([(3, 3), (7, 6)], sigma=1.5),
                        agents=agents, dt=0.05, kind=kind, resolution=96,
                        cost="weighted" if kind in ("mw", "gmw") else "half",
                        comm_range=6.0 if seed % 2 else None)
    state = sim.initial_state(params, rng.uniform(0.5, 9.5, (n, 2)))
    out = []
    for k in range(steps):
        if k % 3 == 1:  # the schedule: links with a different delay each way, faults on/off
            a, b = rng.choice(n, 2, replace=False)
            params = params.with_link(f"a{a}", f"a{b}", float(rng.choice([0.05, 0.15])))
            params = params.with_link(f"a{b}", f"a{a}", float(rng.choice([0.1, 0.25])))
            i = int(rng.integers(n))
            params = params.with_agent(f"a{i}", faulty=not params.agents[i].faulty)
        if k == 5:
            params = params.with_agent("a3", mode="hold")
        state = sim.step(state, None, params, per_view=per_view_path)
        obs = state.last
        out.append((state.positions, obs.centroid, obs.mass, dict(obs.metrics)))
    return out


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("seed", [1, 2])
def test_engine_one_pass_equals_the_per_view_path(kind, seed):
    fast = fault_schedule_run(kind, seed, False)
    ref = fault_schedule_run(kind, seed, True)
    for a, b in zip(fast, ref, strict=True):
        for x, y in zip(a[:3], b[:3], strict=True):
            np.testing.assert_array_equal(x, y)
        assert a[3].keys() == b[3].keys()
        for m in a[3]:
            assert a[3][m] == b[3][m] or (np.isnan(a[3][m]) and np.isnan(b[3][m])), m


@pytest.mark.parametrize("kind", ["gv", "gmw"])
@pytest.mark.parametrize("neighbours", [True, False])
def test_engine_one_pass_with_stale_external_poses(kind, neighbours):
    """A stale external agent (a disc for the others, exact for itself) on top of the
    delays, with 'neighbours' (each view holds the agents in range: the views in full) or
    without (the views from their delays)."""
    model = sim.make_model("single", v_max=1.0)
    agents = tuple(sim.AgentParams(id=f"a{i}", model=model, faulty=i in (2, 5), delay=0.2,
                                   external=i == 4, health=1.0 - 0.07 * i) for i in range(9))
    params = sim.Params(field=Field.rectangle(0, 0, 10, 10), density=Uniform(), agents=agents,
                        dt=0.1, kind=kind, comm_range=5.0 if neighbours else None,
                        limited="neighbours" if neighbours else "clip", resolution=64)
    start = np.random.default_rng(4).uniform(1, 9, (9, 2))
    runs = []
    for per in (False, True):
        s = sim.initial_state(params, start)
        obs = []
        for k in range(6):
            pose = sim.Pose(p=(5.0 + 0.1 * k, 5.0), age=0.3)
            s = sim.step(s, sim.Inputs(poses={"a4": pose}), params, per_view=per)
            obs.append((s.last.centroid, s.last.mass, s.last.metrics["neutral_mass"]))
        runs.append(obs)
    for (c0, m0, u0), (c1, m1, u1) in zip(*runs, strict=True):
        np.testing.assert_array_equal(c0, c1)
        np.testing.assert_array_equal(m0, m1)
        assert u0 == u1


def test_view_groups_come_in_the_order_of_np_unique():
    """The engine groups agents by their keys as rows of bytes: the same groups, in the same
    order (which decides the team's partition and the sums), as np.unique(axis=0)."""
    from covcon.sim._views import _byte_rows, _row_groups

    rng = np.random.default_rng(0)
    for trial in range(50):
        keys = rng.integers(0, 3 if trial % 2 else 300, (int(rng.integers(1, 40)), 1 + trial % 4))
        _, ref = np.unique(keys, axis=0, return_inverse=True)
        rank, groups = _row_groups(_byte_rows(keys))
        np.testing.assert_array_equal(rank, ref.ravel())
        for g, members in enumerate(groups):
            np.testing.assert_array_equal(members, np.flatnonzero(ref.ravel() == g))
