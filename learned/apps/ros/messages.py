"""The ``people_msgs/People`` and ``people_msgs/Person`` classes, generated with genpy when first needed.

Neither Debian nor PyPI packages the ROS people stack's messages, so the node ships their definitions
(``msg/People.msg``, ``msg/Person.msg``, as released upstream) and builds the classes at start with
``genpy.dynamic`` (what rosbag does for types it does not know), with the installed ``geometry_msgs/Point``
and ``std_msgs/Header`` definitions. The MD5 sums are checked against the upstream ones, so a real tracker's
``/people`` topic connects.
"""
from __future__ import annotations

import functools
from pathlib import Path

MSG_DIR = Path(__file__).resolve().parent / "msg"
UPSTREAM_MD5 = {"people_msgs/People": "18722f4b8db20cc2369740732357847b",
                "people_msgs/Person": "0b7c0818b76476f3863bd13f4d59f8df"}
"""The sums of the released people_msgs (the same in its C++, Lisp, Java and C# generated code)."""


@functools.lru_cache(maxsize=1)
def people_classes() -> tuple[type, type]:
    """``(People, Person)``.

    Raises:
        RuntimeError: the generated MD5 sums differ from upstream (the definitions were changed).
    """
    import genpy.dynamic
    from geometry_msgs.msg import Point
    from std_msgs.msg import Header

    rule = "\n" + "=" * 80 + "\n"
    text = ((MSG_DIR / "People.msg").read_text(encoding="utf-8")
            + rule + "MSG: people_msgs/Person\n" + (MSG_DIR / "Person.msg").read_text(encoding="utf-8")
            + rule + "MSG: geometry_msgs/Point\n" + Point._full_text
            + rule + "MSG: std_msgs/Header\n" + Header._full_text)
    classes = genpy.dynamic.generate_dynamic("people_msgs/People", text)
    for name, md5 in UPSTREAM_MD5.items():
        if classes[name]._md5sum != md5:
            raise RuntimeError(f"{name}: generated MD5 {classes[name]._md5sum}, upstream {md5}")
    return classes["people_msgs/People"], classes["people_msgs/Person"]


def people_message(t: float, detections: dict, frame_id: str = "map"):
    """A ``people_msgs/People`` stamped ``t`` (s) with one ``Person`` per ``{track id: (x, y)}`` entry: what a
    tracker publishes (the node's tests, `bench.ros_replay`)."""
    import genpy

    People, Person = people_classes()
    msg = People()
    msg.header.frame_id, msg.header.stamp = frame_id, genpy.Time.from_sec(t)
    for name, (x, y) in detections.items():
        person = Person(name=str(name))
        person.position.x, person.position.y = float(x), float(y)
        msg.people.append(person)
    return msg
