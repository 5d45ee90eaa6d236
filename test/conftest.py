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

import importlib.util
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


# --- the marker of tests that need ROS ------------------------------------------------------
# Tests that need ROS (rclpy, DDS, the nodes as processes) carry @pytest.mark.ros; these modules
# need it to import at all (pytestmark). Without ROS installed they are not collected, so
# `pytest -m "not ros"` runs the whole pure side on a plain `pip install .`.
ROS_ONLY_MODULES = (
    'test_node.py',
    'test_node_inputs.py',
    'test_topic_tools.py',
    'ros_harness.py',
    'test_qos.py',
    'test_recording_qos.py',
    'test_publish_clock.py',
    'test_lifecycle.py',
    'test_foxglove.py',
    'test_monitor_host.py',
    'test_failsafe_node.py',
)


def _have_ros():
    try:
        return importlib.util.find_spec('rclpy') is not None
    except (ImportError, ValueError):  # ValueError: blocked with sys.modules['rclpy'] = None
        return False


collect_ignore = [] if _have_ros() else list(ROS_ONLY_MODULES)


def pytest_configure(config):
    config.addinivalue_line('markers', 'ros: needs a ROS 2 installation (rclpy, DDS)')
    config.addinivalue_line(
        'markers', 'slow: minutes (a fresh venv install); run with ACBB_RUN_SLOW=1'
    )


def pytest_collection_modifyitems(config, items):
    run_slow = os.environ.get('ACBB_RUN_SLOW') == '1'
    for item in items:
        if item.get_closest_marker('slow') is not None and not run_slow:
            item.add_marker(pytest.mark.skip(reason='slow: set ACBB_RUN_SLOW=1 to run it'))


# --- the common bearings, defects, loads and models (built once per session) --------------
@pytest.fixture(scope='session')
def b218():
    """The paper's B218 bearing (Table 4), SI."""
    from acbb_ros.model.bearing import load_bearing

    return load_bearing('b218')


@pytest.fixture(scope='session')
def fig14():
    """The paper's Figure 14 defect (a = 3 mm, theta_b = 4 deg, H = 0.05 mm at 270 deg)."""
    from acbb_ros.model.defect import load_defect

    return load_defect('fig14')


@pytest.fixture(scope='session')
def paper_load():
    """The paper's operating load: Fx = Fy = 200 N, Fz = 1000 N."""
    from acbb_ros.model.solver import Load

    return Load(fx=200.0, fy=200.0, fz=1000.0)


@pytest.fixture(scope='session')
def b218_model(b218):
    """A healthy B218 with the default options (models hold no state between solves)."""
    from acbb_ros.model.solver import BearingModel

    return BearingModel(b218)


@pytest.fixture(scope='session')
def b218_fig14_model(b218, fig14):
    """The B218 with the Figure 14 defect, default options."""
    from acbb_ros.model.solver import BearingModel

    return BearingModel(b218, fig14)
