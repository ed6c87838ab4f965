"""The drawing routes: ``GET /runs/{id}/density`` (the priority on a grid, with the version
the state's ``density_version`` names) and ``GET /runs/{id}/maps`` (a mission's summed
probability maps)."""

import numpy as np
import pytest

from covcon import sim


def one_peak(small: dict, mean=(6.5, 3.0), sigma=1.2) -> dict:
    return {**small, "density": {"peaks": [{"mean": list(mean), "sigma": sigma}]}}


def grid_xy(d: dict):
    x0, y0, x1, y1 = d["extent"]
    ny, nx = d["shape"]
    xs = x0 + (np.arange(nx) + 0.5) * (x1 - x0) / nx
    ys = y0 + (np.arange(ny) + 0.5) * (y1 - y0) / ny
    return xs, ys


def test_the_density_grid_peaks_at_the_peak_and_its_version_follows_edits(client, small):
    rid = client.post("/api/runs", json={"scenario": one_peak(small)}).json()["id"]
    st = client.get(f"/api/runs/{rid}/state").json()
    d = client.get(f"/api/runs/{rid}/density?pixels=50").json()
    assert d["version"] == st["density_version"] >= 1 and d["kind"] == "GaussianMixture"
    assert d["extent"] == [0, 0, 10, 10] and d["shape"] == [50, 50]
    v = np.array(d["values"], dtype=float)
    iy, ix = np.unravel_index(np.nanargmax(v), v.shape)
    xs, ys = grid_xy(d)
    assert abs(xs[ix] - 6.5) <= 0.2 and abs(ys[iy] - 3.0) <= 0.2  # a pixel is 0.2 m
    assert d["max"] == pytest.approx(np.nanmax(v))
    # the values are the density's own (source normalisation: 1 / (sigma sqrt(2 pi)))
    d2 = (xs[ix] - 6.5) ** 2 + (ys[iy] - 3) ** 2
    assert v[iy, ix] == pytest.approx(np.exp(-d2 / (2 * 1.44)) / (1.2 * np.sqrt(2 * np.pi)))
    # a step or another edit is not a new density
    assert client.post(f"/api/runs/{rid}/step", json={"steps": 3}).status_code == 200
    assert client.patch(f"/api/runs/{rid}/agents/a0", json={"health": 0.5}).status_code == 200
    assert client.get(f"/api/runs/{rid}/state").json()["density_version"] == d["version"]
    assert client.get(f"/api/runs/{rid}/density?pixels=50").json()["version"] == d["version"]
    # moving the peak is
    r = client.put(f"/api/runs/{rid}/density",
                   json={"peaks": [{"mean": [2, 8], "sigma": 1.0, "weight": 1.0}]})
    assert r.status_code == 200 and r.json()["density_version"] == d["version"] + 1
    d2 = client.get(f"/api/runs/{rid}/density?pixels=50").json()
    assert d2["version"] == d["version"] + 1
    v2 = np.array(d2["values"], dtype=float)
    iy, ix = np.unravel_index(np.nanargmax(v2), v2.shape)
    assert abs(xs[ix] - 2) <= 0.2 and abs(ys[iy] - 8) <= 0.2
    # a reset brings the scenario's density back: a new version again
    assert client.post(f"/api/runs/{rid}/reset").status_code == 200
    d3 = client.get(f"/api/runs/{rid}/density?pixels=50").json()
    assert d3["version"] == d["version"] + 2
    assert np.nanargmax(np.array(d3["values"], dtype=float)) == np.nanargmax(v)


def test_the_density_grid_is_null_outside_the_field_and_in_obstacles(client, small):
    sc = {**one_peak(small), "field": {"polygon": [[0, 0], [10, 0], [10, 5], [0, 5]],
                                       "obstacles": [[[4, 1], [6, 1], [6, 3], [4, 3]]]}}
    sc["agents"] = [{"id": f"a{i}", "model": "double", "p": [1 + 2 * i, 4]} for i in range(4)]
    rid = client.post("/api/runs", json={"scenario": sc})
    assert rid.status_code == 201, rid.text
    d = client.get(f"/api/runs/{rid.json()['id']}/density?pixels=20").json()
    assert d["extent"] == [0, 0, 10, 5] and d["shape"] == [10, 20]  # square pixels
    v = d["values"]
    assert v[4][10] is None  # (10.25 .. , 4.5 ...): x 5.25, y 2.25: in the obstacle
    assert v[0][0] is not None and v[9][19] is not None


@pytest.mark.parametrize("query", ["pixels=7", "pixels=513", "pixels=abc", "pixels=1.5"])
def test_bad_density_queries_are_422(client, small, query):
    rid = client.post("/api/runs", json={"scenario": small}).json()["id"]
    r = client.get(f"/api/runs/{rid}/density?{query}")
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["query", "pixels"]


def test_unknown_runs_and_plain_runs_have_no_maps(client, small):
    assert client.get("/api/runs/nope/density").status_code == 404
    assert client.get("/api/runs/nope/maps").status_code == 404
    rid = client.post("/api/runs", json={"scenario": small}).json()["id"]
    r = client.get(f"/api/runs/{rid}/maps")
    assert r.status_code == 404 and "not a search mission" in r.text


def test_a_missions_maps_and_priority_follow_its_search_version(client):
    sc = sim.load_preset("ch6-lab").with_overrides({"search.start_delay": 1.0})
    body = sc.model_dump(mode="json", by_alias=True)
    rid = client.post("/api/runs", json={"scenario": body, "seed": 3}).json()["id"]
    st = client.get(f"/api/runs/{rid}/state").json()
    m0 = client.get(f"/api/runs/{rid}/maps").json()
    assert m0["version"] == st["search"]["version"] == 0
    ny, nx = m0["shape"]
    assert (ny, nx) == (sc.search.ny, sc.search.nx) and len(m0["values"]) == ny
    # each real target's map holds one expected target
    assert np.sum(m0["values"]) == pytest.approx(len(st["search"]["targets"]), rel=1e-6)
    d0 = client.get(f"/api/runs/{rid}/density?pixels=64").json()
    assert d0["kind"] == "GridDensity" and d0["version"] == st["density_version"]
    assert client.post(f"/api/runs/{rid}/step", json={"steps": 5}).status_code == 200
    st5 = client.get(f"/api/runs/{rid}/state").json()
    assert st5["search"]["version"] == 0 and st5["density_version"] == d0["version"]
    assert client.post(f"/api/runs/{rid}/step", json={"steps": 10}).status_code == 200
    st = client.get(f"/api/runs/{rid}/state").json()
    assert st["search"]["version"] > 0 and st["density_version"] > d0["version"]
    m = client.get(f"/api/runs/{rid}/maps").json()
    assert m["version"] == st["search"]["version"]
    assert np.sum(m["values"]) == pytest.approx(len(st["search"]["targets"]), rel=1e-6)
    d = client.get(f"/api/runs/{rid}/density?pixels=64").json()
    assert d["version"] == st["density_version"] and d["kind"] == "GridDensity"


def test_a_uniform_density_is_one_value_inside_the_field(client, small):
    sc = {**small, "density": {"kind": "uniform"}}
    rid = client.post("/api/runs", json={"scenario": sc}).json()["id"]
    d = client.get(f"/api/runs/{rid}/density?pixels=16").json()
    assert d["kind"] == "Uniform" and d["max"] > 0
    assert {v for row in d["values"] for v in row} == {d["max"]}
