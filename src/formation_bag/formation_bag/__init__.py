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
  a codec of its serialized CDR.

Imports mcap, rosbags and yaml; never rclpy. The names below are importable from here, each
module loaded when one of its names is first used (``__getattr__``): a node that only needs a
message's definition (the live view) loads :mod:`.msgtypes`, not the writer, the reader and mcap.
"""

from __future__ import annotations

import importlib

#: module (of this package) -> the names it defines that are importable from here.
_MODULES = {
    'errors': ('BagError', 'BagReadError', 'BagWriteError', 'NotABagError'),
    'mcap_walk': ('FileReport', 'LostChunk', 'McapWalk', 'RawMessage', 'RawTopic', 'is_whole_mcap'),
    'metadata': ('METADATA_FILE', 'ROSBAG2_VERSION', 'TopicMetadata', 'looks_like_bag', 'metadata_topics',
                 'normalize_qos', 'read_metadata', 'split_index', 'storage_files', 'write_atomically'),
    'msgtypes': ('CdrCodec', 'message_class', 'message_definition', 'split_type'),
    'reader': ('BagMessage', 'FileGap', 'FileSpan', 'bag_complete', 'file_gaps', 'file_spans', 'iter_raw_messages',
               'read_bag', 'topic_counts'),
    'repair': ('BagReport', 'TopicReport', 'format_report', 'inspect_bag', 'open_raw', 'repair_bag'),
    'writer': ('BagFile', 'BagTopic', 'Rosbag2McapWriter', 'check_output'),
}
_MODULE_OF = {name: module for module, names in _MODULES.items() for name in names}

__all__ = [name for names in _MODULES.values() for name in names]


def __getattr__(name: str):
    if name in _MODULES:                                # a module of the package, as a plain import would give
        return importlib.import_module(f'.{name}', __name__)
    if name in _MODULE_OF:
        value = getattr(importlib.import_module(f'.{_MODULE_OF[name]}', __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
