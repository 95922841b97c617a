"""One command source: the DAQ bridge applies the commands of one publisher only, without ROS.

Any process on the ROS domain can publish the command topic; a second controller started
by mistake would fight the first one on the rig. So the bridge is armed with exactly one
publisher of the command topic (:func:`arming_source`: its endpoint GID and node, as the
ROS graph shows them) and trips ``multiple_command_sources`` as soon as another one is
there (:func:`source_verdict`), whether it has sent anything yet or not.

What the node can see, and how often:

* the command subscription's **matched publishers** (``get_publisher_count``: a counter
  of the DDS reader, a few microseconds) — every sample. DDS delivers data only from a
  matched writer, so a second publisher's command comes after the count went up; the
  sample that would apply it trips instead (rclpy 7 of Jazzy gives no publisher GID per
  message: ``MessageInfo`` has stamps and sequence numbers only, ros2/rclpy#1465);
* the **ROS graph** (``get_publishers_info_by_topic``: endpoint GID, node name and
  namespace; tens of microseconds) — at arming, when the count goes up, and at 10 Hz:
  it names the second publisher's node (in the trip message and the diagnostics'
  ``command_sources``) and catches a publisher that replaced the armed one (same count,
  another GID). A node's name reaches the graph through its participant's discovery
  information, which can come after the DDS match: until then the node is unnamed
  (:data:`UNKNOWN_NODE`) and the GID stands for it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from hydro_daq.safety import Reason

__all__ = ["UNKNOWN_NODE", "Source", "arming_source", "describe", "node_name", "source_verdict"]

#: The node name of an endpoint whose node the graph does not know yet (rmw's).
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"


@dataclass(frozen=True)
class Source:
    """One publisher of the command topic.

    Attributes
    ----------
    gid : str
        Its endpoint GID, in hex.
    node : str
        Fully qualified name of its node (``/controller``); ``""`` while the graph does
        not know it.
    """

    gid: str
    node: str = ""

    @property
    def name(self) -> str:
        """The node, or the GID while the node is unknown."""
        return self.node or f"an unnamed node (gid {self.gid[:24]})"


def node_name(namespace: str, name: str) -> str:
    """Fully qualified node name; ``""`` for the graph's unknown node."""
    if not name or name == UNKNOWN_NODE:
        return ""
    return f"{namespace.rstrip('/')}/{name}"


def describe(sources: Sequence[Source], *, armed: Source | None = None) -> str:
    """The sources' names, comma separated; one whose node has the ``armed`` source's name
    (a second `hydro launch` on the domain) is told apart by its GID."""
    return ", ".join(f"another {s.node} (gid {s.gid[:24]})"
                     if armed is not None and s.node and s.node == armed.node else s.name
                     for s in sources)


def arming_source(publishers: Sequence[Source], matched: int, *,
                  topic: str) -> tuple[Source | None, str | None]:
    """The publisher to arm with, or why arming is refused.

    Parameters
    ----------
    publishers
        The command topic's publishers in the ROS graph.
    matched
        Publishers matched by the command subscription (may be ahead of the graph).
    topic
        The command topic (for the message).

    Returns
    -------
    source : Source or None
        The one publisher (``None`` when refused).
    refusal : str or None
        Why arming is refused: no publisher, or more than one.
    """
    count = max(len(publishers), matched)
    if count < 1:
        return None, f"arm() refused: nothing publishes {topic} (start the controller first)"
    if count > 1:
        unnamed = "" if len(publishers) >= count else (
            f"; {count - len(publishers)} not yet in the ROS graph")
        return None, (f"arm() refused: {count} publishers of {topic} ({describe(publishers)}"
                      f"{unnamed}): one command source only, stop the others "
                      f"({Reason.MULTIPLE_COMMAND_SOURCES.value})")
    if not publishers:
        return None, (f"arm() refused: the publisher of {topic} is not yet in the ROS graph "
                      f"(try again)")
    return publishers[0], None


def source_verdict(armed: Source, publishers: Sequence[Source], matched: int | None = None, *,
                   topic: str) -> str | None:
    """Why the armed bridge must trip for another command source, or ``None``.

    Parameters
    ----------
    armed
        The publisher the bridge was armed with.
    publishers
        The command topic's publishers in the ROS graph now.
    matched
        Publishers matched by the command subscription now (``None``: not known); more
        than one is a second source even before the graph names it.
    topic
        The command topic (for the message).
    """
    others = [s for s in publishers if s.gid != armed.gid]
    if others:
        return (f"{describe(others, armed=armed)} publishes {topic} besides the armed "
                f"{armed.name}: a second command source (its commands never reach an output)")
    if matched is not None and matched > 1:
        return (f"{matched} publishers of {topic} matched (armed with {armed.name}; the other "
                f"not yet in the ROS graph): a second command source")
    return None
