"""The outputs of wavy_triangulation, defined once for the live node and the bag replay (no ROS).

``topics``: the one table of output topics (name under the node's namespace, the name in a
replay's output bag, message type). ``layout``: the PointCloud2 layouts and the box colours.
``encoders``: one encoder per output giving the serialised CDR message, which the node publishes
(``publisher.publish(bytes)``) and the replay writes (``BagWriter.write_serialized``), so live and
replay outputs are the same bytes. ``marker_cdr``: the MarkerArray's numpy fast path.
``typestore``: the ROS 2 Jazzy typestore (rosbags) everything is serialised with.
"""
