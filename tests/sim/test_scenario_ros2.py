"""The scenario's ROS 2 links and map frame: pure data the engine ignores, checked once at
the edge (an agent with a link is external; a link fits its profile; one vehicle, one agent)."""

from __future__ import annotations

import pytest

from covcon import sim

FIELD = {"rectangle": [0, 0, 10, 10]}


def scenario(*agents, **extra):
    return sim.parse_scenario({"field": FIELD, "agents": list(agents), **extra})


def test_a_linked_agent_is_external_and_its_defaults_come_from_the_profile():
    sc = scenario({"model": "unicycle", "ros2": {"namespace": "/tb1", "profile": "twist"}},
                  {"model": "single"})
    a, b = sc.agents
    assert a.source == "external" and b.source == "simulated" and b.ros2 is None
    assert a.ros2.dialect == "rmw_zenoh" and a.ros2.domain_id == 0
    assert a.ros2.pose_kind == "Odometry" and a.ros2.setpoint_kind == "velocity"
    assert sc.frame == sim.FrameSpec()  # identity, ENU, frame_id map
    params, _, _ = sim.build(sc)
    assert [p.external for p in params.agents] == [True, False]


@pytest.mark.parametrize(("link", "extra", "says"), [
    ({"namespace": "tb1", "profile": "twist"}, {}, "namespace"),
    ({"namespace": "/tb1", "profile": "drone"}, {}, "profile"),
    ({"namespace": "/cf1", "profile": "px4", "pose_type": "Odometry"}, {}, "reads"),
    ({"namespace": "/cf1", "profile": "twist", "setpoint": "position"}, {}, "sends"),
    ({"namespace": "/cf1", "profile": "twist", "bridge_namespace": "/b"}, {}, "ros2dds"),
    ({"namespace": "/cf1", "profile": "twist", "domain_id": 233}, {}, "domain_id"),
    ({"namespace": "/cf1", "profile": "twist"}, {"source": "simulated"}, "external"),
])
def test_a_bad_link_is_refused_naming_what_is_wrong(link, extra, says):
    with pytest.raises(sim.ScenarioError) as err:
        scenario({"ros2": link, **extra})
    assert says in str(err.value)


def test_two_agents_on_one_vehicle_are_refused_but_other_domains_are_other_vehicles():
    one = {"namespace": "/cf1", "profile": "crazyswarm2"}
    with pytest.raises(sim.ScenarioError, match="same ROS 2 vehicle"):
        scenario({"ros2": one}, {"ros2": {**one, "profile": "twist_stamped"}})
    sc = scenario({"ros2": one}, {"ros2": {**one, "domain_id": 1}},
                  {"ros2": {**one, "dialect": "ros2dds"}})
    assert len({a.ros2.vehicle for a in sc.agents}) == 3


def test_a_frame_is_finite_and_its_convention_known():
    assert scenario({}, frame={"x": 1, "yaw": 1.5, "convention": "ned"}).frame.convention == "ned"
    for bad in ({"x": float("inf")}, {"convention": "nwu"}, {"frame_id": "a b"}):
        with pytest.raises(sim.ScenarioError):
            scenario({}, frame=bad)
