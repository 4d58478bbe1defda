"""The ROS 2 side of wavy_triangulation (rclpy): the live node, its parameters,
DDS profile, graph checks and the real-time bag player. Everything else in the package
stays free of rclpy; importing this subpackage needs a ROS 2 Jazzy rclpy.
"""
