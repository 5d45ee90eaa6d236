# 6206 deep-groove ball bearing (30 x 62 x 16 mm, ISO 15 dimensions).
# Ball set: 9 balls of 3/8 in = 9.525 mm, the figures commonly quoted for the
# 6206 in the vibration-analysis literature; NOT checked against a
# manufacturer's drawing (catalogues do not publish the ball set), so treat
# them as typical, not as a particular make.
# Pitch diameter: the mean of bore and outside diameter, (30 + 62)/2 = 46 mm,
# the usual estimate where no figure is published.
# Groove radii NOT published: typical curvatures fi = 0.52, fo = 0.53 assumed
# (ri = 4.953, ro = 5.04825 mm). Radial clearance: none given (alpha0 = 0).
# Material: typical bearing steel.
kind: deep_groove
ball_diameter_mm: 9.525
ball_count: 9
pitch_diameter_mm: 46.0
inner_groove_radius_mm: 4.953
outer_groove_radius_mm: 5.04825
elastic_modulus_mpa: 2.06e5
poisson_ratio: 0.3
density_kg_m3: 7850.0
