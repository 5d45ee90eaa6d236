"""acbb_ros: what a bearing with a localized outer-raceway defect should look like, live on ROS 2.

Map of the package (the pure model never imports rclpy or message packages):

==================  ==========================================================  =====
module              responsibility                                              ROS?
==================  ==========================================================  =====
``bearing``         bearing YAML (catalogue units) -> validated ``Bearing`` SI   no
``defect``          defect YAML -> ``Defect``; the drop h of a ball (spec 10)    no
``options``         ``ModelOptions``: the named modelling choices (spec 12)      no
``hertz``           Hertz load-deflection constants, K(cos alpha) tables         no
``kinematics``      outer-raceway-control speeds, FTF/BPFO/BPFI/BSF              no
``solver``          ``BearingModel``: 5-DOF equilibrium, stiffness, sweeps       no
``ball_jacobian``   the per-ball equations and their analytic Jacobian          no
``signature``       stiffness/displacement over one ball passage, harmonics      no
``inputs``          plausibility checks of live speed, load, vibration           no
``vibration``       synthetic accelerometer signal of a defective bearing        no
``diagnosis``       envelope spectrum, kurtogram, order tracking, fault, size    no
``monitor``         ``MonitorCore``: the monitor's per-cycle logic (node, replay) no
``replay``          ``acbb replay``: the monitor offline over recorded bags      no*
``results``         JSON / CSV forms of solutions and sweeps                     no
``plotting``        paper-style figures (matplotlib, Agg)                        no
``cli``             the ``acbb`` command                                         no*
``node``            ``bearing_monitor``: the live monitor                        yes
``rig``             ``bearing_rig``: a simulated test rig                        yes
``recording``       crash-safe rosbag2/MCAP recorder, ``acbb salvage``           yes
``topic_tools``     ``acbb topic list|info|echo|hz`` over the graph API          yes
``demo``            ``acbb demo``: rig + monitor as processes, summary           yes
==================  ==========================================================  =====

(*) ``cli`` imports the ROS-side modules only for the subcommands that need them;
``replay`` imports rclpy only for ``--publish``.

Conventions: SI inside (m, rad, N, N m, s, rad/s); catalogue units (mm, deg,
MPa, rpm) only in YAML keys that carry the unit in their name and on the
command line, converted once at that edge. Arrays: leading axis = time step
(T), then ball (N); ball 1 sits at azimuth 0 at cage angle 0. Ring DOF order
x, y, z, theta_x, theta_y.
"""
