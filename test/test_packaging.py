"""Packaging: package.xml keys, setup.py requirements and data, launch files, pure install.

Pure: no ROS needed (the launch files are parsed, not launched: ``launch`` is not on PyPI).
"""

import ast
import os
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent

#: ROS package keys package.xml may name, and why each is needed. rosdep resolves a
#: ROS package name to the distribution's ros-jazzy-* package.
ROS_PACKAGE_KEYS = {
    'rclpy': 'the nodes',
    'builtin_interfaces': 'Duration of the markers, Time stamps',
    'rcl_interfaces': 'parameter descriptors and set results',
    'lifecycle_msgs': 'the managed monitor (rclpy.lifecycle services)',
    'rosgraph_msgs': 'replay --publish --clock',
    'std_msgs': 'speed, vibration',
    'geometry_msgs': 'load',
    'sensor_msgs': 'the JointState outputs',
    'diagnostic_msgs': '/diagnostics',
    'visualization_msgs': 'markers',
    'ament_index_python': 'share/ lookup of the bundled config',
    'launch': 'launch/*.launch.py',
    'launch_ros': 'launch/*.launch.py (Node, PushRosNamespace)',
    'launch_xml': 'launch/*.launch.xml',
}
#: System keys of rosdistro's rosdep/python.yaml (checked there, Jazzy era) and what uses them.
ROSDISTRO_PYTHON_KEYS = {
    'python3-setuptools': 'setup.py',
    'python3-numpy': 'the model',
    'python3-scipy': 'MFPT .mat files (scipy.io)',
    'python3-yaml': 'config files, bag metadata',
    'python3-matplotlib': 'plots of the CLI and the replay report',
    'python3-pytest': 'tests',
    'python3-pytest-timeout': 'tests (hung ROS tests fail)',
    'python3-hypothesis': 'property tests',
}
#: PyPI-only libraries: rosdistro has no key for them, rosdep/acbb_ros.yaml defines these.
OWN_ROSDEP_FILE = ROOT / 'rosdep' / 'acbb_ros.yaml'
#: install_requires / test extra name -> the package.xml key that installs it.
PIP_TO_ROSDEP = {
    'numpy': 'python3-numpy',
    'scipy': 'python3-scipy',
    'PyYAML': 'python3-yaml',
    'matplotlib': 'python3-matplotlib',
    'mcap': 'python3-mcap-pip',
    'rosbags': 'python3-rosbags-pip',
    'orjson': 'python3-orjson-pip',
    'pytest': 'python3-pytest',
    'pytest-timeout': 'python3-pytest-timeout',
    'hypothesis': 'python3-hypothesis',
    'mcap-ros2-support': 'python3-mcap-ros2-support-pip',
}


def _package_xml():
    return ET.parse(ROOT / 'package.xml').getroot()


def _setup_lists():
    """The module-level list constants of setup.py, evaluated from its AST (no setup() run)."""
    tree = ast.parse((ROOT / 'setup.py').read_text())
    found = {}
    for node in tree.body:
        if isinstance(node, ast.Assign) and isinstance(node.value, (ast.List, ast.Tuple)):
            for target in node.targets:
                if isinstance(target, ast.Name):
                    found[target.id] = ast.literal_eval(node.value)
    return found


def _console_scripts():
    text = (ROOT / 'setup.py').read_text()
    return dict(re.findall(r"'(\w+) = (acbb_ros[\w.]+:\w+)'", text))


