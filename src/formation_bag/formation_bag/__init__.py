"""rosbag2 (metadata version 9, MCAP) bags without ROS.

Modules, each with one job:

* :mod:`.errors`: :class:`BagError` and its subclasses, the only exceptions raised here.
* :mod:`.metadata`: metadata.yaml (read, write atomically), QoS in the version-9 form, and which
  storage files a bag consists of, in order.
* :mod:`.mcap_walk`: the walker of MCAP files that may be damaged, and the topics of channels.
* :mod:`.writer`: :class:`Rosbag2McapWriter`: crash-safe flushes, splits, continuing a bag.
* :mod:`.reader`: messages (serialized or decoded with the bag's own definitions), counts, and
  the time gaps between a bag's files.
* :mod:`.repair`: what a damaged bag lost, and a complete copy of what it still holds.
* :mod:`.msgtypes`: a type's ``ros2msg`` definition from the ament index, its Python class, and
  a decoder of its serialized CDR.

Imports mcap, rosbags and yaml; never rclpy.
"""

from .errors import BagError, BagReadError, BagWriteError, NotABagError
from .mcap_walk import FileReport, LostChunk, McapWalk, RawMessage, RawTopic, is_whole_mcap
from .metadata import (METADATA_FILE, ROSBAG2_VERSION, TopicMetadata, looks_like_bag, metadata_topics,
                       normalize_qos, read_metadata, split_index, storage_files, write_atomically)
from .msgtypes import CdrDecoder, message_class, message_definition, split_type
from .reader import (BagMessage, FileGap, FileSpan, bag_complete, file_gaps, file_spans, iter_raw_messages,
                     read_bag, topic_counts)
from .repair import BagReport, TopicReport, format_report, inspect_bag, open_raw, repair_bag
from .writer import BagFile, BagTopic, Rosbag2McapWriter, check_output

__all__ = [
    'BagError', 'BagReadError', 'BagWriteError', 'NotABagError',
    'FileReport', 'LostChunk', 'McapWalk', 'RawMessage', 'RawTopic', 'is_whole_mcap',
    'METADATA_FILE', 'ROSBAG2_VERSION', 'TopicMetadata', 'looks_like_bag', 'metadata_topics', 'normalize_qos',
    'read_metadata', 'split_index', 'storage_files', 'write_atomically',
    'CdrDecoder', 'message_class', 'message_definition', 'split_type',
    'BagMessage', 'FileGap', 'FileSpan', 'bag_complete', 'file_gaps', 'file_spans', 'iter_raw_messages',
    'read_bag', 'topic_counts',
    'BagReport', 'TopicReport', 'format_report', 'inspect_bag', 'open_raw', 'repair_bag',
    'BagFile', 'BagTopic', 'Rosbag2McapWriter', 'check_output',
]
