"""The schema text of our bags, held against rosbag2's own layout rules."""

import re

import pytest
from dmr_common.topics import TOPICS

from dmr_bringup.bag import PRIMITIVES, SEPARATOR, message_definition


@pytest.mark.parametrize("type_name", sorted({t.type for t in TOPICS.values()}))
def test_every_field_type_has_its_section_named_as_the_field_spells_it(type_name):
    text = message_definition(type_name)
    sections = text.split(f"\n{SEPARATOR}\n")
    names = [s.split("\n", 1)[0].removeprefix("MSG: ") for s in sections[1:]]
    assert all(s.startswith("MSG: ") for s in sections[1:]) and len(set(names)) == len(names)
    assert not any("/msg/" in n for n in names)  # rosbag2 writes `MSG: std_msgs/Header`
    pkg = type_name.split("/")[0]
    for section, context in zip(sections, [pkg, *(n.split("/")[0] for n in names)]):
        for field_type in re.findall(
            r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+", section.split("\n", 1)[1] if section.startswith("MSG: ") else section
        ):
            if field_type not in PRIMITIVES:
                assert (field_type if "/" in field_type else f"{context}/{field_type}") in names, (type_name, field_type)


def test_odometry_as_rosbag2_writes_it():
    # depth first, each level's dependencies in sorted order, each written once
    names = re.findall(r"^MSG: (\S+)$", message_definition("nav_msgs/msg/Odometry"), re.M)
    assert names == [
        "geometry_msgs/PoseWithCovariance",
        "geometry_msgs/Pose",
        "geometry_msgs/Point",
        "geometry_msgs/Quaternion",
        "geometry_msgs/TwistWithCovariance",
        "geometry_msgs/Twist",
        "geometry_msgs/Vector3",
        "std_msgs/Header",
        "builtin_interfaces/Time",
    ]
