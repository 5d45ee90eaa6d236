"""Where the bundled configuration (bearings, defects) lives.

The YAML files under the repository's ``config/`` are reachable in three
layouts, tried in this order by :func:`config_dir`:

1. **Installed wheel** (``pip install .``): ``setup.py`` maps ``config/`` to
   the data-only package ``acbb_ros.bundled_config``, so the files sit beside
   this module at ``<site-packages>/acbb_ros/bundled_config/``. This works for
   any install scheme (venv, ``--user``, ``--target``) and needs no
   ``AMENT_PREFIX_PATH``. (It is not called ``acbb_ros/config`` because that
   would shadow, or be shadowed by, the ``acbb_ros.config`` module.)
2. **Source tree** (running from a checkout, or an editable install):
   ``<repo>/config/``, recognised by the ``package.xml`` beside it.
3. **ament share directory** (``colcon build`` / a ROS install, where
   ``setup.py`` also installs ``share/acbb_ros/config``): found through
   ``ament_index_python`` when ``AMENT_PREFIX_PATH`` is set, else under
   ``sys.prefix``.

This module imports neither rclpy nor anything else from ROS at import time.
"""

import os
import sys
from pathlib import Path
from acbb_ros.checks import excerpt
from acbb_ros.errors import ConfigError

#: Longest name or path accepted (Linux PATH_MAX): longer text is not a path.
MAX_PATH_CHARS = 4096

PACKAGE_NAME = 'acbb_ros'

# Subdirectories that identify a configuration directory. Only bearings/:
# git keeps no empty folder and a wheel ships none, so a defects/ without a
# YAML yet must not make a good candidate look absent.
REQUIRED_SUBDIRS = ('bearings',)

_PACKAGE_DIR = Path(__file__).resolve().parent


def _is_config_dir(path):
    return all((path / sub).is_dir() for sub in REQUIRED_SUBDIRS)


def _candidates():
    # 1. Installed as package data, next to this module.
    yield _PACKAGE_DIR / 'bundled_config'
    # 2. Source checkout: <repo>/acbb_ros/paths.py -> <repo>/config, but only
    # when <repo> is really this package's source tree (a stray top-level
    # site-packages/config of some other distribution must not match).
    repo = _PACKAGE_DIR.parent
    if (repo / 'package.xml').is_file():
        yield repo / 'config'
    # 3. ament share directories: the ament resource index's rule (a marker
    # file share/ament_index/resource_index/packages/<name> in a prefix of
    # AMENT_PREFIX_PATH), applied here so the pure side needs no ROS package.
    for prefix in filter(None, os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)):
        share = Path(prefix) / 'share'
        if (share / 'ament_index' / 'resource_index' / 'packages' / PACKAGE_NAME).is_file():
            yield share / PACKAGE_NAME / 'config'
    yield Path(sys.prefix) / 'share' / PACKAGE_NAME / 'config'


def config_dir():
    """
    Return the directory holding the bundled ``bearings/`` and ``defects/``.

    Returns
    -------
    pathlib.Path
        Absolute path of the first candidate (see the module docstring) that
        holds every subdirectory in ``REQUIRED_SUBDIRS``.

    Raises
    ------
    FileNotFoundError
        When no candidate does; the message lists every place looked at.

    """
    tried = []
    for candidate in _candidates():
        if _is_config_dir(candidate):
            return candidate
        tried.append(str(candidate))
    raise FileNotFoundError(
        'no acbb_ros configuration directory (with '
        + ', '.join(f'{sub}/' for sub in REQUIRED_SUBDIRS)
        + ') found; looked in: '
        + '; '.join(tried)
    )


def bundled_or_path(kind, name_or_path):
    """Path of a bundled ``config/<kind>s/<name>.yaml`` or of any existing YAML file.

    A bare name (no '/', no .yaml) picks the bundled file; anything else is a
    path. Raises ConfigError naming ``kind`` and listing the bundled names.
    """
    text = str(name_or_path)
    if len(text) > MAX_PATH_CHARS or '\0' in text:
        raise ConfigError(kind, f'{excerpt(text)} is not a name or a file path')
    folder = config_dir() / f'{kind}s'
    candidate = folder / f'{text}.yaml'
    if '/' not in text and not text.endswith(('.yaml', '.yml')) and candidate.exists():
        return candidate
    path = Path(text)
    if not path.exists():
        bundled = ', '.join(sorted(p.stem for p in folder.glob('*.yaml')))
        raise ConfigError(
            kind, f'{excerpt(text)} is neither a bundled {kind} ({bundled}) nor an existing file'
        )
    return path
