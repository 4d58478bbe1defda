"""Bag input/output (rosbag2 directories with MCAP or SQLite storage, bare .mcap files)."""
from .reader import BagMessage, BagReadError, read_messages

__all__ = ['BagMessage', 'BagReadError', 'read_messages']
