"""hydro_bag: rosbag2 bags (version 9, MCAP) of hydro-servo, through rosbags.

The project has no ``ros2 bag``; this package does its work in plain Python:

* :class:`BagWriter` (:mod:`hydro_bag.writer`) records serialized CDR messages kill-safe;
* :func:`reindex` (:mod:`hydro_bag.reindex`) repairs a bag whose recorder was killed;
* :class:`BagReader`, :func:`bag_info` (:mod:`hydro_bag.reader`) and :func:`read_arrays`
  (:mod:`hydro_bag.arrays`) read it back: messages in log-time order, a summary, numpy arrays;
* :func:`check_stamps` (:mod:`hydro_bag.stamps`) finds samples missing from the 1 kHz grid;
* :func:`write_records_bag` (:mod:`hydro_bag.from_records`) writes 1 kHz records (``hydro
  simulate``'s) as the graph's messages, serialized by rosbags' typestore;
* ``recorder_node`` and ``player_node`` are the graph's recorder and player, and
  :mod:`hydro_bag.commands` is ``hydro bag``.

Importing this package (or any module but the two nodes) does not import rclpy.
"""

from hydro_bag.arrays import TopicArrays, read_arrays
from hydro_bag.format import (
    BAG_VERSION,
    DEFAULT_FLUSH_EVERY,
    DEFAULT_FLUSH_PERIOD_NS,
    BagError,
    jazzy_typestore,
)
from hydro_bag.from_records import write_records_bag
from hydro_bag.qos import qos_fields, qos_profile, qos_text
from hydro_bag.reader import BagInfo, BagMessage, BagReader, TopicSummary, bag_info
from hydro_bag.reindex import ReindexReport, reindex
from hydro_bag.stamps import Gap, StampReport, check_stamps
from hydro_bag.writer import BagWriter
from hydro_msgs_py.units import SAMPLE_PERIOD_NS

__all__ = [
    "BAG_VERSION",
    "DEFAULT_FLUSH_EVERY",
    "DEFAULT_FLUSH_PERIOD_NS",
    "SAMPLE_PERIOD_NS",
    "BagError",
    "BagInfo",
    "BagMessage",
    "BagReader",
    "BagWriter",
    "Gap",
    "ReindexReport",
    "StampReport",
    "TopicArrays",
    "TopicSummary",
    "bag_info",
    "check_stamps",
    "jazzy_typestore",
    "qos_fields",
    "qos_profile",
    "qos_text",
    "read_arrays",
    "reindex",
    "write_records_bag",
]
