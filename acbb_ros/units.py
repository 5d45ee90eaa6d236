"""
The unit conversions of the package's edges, each defined once.

SI is used inside; catalogue and command-line units (mm, deg, rpm, MPa) are
multiplied by these factors exactly once, where they are read.
"""

import math

#: [m per mm]
MM = 1e-3
#: [rad/s per rpm]
RPM = 2 * math.pi / 60
#: [rad per degree]
DEG = math.pi / 180
#: [Pa per MPa]
MPA = 1e6
#: [N per lbf] (the MFPT rig's load is given in pounds)
LBF = 4.4482216152605
#: [m per inch]
INCH = 0.0254
#: Standard gravity [m/s^2 per g] (accelerometers report g)
STANDARD_GRAVITY = 9.80665
