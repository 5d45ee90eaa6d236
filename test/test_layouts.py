"""The viewer layouts in config/layouts/ parse and name what the node publishes.

The RViz config, the Foxglove and PlotJuggler layouts and the diagnostic_aggregator
analyzers are checked against the topic contract (acbb_ros/monitor/contract.py) and
against the value names of the JointState outputs (a layout that plots
``position[16]`` must get ball 3's outer contact force).
"""

import json
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import yaml

from acbb_ros.diagnosis.fault import diagnose
from acbb_ros.monitor.contract import NODE_NAME, PUBLISHED_TYPES
from acbb_ros.monitor.core import STIFFNESS_NAMES, _ball_names, fault_record
from acbb_ros.monitor.settings import SETTINGS

ROOT = Path(__file__).resolve().parent.parent
LAYOUTS = ROOT / 'config' / 'layouts'
#: The namespace the layouts are written for (launch/spindle.launch.xml's first bearing).
NAMESPACE = '/spindle/front'
#: B218 has 16 balls.
BALLS = 16


def _names(topic):
    """Value names, in order, of a JointState output."""
    if topic == 'fault':
        # A real diagnosis (of noise), so the names are those the node publishes.
        noise = np.random.default_rng(0).normal(size=20000)
        return fault_record(diagnose(noise, 20000.0, 200.0, 6.88))[0]
    if topic == 'ball_states':
        return list(_ball_names(BALLS))
    if topic == 'stiffness':
        return list(STIFFNESS_NAMES)
    raise AssertionError(topic)


def _relative(topic):
    if topic.startswith('/diagnostics'):
        return '/diagnostics'
    assert topic.startswith(NAMESPACE + '/'), topic
    return topic[len(NAMESPACE) + 1 :]


def test_rviz_config_shows_the_markers_in_the_node_frame():
    config = yaml.safe_load((LAYOUTS / 'bearing.rviz').read_text())
    manager = config['Visualization Manager']
    assert manager['Global Options']['Fixed Frame'] == SETTINGS['frame_id'].default
    (markers,) = [
        d for d in manager['Displays'] if d['Class'] == 'rviz_default_plugins/MarkerArray'
    ]
    topic = markers['Topic']['Value']
    assert PUBLISHED_TYPES[_relative(topic)] == 'visualization_msgs/msg/MarkerArray'
    assert markers['Topic']['Reliability Policy'] == 'Reliable'
    assert set(markers['Namespaces']) == {'balls', 'defect'}  # what the node draws


def test_foxglove_layout_paths_name_published_values():
    layout = json.loads((LAYOUTS / 'foxglove_bearing.json').read_text())
    panels = layout['configById']
    # Every panel referenced by the layout tree exists, and vice versa.
    tree = json.dumps(layout['layout'])
    assert set(re.findall(r'"([A-Za-z0-9]+![a-z]+)"', tree)) == set(panels)
    paths = [panels['Indicator!verdict']['path'], panels['Indicator!faulttype']['path']] + [
        p['value']
        for key, panel in panels.items()
        if key.startswith('Plot!')
        for p in panel['paths']
    ]
    labels = {
        p['value']: p['label']
        for key, panel in panels.items()
        if key.startswith('Plot!')
        for p in panel['paths']
    }
    for path in paths:
        topic, index = re.fullmatch(r'(/[\w/]+)\.position\[(\d+)\]', path).groups()
        relative = _relative(topic)
        assert PUBLISHED_TYPES[relative] == 'sensor_msgs/msg/JointState'
        name = _names(relative)[int(index)]
        label = labels.get(path)
        if label is not None and ('/' in label or label in _names(relative)):
            assert label == name, path
    assert _names('fault')[0] == 'level' and _names('fault')[1] == 'indicator'
    assert labels['/spindle/front/fault.position[2]'].startswith('predicted')
    assert _names('fault')[2] == 'predicted_frequency_hz'
    assert _names('fault')[3] == 'matched_frequency_hz'
    assert _names('stiffness')[12] == 'k_z_z'
    (markers,) = panels['3D!bearing']['topics']
    assert PUBLISHED_TYPES[_relative(markers)] == 'visualization_msgs/msg/MarkerArray'
    assert panels['3D!bearing']['followTf'] == SETTINGS['frame_id'].default
    assert panels['DiagnosticSummary!monitor']['topicToRender'] == '/diagnostics'
    # The verdict colours follow the fault levels the node publishes.
    from acbb_ros.monitor.core import FAULT_LEVELS

    rules = {r['label']: float(r['rawValue']) for r in panels['Indicator!verdict']['rules']}
    assert rules == {name.upper(): value for name, value in FAULT_LEVELS.items()}
    # The fault-type colours follow the codes the node publishes, on the fault_type value.
    from acbb_ros.diagnosis import FAULT_TYPE_CODES

    assert _names('fault')[9] == 'fault_type'
    rules = {r['label']: float(r['rawValue']) for r in panels['Indicator!faulttype']['rules']}
    assert rules == FAULT_TYPE_CODES


def test_plotjuggler_layout_curves_name_published_values():
    root = ET.parse(LAYOUTS / 'plotjuggler_bearing.xml').getroot()
    selected = {t.get('name') for t in root.iter('topic')}
    curves = [c.get('name') for c in root.iter('curve')]
    assert curves
    for curve in curves:
        topic = next(t for t in selected if curve.startswith(t + '/'))
        relative = _relative(topic)
        assert PUBLISHED_TYPES[relative] == 'sensor_msgs/msg/JointState'
        name = curve[len(topic) + 1 :].removesuffix('/position')
        assert name in _names(relative), curve
    for topic in selected:
        assert _relative(topic) in PUBLISHED_TYPES


def test_diagnostic_analyzers_match_the_status_names():
    config = yaml.safe_load((LAYOUTS / 'diagnostic_analyzers.yaml').read_text())
    params = config['analyzers']['ros__parameters']
    groups = {k: v for k, v in params.items() if isinstance(v, dict)}
    assert groups
    launch = (ROOT / 'launch' / 'spindle.launch.xml').read_text()
    for group in groups.values():
        assert group['type'] == 'diagnostic_aggregator/GenericAnalyzer'
        (prefix,) = group['startswith']
        namespace, node = prefix.rsplit('/', 1)
        assert node == NODE_NAME  # statuses are '<namespace>/bearing_monitor: <part>'
        assert f'value="{namespace}"' in launch  # a namespace the launch file starts
