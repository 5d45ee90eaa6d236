# SKF 6203-2RS JEM deep-groove ball bearing (17 x 40 x 12 mm), the fan-end
# bearing of the Case Western Reserve University (CWRU) Bearing Data Center
# test rig. CWRU's bearing page gives ball diameter 0.2656 in and pitch
# diameter 1.122 in; its defect-frequency factors (BPFO 3.0530, BPFI 4.9469 x
# shaft) imply 8 balls at 0 deg. Inches converted with 25.4 mm:
#   ball 0.2656 in = 6.74624 mm, pitch 1.122 in = 28.4988 mm.
# Groove radii are NOT published: the typical curvatures fi = 0.52, fo = 0.53
# are assumed (ri = 3.50804, ro = 3.57551 mm). Radial clearance not published
# (none given, alpha0 = 0). Material: typical bearing steel.
kind: deep_groove
ball_diameter_mm: 6.74624
ball_count: 8
pitch_diameter_mm: 28.4988
inner_groove_radius_mm: 3.50804
outer_groove_radius_mm: 3.57551
elastic_modulus_mpa: 2.06e5
poisson_ratio: 0.3
density_kg_m3: 7850.0
