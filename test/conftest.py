"""Test-session set-up shared by every test.

The ROS environment is fixed here, at import time, because pytest imports
this file before any test module, so before anything can import rclpy (the
middleware reads these variables when it starts):

* ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` always (the network rule), and
  no ``ROS_STATIC_PEERS``;
* a private ``ROS_DOMAIN_ID`` in 1..100 unless the caller set one, so that
  parallel runs by several people on one machine do not see each other;
* ``ROS_LOG_DIR`` in a temporary folder unless set (removed at the end);
* ``AMENT_PREFIX_PATH`` to this environment's prefix unless set.

``./run test`` sets the same variables; this file makes a bare ``pytest``
equally safe. It deliberately does not import rclpy itself: a test may check
that importing the core model does not pull rclpy in.
"""

import os
import random
import shutil
import sys
import tempfile

import pytest

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_STATIC_PEERS', None)
# What tools/env.sh sets; ament_index_python needs it, nothing else sets it.
os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)
os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(1, 100)))
_OWN_LOG_DIR = None
if not os.environ.get('ROS_LOG_DIR'):
    _OWN_LOG_DIR = tempfile.mkdtemp(prefix='acbb-ros-log-')
    os.environ['ROS_LOG_DIR'] = _OWN_LOG_DIR


def pytest_report_header(config):
    return (
        f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']} "
        f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE']} "
        f"ROS_LOG_DIR={os.environ['ROS_LOG_DIR']}"
    )


def pytest_unconfigure(config):
    if _OWN_LOG_DIR is not None:
        shutil.rmtree(_OWN_LOG_DIR, ignore_errors=True)


@pytest.fixture
def ros_context():
    """
    Yield an initialised ``rclpy.Context`` of its own, shut down afterwards.

    Pass it on (``rclpy.create_node(name, context=ros_context)``, an executor
    with ``context=ros_context``) so no test touches the global context.

    """
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)
