"""``GET /api/vocabulary``: every choice the console offers, from the engine's registries."""

from covcon import sim
from covcon.server import _vocab as V


def test_the_vocabulary_lists_each_registry(client):
    r = client.get("/api/vocabulary")
    assert r.status_code == 200, r.text
    voc = r.json()
    kinds = {k["name"]: k for k in voc["partition_kinds"]}
    assert list(kinds) == list(sim.PARTITION_KINDS)
    assert kinds["gmw"] == {"name": "gmw", "label": sim.PARTITIONS["gmw"].label,
                            "equation": "[4.9]", "weighted": True, "guaranteed": True,
                            "certain": "mw"}
    assert kinds["gv"]["certain"] == "voronoi" and not kinds["gv"]["weighted"]
    assert kinds["voronoi"]["guaranteed"] is False
    assert [law["name"] for law in voc["laws"]] == list(sim.LAW_KINDS)
    assert all(law["label"] for law in voc["laws"])
    assert voc["controllers"] == list(sim.CONTROLLER_KINDS)
    assert voc["limited"] == list(sim.LIMITED_KINDS)
    models = {m["name"]: m for m in voc["models"]}
    assert list(models) == list(sim.MODEL_NAMES)
    assert models["quadrotor"]["airborne"] and not models["unicycle"]["airborne"]
    assert models["unicycle"]["command"] == "unicycle"
    assert models["double"]["command"] == "acceleration"
    assert [m for m in models if models[m]["agent"]] == list(V.AGENT_MODELS)
    assert voc["speeds"][-1] == "max" and voc["max_speed"] == 1000
    assert voc["statuses"] == list(V.RUN_STATUSES)
    profiles = {p["name"]: p for p in voc["ros2_profiles"]}
    assert list(profiles) == list(sim.ROS2_PROFILES)
    for name, p in profiles.items():  # the server's profiles read and send what sim allows
        assert tuple(p["pose_types"]) == sim.ROS2_POSE_TYPES[name]
        assert tuple(p["setpoints"]) == sim.ROS2_SETPOINTS[name]
    assert profiles["px4"]["convention"] == "ned" and profiles["px4"]["rate_hz"] >= 2
    assert voc["ros2_dialects"] == list(sim.ROS2_DIALECTS)
    assert voc["ros2_distros"] == list(sim.ROS2_DISTROS)


def test_every_offered_speed_is_accepted(client):
    rid = client.post("/api/runs", json={"preset": "ch3-s1"}).json()["id"]
    for speed in client.get("/api/vocabulary").json()["speeds"]:
        r = client.put(f"/api/runs/{rid}/speed", json={"speed": speed})
        assert r.status_code == 200, (speed, r.text)


def test_traits_agree_with_what_partition_accepts():
    """A kind takes weights / radii exactly when its traits say so."""
    import numpy as np
    field = sim.Field.rectangle(0, 0, 1, 1)
    p = np.array([[0.2, 0.3], [0.7, 0.6], [0.4, 0.8]])
    for t in sim.PARTITIONS.values():
        for arg, allowed in (("weights", t.weighted), ("radii", t.guaranteed)):
            kw = {arg: np.full(3, 0.9 if arg == "weights" else 0.01)}
            try:
                sim.partition(p, field, sim.Uniform(), kind=t.name, resolution=32, **kw)
                ok = True
            except ValueError:
                ok = False
            assert ok == allowed, (t.name, arg)
        assert t.needs == ("weights",) * t.weighted + ("radii",) * t.guaranteed
    assert sim.partition_kinds(guaranteed=True) == ("gv", "gmw")
    try:
        sim.partition_traits("hexagon")
    except ValueError as e:
        assert "voronoi, mw, gv, gmw" in str(e)
    else:
        raise AssertionError("an unknown kind is refused")
