# RPF7039 spindle bearing, paper Table 2 (45 mm bore, 100 mm OD).
# The table's Ri = 22.5 and Ro = 50 mm are bore and outside radii, not raceway
# radii, so they are not used (docs/model.md §2); the outer raceway radius
# defaults to Dm/2 + D/2. "Pitch radius" 72.5 mm is a pitch diameter.
ball_diameter_mm: 17.7
ball_count: 12
pitch_diameter_mm: 72.5
free_contact_angle_deg: 40.0
inner_groove_radius_mm: 9.16
outer_groove_radius_mm: 9.38
elastic_modulus_mpa: 2.06e5
poisson_ratio: 0.3
density_kg_m3: 7850.0
