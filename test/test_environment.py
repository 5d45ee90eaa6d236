"""Smoke tests of the environment: ROS from the wheels, and the install."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from acbb_ros.paths import config_dir

REPO = Path(__file__).resolve().parent.parent

# A fresh interpreter needs about 1 s (ROS wheels' re-exec included); this
# leaves room for a loaded machine.
SUBPROCESS_TIMEOUT_S = 60


def test_ros_environment_is_private_and_loopback():
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert 'ROS_STATIC_PEERS' not in os.environ
    # 232 is the largest domain id Fast DDS's default port mapping allows.
    assert 0 <= int(os.environ['ROS_DOMAIN_ID']) <= 232
    assert Path(os.environ['ROS_LOG_DIR']).is_dir()


@pytest.mark.ros
def test_rclpy_init_and_shutdown_in_fresh_context():
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    try:
        assert context.ok()
        node = rclpy.create_node('acbb_environment_check', context=context)
        try:
            assert node.get_name() == 'acbb_environment_check'
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    assert not context.ok()


@pytest.mark.ros
def test_ros_context_fixture(ros_context):
    assert ros_context.ok()


@pytest.mark.ros
def test_message_packages_import():
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from geometry_msgs.msg import WrenchStamped
    from std_msgs.msg import Float64MultiArray
    from visualization_msgs.msg import Marker, MarkerArray

    assert DiagnosticStatus.ERROR == b'\x02'
    assert DiagnosticArray().status == []
    assert WrenchStamped().wrench.force.z == 0.0
    assert list(Float64MultiArray(data=[1.0, 2.0]).data) == [1.0, 2.0]
    assert MarkerArray(markers=[Marker()]).markers[0].type == Marker.ARROW


def test_config_dir_holds_bearings():
    directory = config_dir()
    assert directory.is_absolute()
    assert (directory / 'bearings').is_dir()


def test_installed_package_finds_its_config_without_the_tree():
    """The wheel installed by tools/setup-env carries config/ itself."""
    probe = 'import acbb_ros.paths as p; print(p.__file__); print(p.config_dir())'
    env = {
        key: value
        for key, value in os.environ.items()
        if key not in ('PYTHONPATH', 'AMENT_PREFIX_PATH')
    }
    # cwd outside the tree, so the installed copy is imported, not ./acbb_ros.
    result = subprocess.run(
        [sys.executable, '-c', probe],
        cwd=Path(sys.prefix),
        env=env,
        capture_output=True,
        text=True,
        timeout=SUBPROCESS_TIMEOUT_S,
    )
    assert result.returncode == 0, (
        'acbb_ros is not installed in this environment (run tools/setup-env): ' + result.stderr
    )
    module_file, directory = map(Path, result.stdout.split())
    assert module_file.parent != REPO / 'acbb_ros'
    assert 'site-packages' in module_file.parts
    assert directory == module_file.parent / 'bundled_config'
    installed = sorted(p.name for p in (directory / 'bearings').glob('*.yaml'))
    source = sorted(p.name for p in (REPO / 'config' / 'bearings').glob('*.yaml'))
    assert installed == source, 'installed copy is stale: run tools/setup-env'


@pytest.mark.ros
def test_ros_share_layout_is_installed():
    """The ament marker, package.xml and share/config for colcon-style use."""
    prefix = Path(sys.prefix)
    marker = prefix / 'share/ament_index/resource_index/packages/acbb_ros'
    if not marker.exists():
        pytest.fail(f'{marker} missing: run tools/setup-env')
    assert (prefix / 'share/acbb_ros/package.xml').is_file()
    assert (prefix / 'share/acbb_ros/config/bearings').is_dir()
    from ament_index_python.packages import get_package_share_directory

    assert Path(get_package_share_directory('acbb_ros')) == prefix / 'share/acbb_ros'
