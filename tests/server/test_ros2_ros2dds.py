"""The zenoh-bridge-ros2dds dialect (covcon.server.ros2._ros2dds): a ROS topic's key, with and
without the bridge's ``namespace`` option (its DEFAULT_CONFIG.json5: the namespace is added to
every routed interface, absolute ones such as ``/tf`` included)."""

import pytest

from covcon.server.ros2._ros2dds import CDR_LE_HEADER, data_key, split_key


@pytest.mark.parametrize(("topic", "ns", "key"), [
    ("/cf1/pose", None, "cf1/pose"),
    ("/cf1/pose", "/", "cf1/pose"),
    ("/cf1/pose", "", "cf1/pose"),
    ("/cmd_vel", None, "cmd_vel"),
    ("/cf1/pose", "/bot1", "bot1/cf1/pose"),
    ("/cf1/pose", "bot1", "bot1/cf1/pose"),
    ("/cf1/pose", "/bot1/", "bot1/cf1/pose"),
    ("/tf", "/fleet/bot1", "fleet/bot1/tf"),
    ("/rosout", "/bot1", "bot1/rosout"),
])
def test_keys(topic, ns, key):
    assert data_key(topic, ns) == key
    assert split_key(key, ns) == topic


@pytest.mark.parametrize(("topic", "ns"), [
    ("cf1/pose", None), ("/", None), ("/a//b", None), ("/a/", None), ("/a/*", None),
    ("/a", "/b//c"), ("/a", "/b*"), ("/a%b", None),
])
def test_bad_names(topic, ns):
    with pytest.raises(ValueError):
        data_key(topic, ns)


def test_split_key_outside_namespace():
    with pytest.raises(ValueError):
        split_key("other/cf1/pose", "/bot1")
    with pytest.raises(ValueError):
        split_key("bot1/", "/bot1")
    with pytest.raises(ValueError):
        split_key("", None)


def test_payload_header():
    assert CDR_LE_HEADER == bytes([0, 1, 0, 0])
