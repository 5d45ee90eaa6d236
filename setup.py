"""Build script of acbb_ros (ament_python; also plain ``pip install .``).

Configuration files
-------------------
``config/`` (bearings/*.yaml, defects/*.yaml, *.yaml at its top) is shipped
twice, from the one source folder:

* as ROS ``data_files`` under ``share/acbb_ros/config/`` -- where ``colcon``
  users and ``ament_index_python.get_package_share_directory`` expect them;
* as package data of the data-only package ``acbb_ros.bundled_config``, which
  ``package_dir`` maps onto ``config/`` (no copy, no move). The files then
  sit inside the wheel at ``acbb_ros/bundled_config/...``, beside the code,
  so ``acbb_ros.paths.config_dir()`` finds them after a non-editable
  ``pip install .`` under any install scheme, without ``AMENT_PREFIX_PATH``.
  (Not ``acbb_ros/config``: that name belongs to the ``acbb_ros.config``
  module.) From a source checkout ``config_dir()`` uses ``<repo>/config``.

Both lists come from one walk of ``config/``, so a new YAML or subfolder is
picked up without editing this file. Note that setuptools reuses ``build/``:
``tools/setup-env`` builds from a fresh copy of the tree so a removed file
cannot linger in the wheel.

The compiled Newton kernel
--------------------------
``acbb_ros/model/_newton_kernel.c`` is built as a setuptools extension into
``acbb_ros/model/_newton_kernel<EXTENSION_SUFFIX>``: plain C99 without the
Python C API, loaded by ``acbb_ros.model.kernel`` with ctypes (docs/model.md
§9.8). It is optional: where no C compiler works, the build says so and
goes on, and the model solves with numpy (and warns once that it does). The
SHA-256 of the source is compiled in, so that a library built from another
version of the source is refused rather than used (a stale in-place build).
"""

import hashlib
import os
import re
from glob import glob

from setuptools import Extension, find_packages, setup
from setuptools.command.build_ext import build_ext

package_name = 'acbb_ros'
config_package = package_name + '.bundled_config'
config_source = 'config'


#: Files shipped from config/: parameters, bearings, defects (YAML) and the
#: viewer layouts (RViz, Foxglove JSON, PlotJuggler XML).
CONFIG_PATTERNS = ('*.yaml', '*.rviz', '*.json', '*.xml')


def config_tree():
    """Map each folder under config/ (relative, '' for the top) to its shipped files."""
    tree = {}
    for folder, _subfolders, _files in os.walk(config_source):
        relative = os.path.relpath(folder, config_source)
        relative = '' if relative == '.' else relative
        files = sorted(
            path for pattern in CONFIG_PATTERNS for path in glob(os.path.join(folder, pattern))
        )
        if files:
            tree[relative] = files
    return dict(sorted(tree.items()))


tree = config_tree()

#: What ``pip install .`` needs for the model, the CLI and the offline replay
#: (versions: requirements/constraints.txt). No ROS here.
PURE_REQUIREMENTS = ['numpy', 'scipy', 'PyYAML', 'matplotlib', 'mcap', 'rosbags', 'orjson']
#: ``pip install ".[ros]"``: the ROS 2 Jazzy wheels of requirements/base.txt
#: (ros-jazzy-* names only; the [fastrtps] extra is the RMW).
ROS_REQUIREMENTS = [
    'ros-jazzy-rclpy[fastrtps]',
    'ros-jazzy-common-interfaces',
    'ros-jazzy-std-msgs',
    'ros-jazzy-geometry-msgs',
    'ros-jazzy-diagnostic-msgs',
    'ros-jazzy-visualization-msgs',
    'ros-jazzy-sensor-msgs',
]
TEST_REQUIREMENTS = ['pytest', 'hypothesis', 'pytest-timeout', 'mcap-ros2-support']
#: ``pip install ".[foxglove]"``: the monitor's optional Foxglove WebSocket server.
FOXGLOVE_REQUIREMENTS = ['foxglove-sdk']
#: ``pip install ".[fleet]"``: ``acbb replay --scheduler``, bags as tasks on a dask.distributed
#: cluster.
FLEET_REQUIREMENTS = ['distributed']


#: The C source of the Newton kernel (shipped in the sdist, see MANIFEST.in).
KERNEL_SOURCE = 'acbb_ros/model/_newton_kernel.c'
#: ISO C99 (its strict mode: no FMA contraction, so that the kernel rounds as numpy
#: does), optimised (-O3 and unrolled loops: ~20 % faster than -O2, measured; neither
#: reorders floating-point sums); never -ffast-math (the kernel tests for NaN).
KERNEL_FLAGS = ['-std=c99', '-O3', '-funroll-loops']


class BuildPlainC(build_ext):
    """build_ext for shared libraries without the Python C API (no ``PyInit_`` to export)."""

    def get_export_symbols(self, ext):
        return ext.export_symbols

    def build_extensions(self):
        if self.compiler.compiler_type == 'unix':
            for extension in self.extensions:
                extension.extra_compile_args = KERNEL_FLAGS + extension.extra_compile_args
        super().build_extensions()


def kernel_extension():
    """Return the Newton kernel's Extension, its source digest compiled in (module doc)."""
    with open(KERNEL_SOURCE, 'rb') as stream:
        digest = hashlib.sha256(stream.read()).hexdigest()
    return Extension(
        package_name + '.model._newton_kernel',
        sources=[KERNEL_SOURCE],
        define_macros=[('ACBB_KERNEL_SOURCE_SHA256', f'"{digest}"')],
        libraries=['m'] if os.name == 'posix' else [],
        optional=True,
    )


def package_version():
    """Read ``__version__`` from acbb_ros/version.py without importing the package."""
    with open(os.path.join(package_name, 'version.py'), encoding='utf-8') as stream:
        return re.search(r"^__version__ = '([^']+)'", stream.read(), re.M).group(1)


setup(
    name=package_name,
    version=package_version(),
    packages=[package_name] + find_packages(include=[package_name + '.*']) + [config_package],
    package_dir={config_package: config_source},
    package_data={
        config_package: [
            os.path.join(relative, pattern) for relative in tree for pattern in CONFIG_PATTERNS
        ],
    },
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ]
    + [
        (os.path.join('share', package_name, 'config', relative).rstrip('/'), files)
        for relative, files in tree.items()
    ]
    + [('share/' + package_name + '/launch', sorted(glob('launch/*.launch.*')))],
    ext_modules=[kernel_extension()],
    cmdclass={'build_ext': BuildPlainC},
    install_requires=['setuptools'] + PURE_REQUIREMENTS,
    zip_safe=False,
    maintainer='acbb maintainers',
    maintainer_email='acbb-maintainers@example.com',
    description='Angular-contact ball bearing monitoring for ROS 2 Jazzy.',
    license='Apache-2.0',
    extras_require={
        'ros': ROS_REQUIREMENTS,
        'foxglove': FOXGLOVE_REQUIREMENTS,
        'test': TEST_REQUIREMENTS,
        'fleet': FLEET_REQUIREMENTS,
    },
    entry_points={
        'console_scripts': [
            'acbb = acbb_ros.cli.main:console_main',
            # Through acbb_ros.cli.nodes: without ROS they say `pip install ".[ros]"`.
            'bearing_monitor = acbb_ros.cli.nodes:bearing_monitor',
            'bearing_monitor_managed = acbb_ros.cli.nodes:bearing_monitor_managed',
            'bearing_monitor_host = acbb_ros.cli.nodes:bearing_monitor_host',
            'bearing_rig = acbb_ros.cli.nodes:bearing_rig',
        ],
    },
)
