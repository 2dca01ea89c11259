"""The ROS 2 fixtures (tests/ros2_kit.py), and the tests here skipped where the ros2 extra is missing."""

from ros2_kit import fake_turtle, ros_domain, skip_without_ros2  # noqa: F401 (fixtures: pytest finds them here)


def pytest_collection_modifyitems(config, items):
    skip_without_ros2(items, "tests/ros2/")
