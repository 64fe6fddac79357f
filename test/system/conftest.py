"""Tests in test/system run on a private ROS domain per module (test/conftest.py)."""
import pytest


@pytest.fixture(scope='module', autouse=True)
def _private_ros_domain(ros_domain):
    """Claim the private domain before any test here starts rclpy or a node process."""
