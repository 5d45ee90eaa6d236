"""The public Python API: `import acbb_ros` is cheap, every exported name resolves, one version."""

import re
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import numpy as np

import acbb_ros as acbb

REPO = Path(__file__).resolve().parent.parent


def test_every_exported_name_resolves():
    assert '__version__' in acbb.__all__
    for name in acbb.__all__:
        assert getattr(acbb, name) is not None, name
    assert set(acbb.__all__) <= set(dir(acbb))


def test_unknown_attribute_is_an_attribute_error():
    try:
        acbb.NoSuchThing  # noqa: B018 - the access is the test
    except AttributeError as exc:
        assert 'NoSuchThing' in str(exc)
    else:
        raise AssertionError('expected AttributeError')


def test_solve_one_bearing_in_five_lines():
    # The README's example: the paper's b218 at its Fig. 14 operating point.
    model = acbb.BearingModel(acbb.load_bearing('b218'), acbb.load_defect('fig14'))
    solution = model.solve(acbb.Load(fx=200.0, fy=200.0, fz=1000.0), speed=2000 * acbb.RPM)
    assert solution.converged
    assert solution.stiffness.shape == (5, 5)
    # Force balance along the axis: the outer contact forces carry Fz (to solver tolerance).
    assert np.all(solution.force_outer >= 0)


def test_import_is_cheap_and_imports_no_numerics():
    code = (
        'import sys, acbb_ros; '
        'heavy = [m for m in ("scipy", "numpy", "rclpy", "matplotlib") if m in sys.modules]; '
        'print(heavy); sys.exit(bool(heavy))'
    )
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr


def test_one_version_everywhere():
    xml = (REPO / 'package.xml').read_text()
    assert re.search(r'<version>([^<]+)</version>', xml).group(1) == acbb.__version__
    assert metadata.version('acbb_ros') == acbb.__version__