def test_every_package_xml_key_is_justified_and_resolvable():
    own = yaml.safe_load(OWN_ROSDEP_FILE.read_text())
    root = _package_xml()
    assert root.get('format') == '3'
    keys = [
        (element.tag, element.text.strip())
        for element in root
        if element.tag.endswith('depend') and element.text
    ]
    assert keys
    for tag, key in keys:
        if key in ROS_PACKAGE_KEYS or key in ROSDISTRO_PYTHON_KEYS:
            continue
        assert key in own, f'<{tag}>{key}: neither a known key nor in {OWN_ROSDEP_FILE.name}'
        for platform in ('debian', 'ubuntu'):
            assert own[key][platform]['pip']['packages'], (key, platform)
    assert len({k for _, k in keys}) == len(keys), 'a key listed twice'
    # Every ROS package the code imports is declared.
    declared = {k for _, k in keys}
    imported = set()
    for path in (ROOT / 'acbb_ros').rglob('*.py'):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                imported.update(alias.name.split('.')[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                imported.add(node.module.split('.')[0])
    assert (imported & set(ROS_PACKAGE_KEYS)) - declared == set()


def test_pure_requirements_match_package_xml_and_base_txt():
    lists = _setup_lists()
    declared = {e.text.strip() for e in _package_xml() if e.tag.endswith('depend')}
    for name in lists['PURE_REQUIREMENTS'] + lists['TEST_REQUIREMENTS']:
        assert PIP_TO_ROSDEP[name] in declared, name
    base = [
        line.strip()
        for line in (ROOT / 'requirements' / 'base.txt').read_text().splitlines()
        if line.strip() and not line.startswith('#')
    ]
    ros = [r for r in base if r.startswith('ros-')]
    assert sorted(lists['ROS_REQUIREMENTS']) == sorted(ros)
    assert all(r.startswith('ros-jazzy-') for r in ros)  # unprefixed ros-* is a newer distro
    # Names only: base.txt may bound a version (matplotlib<3.11), the pins are constraints.txt's.
    pure = sorted(
        re.split(r'[<>=!~;\s]', r, maxsplit=1)[0].lower() for r in base if not r.startswith('ros-')
    )
    assert sorted(r.lower() for r in lists['PURE_REQUIREMENTS'] + ['mcap-ros2-support']) == sorted(
        pure
    )
    pinned = (ROOT / 'requirements' / 'constraints.txt').read_text().lower()
    for name in lists['PURE_REQUIREMENTS'] + lists['TEST_REQUIREMENTS']:
        assert f'\n{name.lower()}==' in pinned, f'{name} is not pinned in constraints.txt'


LAUNCH = ROOT / 'launch'


def _xml_nodes(path):
    return [(n.get('pkg'), n.get('exec'), n.get('name')) for n in ET.parse(path).iter('node')]


def _python_nodes(path):
    """(package, executable, name) of every launch_ros Node(...) call in a Python launch file."""
    tree = ast.parse(path.read_text(), filename=str(path))
    compile(tree, str(path), 'exec')
    constants = {
        t.id: n.value.value
        for n in tree.body
        if isinstance(n, ast.Assign) and isinstance(n.value, ast.Constant)
        for t in n.targets
        if isinstance(t, ast.Name)
    }
    nodes = []
    for call in ast.walk(tree):
        if isinstance(call, ast.Call) and getattr(call.func, 'id', None) == 'Node':
            kw = {
                k.arg: (
                    k.value.value
                    if isinstance(k.value, ast.Constant)
                    else constants.get(getattr(k.value, 'id', None))
                )
                for k in call.keywords
            }
            nodes.append((kw['package'], kw['executable'], kw['name']))
    return nodes


def test_launch_files_name_installed_executables_and_files():
    scripts = _console_scripts()
    pairs = [
        ('monitor.launch.xml', 'monitor.launch.py'),
        ('spindle.launch.xml', 'spindle.launch.py'),
    ]
    for xml_name, py_name in pairs:
        assert (LAUNCH / xml_name).exists() and (LAUNCH / py_name).exists()
    xml_nodes = _xml_nodes(LAUNCH / 'monitor.launch.xml')
    assert sorted(xml_nodes) == sorted(_python_nodes(LAUNCH / 'monitor.launch.py'))
    assert {exe for _, exe, _ in xml_nodes} == {
        'bearing_monitor',
        'bearing_monitor_managed',
        'bearing_rig',
    }
    for package, executable, _ in xml_nodes:
        assert package == 'acbb_ros' and executable in scripts
    # Every share file a launch file names is shipped: config/*.yaml, launch/*.
    for path in LAUNCH.glob('*.launch.*'):
        for relative in re.findall(r"\)/((?:config|launch)/[\w./]+)", path.read_text()):
            assert (ROOT / relative).exists(), f'{path.name} names {relative}'
        for relative in re.findall(r"'(config|launch)', '([\w.]+)'", path.read_text()):
            assert (ROOT / relative[0] / relative[1]).exists(), f'{path.name} names {relative}'
    # The XML arguments and the Python ones are the same.
    for xml_name, py_name in pairs:
        xml_args = {
            a.get('name')
            for a in ET.parse(LAUNCH / xml_name).iter('arg')
            if a.get('default') is not None
        }
        py_args = set(
            re.findall(r"DeclareLaunchArgument\(\s*'(\w+)'", (LAUNCH / py_name).read_text())
        )
        assert xml_args == py_args, xml_name
    spindle = ET.parse(LAUNCH / 'spindle.launch.xml')
    namespaces = [
        a.get('value')
        for inc in spindle.iter('include')
        for a in inc.iter('arg')
        if a.get('name') == 'namespace'
    ]
    assert namespaces == ['/spindle/front', '/spindle/rear']


def test_setup_installs_the_launch_files_and_layouts_to_share():
    text = (ROOT / 'setup.py').read_text()
    assert "'/launch', sorted(glob('launch/*.launch.*'))" in text
    lists = _setup_lists()
    for pattern in ('*.rviz', '*.json', '*.xml', '*.yaml'):
        assert pattern in lists['CONFIG_PATTERNS']
    prefix = os.environ.get('VIRTUAL_ENV') or sys.prefix
    installed = Path(prefix) / 'share' / 'acbb_ros' / 'launch'
    if not installed.exists():
        pytest.skip('acbb_ros is not installed into this environment')
    # (pip byte-compiles the .py launch files into a __pycache__ beside them.)
    assert sorted(p.name for p in installed.glob('*.launch.*')) == sorted(
        p.name for p in LAUNCH.glob('*.launch.*')
    )


BLOCK_ROS = """
import sys
class NoRos:
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in {'rclpy', 'std_msgs', 'rcl_interfaces'}:
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
sys.meta_path.insert(0, NoRos())
from acbb_ros.cli import nodes
sys.exit(getattr(nodes, sys.argv[1])())
"""


@pytest.mark.parametrize(
    'script', ['bearing_monitor', 'bearing_rig', 'bearing_monitor_managed', 'bearing_monitor_host']
)
def test_node_scripts_without_ros_name_the_ros_extra(script):
    # rclpy made unimportable, as in a `pip install .` without the [ros] extra.
    result = subprocess.run(
        [sys.executable, '-c', BLOCK_ROS, script],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert result.returncode == 1, result.stderr
    assert 'pip install ".[ros]"' in result.stderr
    assert script in result.stderr and 'Traceback' not in result.stderr


@pytest.mark.slow
def test_pure_pip_install_in_a_fresh_venv(tmp_path):
    """``pip install .`` without ROS: the model, the CLI and the offline replay work."""
    venv = tmp_path / 'venv'
    subprocess.run([sys.executable, '-m', 'venv', str(venv)], check=True)
    python = venv / 'bin' / 'python'
    env = {k: v for k, v in os.environ.items() if not k.startswith(('AMENT', 'ROS', 'PYTHON'))}
    env.pop('VIRTUAL_ENV', None)
    env['PATH'] = f'{venv / "bin"}{os.pathsep}{env.get("PATH", "")}'
    subprocess.run(
        [
            str(python),
            '-m',
            'pip',
            'install',
            '--quiet',
            '-c',
            str(ROOT / 'requirements' / 'constraints.txt'),
            str(ROOT),
        ],
        check=True,
        env=env,
        timeout=900,
    )
    probe = subprocess.run(
        [str(python), '-c', 'import importlib.util as u; print(u.find_spec("rclpy"))'],
        capture_output=True,
        text=True,
        env=env,
        check=True,
    )
    assert probe.stdout.strip() == 'None'  # really without ROS
    # The wheel's compiled part: the Newton kernel built by the install, and used.
    kernel = subprocess.run(
        [
            str(python),
            '-c',
            'from acbb_ros.model.kernel import load_library, resolve; '
            'print(load_library()[1], resolve("auto"))',
        ],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        check=True,
    )
    assert kernel.stdout.split() == ['None', 'compiled'], kernel.stdout + kernel.stderr
    solve = subprocess.run(
        [str(venv / 'bin' / 'acbb'), 'solve', '--bearing', 'b218', '--fz', '4450', '--json'],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
    )
    assert solve.returncode == 0, solve.stderr
    assert '"converged": true' in solve.stdout
    replay = subprocess.run(
        [
            str(venv / 'bin' / 'acbb'),
            'replay',
            str(ROOT / 'bags' / 'healthy'),
            '--out',
            str(tmp_path / 'out'),
        ],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
    )
    assert replay.returncode == 0, replay.stderr
    assert (tmp_path / 'out' / 'healthy' / 'bag' / 'metadata.yaml').exists()
    monitor = subprocess.run(
        [str(venv / 'bin' / 'bearing_monitor')], capture_output=True, text=True, env=env
    )
    assert monitor.returncode == 1 and 'pip install ".[ros]"' in monitor.stderr


#: What an sdist is built from (a copy: setuptools writes build/ and egg-info beside it).
SDIST_INPUTS = (
    'acbb_ros',
    'config',
    'docs',
    'launch',
    'resource',
    'package.xml',
    'setup.py',
    'setup.cfg',
    'MANIFEST.in',
)
KERNEL_SOURCE = 'acbb_ros/model/_newton_kernel.c'


def test_the_kernel_source_is_declared_for_the_sdist_and_the_build():
    lists_text = (ROOT / 'setup.py').read_text()
    assert f"KERNEL_SOURCE = '{KERNEL_SOURCE}'" in lists_text
    assert 'ext_modules=[kernel_extension()]' in lists_text
    manifest = (ROOT / 'MANIFEST.in').read_text().splitlines()
    assert f'include {KERNEL_SOURCE}' in manifest
    assert (ROOT / KERNEL_SOURCE).is_file()


@pytest.mark.slow
def test_the_sdist_carries_the_kernel_source_and_its_wheel_the_library(tmp_path):
    """``setup.py sdist`` ships the C source; a wheel built from that sdist has the library."""
    import tarfile
    import zipfile

    tree = tmp_path / 'tree'
    tree.mkdir()
    ignore = shutil.ignore_patterns('__pycache__', '*.pyc', '*.so', '*.pyd')
    for name in SDIST_INPUTS:
        source = ROOT / name
        if source.is_dir():
            shutil.copytree(source, tree / name, ignore=ignore)
        else:
            shutil.copy2(source, tree / name)
    dist = tmp_path / 'dist'
    subprocess.run(
        [sys.executable, 'setup.py', '-q', 'sdist', '-d', str(dist)],
        cwd=tree,
        check=True,
        capture_output=True,
        timeout=300,
    )
    (archive,) = dist.glob('*.tar.gz')
    with tarfile.open(archive) as tar:
        names = tar.getnames()
    assert any(name.endswith('/' + KERNEL_SOURCE) for name in names), names
    wheels = tmp_path / 'wheels'
    subprocess.run(
        [
            sys.executable,
            '-m',
            'pip',
            'wheel',
            '--quiet',
            '--no-deps',
            '--no-build-isolation',
            '-w',
            str(wheels),
            str(archive),
        ],
        check=True,
        capture_output=True,
        timeout=600,
    )
    (wheel,) = wheels.glob('*.whl')
    assert not wheel.name.endswith('-none-any.whl')  # a platform wheel: it has a compiled part
    with zipfile.ZipFile(wheel) as contents:
        libraries = [n for n in contents.namelist() if '/_newton_kernel' in n]
    assert len(libraries) == 1 and libraries[0].startswith('acbb_ros/model/_newton_kernel')
    assert not libraries[0].endswith('.c')
