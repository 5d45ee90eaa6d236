# MFPT (Society for Machinery Failure Prevention Technology) bearing fault data
# set, test-rig bearing: 8 balls of 0.235 in, pitch diameter 1.245 in, contact
# angle 0 deg, as published with the data set (whose fault factors BPFO 3.245 x
# and BPFI 4.755 x shaft follow from these figures at 0 deg).
# Inches converted with acbb_ros.units.INCH = 25.4 mm:
#   ball 0.235 in = 5.969 mm, pitch 1.245 in = 31.623 mm.
# Groove radii are NOT published: the typical deep-groove curvatures
# fi = ri/D = 0.52 and fo = ro/D = 0.53 are assumed (3.10388 and 3.16357 mm).
# Material: typical through-hardened bearing steel (not published).
# Radial clearance not published: none given, so alpha0 = 0.
kind: deep_groove
ball_diameter_mm: 5.969
ball_count: 8
pitch_diameter_mm: 31.623
free_contact_angle_deg: 0.0
inner_groove_radius_mm: 3.10388
outer_groove_radius_mm: 3.16357
elastic_modulus_mpa: 2.06e5
poisson_ratio: 0.3
density_kg_m3: 7850.0
