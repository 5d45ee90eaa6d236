"""
acbb_ros: what a bearing with a localized outer-raceway defect should look like, live on ROS 2.

The package is layered; a module imports only from its own layer or the ones
above it in this table, and only ``ros/`` imports ROS (``test/test_layers.py``
checks both):

=================  ==============================================================  ====
folder             responsibility                                                  ROS?
=================  ==============================================================  ====
(top level)        ``errors``, ``units`` (the edge conversions), ``checks``,       no
                   ``paths`` (bundled configuration)
``model/``         bearing and defect YAML, modelling options, Hertz contact,      no
                   kinematics, ball equations, the 5-DOF solver, signature,
                   results (JSON/CSV), plots
``bag/``           rosbag2/MCAP writer, reader, salvage, CDR encoding              no
``diagnosis/``     envelope spectrum, kurtogram, order tracking, fault, size       no
``monitor/``       ``MonitorCore`` (the per-cycle logic), input checks,            no
                   settings, the topic/type contract
``sim/``           the simulated rig's signals and schema, sample bags             no
``replay/``        the monitor over recorded bags: engine, report, fleets          no
``ros/``           the nodes (``bearing_monitor``, ``bearing_rig``), recording     yes
                   attachment, ``replay --publish``, topic tools
``cli/``           the ``acbb`` command (imports ``ros/`` only for the             no*
                   subcommands that need it)
=================  ==============================================================  ====

The model from Python::

    import acbb_ros as acbb
    model = acbb.BearingModel(acbb.load_bearing('b218'), acbb.load_defect('fig14'))
    solution = model.solve(acbb.Load(fx=200.0, fy=200.0, fz=1000.0), speed=2000 * acbb.RPM)
    print(solution.converged, solution.force_outer, solution.stiffness[0, 0])

Conventions: SI inside (m, rad, N, N m, s, rad/s); catalogue units (mm, deg,
MPa, rpm) only in YAML keys that carry the unit in their name and on the
command line, converted once at that edge (:mod:`acbb_ros.units`). Arrays:
leading axis = time step (T), then ball (N); ball 1 sits at azimuth 0 at cage
angle 0. Ring DOF order x, y, z, theta_x, theta_y. Equations are referenced
to ``docs/model.md``.

The names below are imported on first use, so ``import acbb_ros`` costs
almost nothing and imports neither scipy nor ROS.
"""

import importlib

from acbb_ros.version import __version__

#: Public name -> module that defines it.
_EXPORTS = {
    'Bearing': 'acbb_ros.model.bearing',
    'load_bearing': 'acbb_ros.model.bearing',
    'Defect': 'acbb_ros.model.defect',
    'load_defect': 'acbb_ros.model.defect',
    'ModelOptions': 'acbb_ros.model.options',
    'BearingModel': 'acbb_ros.model.solver',
    'Load': 'acbb_ros.model.solver',
    'Solution': 'acbb_ros.model.solver',
    'Sweep': 'acbb_ros.model.solver',
    'SolveStatus': 'acbb_ros.model.solver',
    'diagnose': 'acbb_ros.diagnosis.fault',
    'DiagnosisConfig': 'acbb_ros.diagnosis.fault',
    'Diagnosis': 'acbb_ros.diagnosis.fault',
    'FaultOrders': 'acbb_ros.diagnosis.hypotheses',
    'AcbbError': 'acbb_ros.errors',
    'ConfigError': 'acbb_ros.errors',
    'ReplayError': 'acbb_ros.errors',
    'RecordingError': 'acbb_ros.bag.writer',
    'RPM': 'acbb_ros.units',
    'MM': 'acbb_ros.units',
}

__all__ = sorted(_EXPORTS) + ['__version__']


def __getattr__(name):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
