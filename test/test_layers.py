"""The package's layers: imports run only downward, and only ``acbb_ros.ros`` imports ROS.

One test for the whole pure side, in two halves: a static walk of every module's
imports (which catches an import inside a function too), and a fresh interpreter
that imports every pure module and then looks at ``sys.modules``.
"""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import acbb_ros
from acbb_ros.cli.nodes import ROS_MODULES

PACKAGE = Path(acbb_ros.__file__).resolve().parent

# Rank of each layer: a module may import its own layer or a lower one.
# The top-level modules (errors, paths, units, checks, schema) are the base.
LAYERS = {
    '': 0,
    'model': 1,
    'bag': 1,
    'diagnosis': 2,
    'monitor': 3,
    'sim': 4,
    'replay': 4,
    'ros': 5,
    'cli': 6,
}
# Packages that need a ROS installation: the list the node entry points use.
ROS_PACKAGES = set(ROS_MODULES)


def _modules():
    for path in sorted(PACKAGE.rglob('*.py')):
        relative = path.relative_to(PACKAGE)
        if relative.parts[0] == 'bundled_config':
            continue
        layer = relative.parts[0] if len(relative.parts) > 1 else ''
        yield relative, layer, path


def _imports(path):
    """Every module name imported anywhere in ``path`` (absolute form)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f'{path}: relative import (the package uses absolute imports)'
            yield node.module
            if node.module == 'acbb_ros':
                yield from (f'acbb_ros.{alias.name}' for alias in node.names)


def _layer_of(module):
    parts = module.split('.')
    if len(parts) < 2 or parts[1] not in LAYERS:
        return ''
    return parts[1]


def test_layer_table_covers_every_subpackage():
    subpackages = {p.name for p in PACKAGE.iterdir() if (p / '__init__.py').exists()} - {
        'bundled_config'
    }
    assert subpackages == set(LAYERS) - {''}


@pytest.mark.parametrize(
    'relative, layer, path',
    list(_modules()),
    ids=lambda v: str(v) if isinstance(v, Path) and not v.is_absolute() else '',
)
def test_imports_run_downward(relative, layer, path):
    for module in _imports(path):
        top = module.split('.')[0]
        if top in ROS_PACKAGES:
            assert layer == 'ros', (
                f'{relative} imports {module}: only acbb_ros/ros/ may import ROS'
            )
        if top == 'acbb_ros' and module != 'acbb_ros':
            target = _layer_of(module)
            assert LAYERS[target] <= LAYERS[layer], (
                f'{relative} ({layer or "base"}) imports {module} ({target or "base"}), '
                'a higher layer'
            )


def test_pure_side_imports_no_ros_at_run_time():
    pure = [
        ('acbb_ros.' + '.'.join(r.with_suffix('').parts)).removesuffix('.__init__')
        for r, layer, _ in _modules()
        if layer not in ('ros',)
    ]
    code = (
        'import importlib, sys\n'
        f'for name in {pure!r}: importlib.import_module(name)\n'
        f'bad = sorted(m for m in sys.modules if m.split(".")[0] in {sorted(ROS_PACKAGES)!r})\n'
        'print(bad)\nsys.exit(bool(bad))\n'
    )
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
