"""Tests in test/system run on the session's private ROS domain (test/conftest.py)."""
import pytest


@pytest.fixture(scope='session', autouse=True)
def _private_ros_domain(ros_domain):
    """Claim the private domain before any test here starts rclpy or a node process."""
