"""The Fast DDS default profile of the suite's processes (wip_ros.discovery): what it changes.

How much sooner the processes find each other is measured, not asserted: the bring-up of a
one-period lockstep run in benchmarks/bench_startup.py.
"""
from xml.etree import ElementTree

from wip_bringup.bringup import child_env
from wip_ros import discovery

NS = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def test_the_profile_changes_only_the_initial_announcements():
    root = ElementTree.parse(discovery.PROFILE).getroot()
    (participant,) = root.findall("f:participant", NS)
    assert participant.get("is_default_profile") == "true"
    found = [e.tag.split("}")[1] for e in participant.iter()]
    # Nothing about transports, locators or peers: ROS_AUTOMATIC_DISCOVERY_RANGE keeps those.
    assert found == ["participant", "rtps", "builtin", "discovery_config", "initialAnnouncements",
                     "count", "period", "nanosec", "leaseAnnouncement", "sec", "nanosec"]
    ann = participant.find(".//f:initialAnnouncements", NS)
    assert int(ann.find("f:count", NS).text) == 40
    assert int(ann.find("f:period/f:nanosec", NS).text) == 50_000_000
    lease = participant.find(".//f:leaseAnnouncement", NS)
    assert (int(lease.find("f:sec", NS).text), int(lease.find("f:nanosec", NS).text)) == \
        (0, 500_000_000)


def test_it_is_the_default_unless_the_user_gives_a_profile(monkeypatch):
    env = {}
    discovery.use_profile(env)
    assert env == {discovery.VARIABLE: discovery.PROFILE}
    mine = {discovery.VARIABLE: "/robot/fastdds.xml"}
    discovery.use_profile(mine)
    assert mine == {discovery.VARIABLE: "/robot/fastdds.xml"}
    monkeypatch.delenv(discovery.VARIABLE, raising=False)
    assert child_env()[discovery.VARIABLE] == discovery.PROFILE
    monkeypatch.setenv(discovery.VARIABLE, "/robot/fastdds.xml")
    assert child_env()[discovery.VARIABLE] == "/robot/fastdds.xml"
