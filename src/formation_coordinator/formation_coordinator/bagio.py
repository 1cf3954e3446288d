"""Kept for the modules that still import the bag reader from here: it lives in :mod:`formation_bag`.

Import ``read_bag``, ``topic_counts``, ``bag_complete`` and ``BagError`` from ``formation_bag``;
this module goes once analysis/command.py and the integration tests' helpers do.
"""

from formation_bag import BagError, BagMessage, bag_complete, read_bag, topic_counts

__all__ = ['BagError', 'BagMessage', 'bag_complete', 'read_bag', 'topic_counts']
