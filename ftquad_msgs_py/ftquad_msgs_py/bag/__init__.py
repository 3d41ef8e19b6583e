"""MCAP bags in the rosbag2 (Jazzy) layout: writer, reader, loader into numpy arrays, and the
``bag_recorder`` and ``bag_player`` nodes. A bag is the topic contract at rest: the channels are the
topics and QoS of :mod:`ftquad_msgs_py.topics`, the loader returns the records of
:mod:`ftquad_msgs_py.records`.
"""
