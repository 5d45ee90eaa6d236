# SKF 6205-2RS JEM deep-groove ball bearing (25 x 52 x 15 mm), the drive-end
# bearing of the Case Western Reserve University (CWRU) Bearing Data Center
# test rig. CWRU's bearing page gives 9 balls, ball diameter 0.3126 in and
# pitch diameter 1.537 in (its factors BPFO 3.5848, BPFI 5.4152 x shaft follow
# at 0 deg). Inches converted with 25.4 mm:
#   ball 0.3126 in = 7.94004 mm, pitch 1.537 in = 39.0398 mm.
# Groove radii are NOT published: the typical curvatures fi = 0.52, fo = 0.53
# are assumed (ri = 4.12882, ro = 4.20822 mm). Radial clearance not published
# (none given, alpha0 = 0). Material: typical bearing steel.
kind: deep_groove
ball_diameter_mm: 7.94004
ball_count: 9
pitch_diameter_mm: 39.0398
inner_groove_radius_mm: 4.12882
outer_groove_radius_mm: 4.20822
elastic_modulus_mpa: 2.06e5
poisson_ratio: 0.3
density_kg_m3: 7850.0
