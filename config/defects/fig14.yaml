# Bundled default defect: the paper's Figure 14 case (b218, "influence of the
# defect radial depth H"): a symmetric spall (L = 0, αβ = 0) of axial width
# a = 3 mm and angular length θb = 4° centred at 270° on the outer raceway.
#
# H = 0.05 mm is one of the depths Figure 14 sweeps.  With a = 3 mm the ball
# would bridge the width at h_a = 101.7 µm (docs/model.md §10.5), so at this depth
# the drop is depth-limited: h rises along the edges and sits on a platform
# h = H = 50 µm between θa = 0.817° and θb − θa (docs/model.md §10.2, §10.5).
#
# Keys and units are those of acbb_ros.model.defect.defect_from_mapping; offset_mm
# and deflection_deg are optional and spelled out here for clarity.
center_azimuth_deg: 270.0
axial_width_mm: 3.0
angular_length_deg: 4.0
depth_mm: 0.05
offset_mm: 0.0
deflection_deg: 0.0
