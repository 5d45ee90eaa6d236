# FAG B7014AC spindle bearing, paper Table 1.
# The table's Ri = 38.5 and Ro = 51 mm equal Dm/2 -/+ D/2 (zero clearance), which
# contradicts alpha0 = 25 deg; alpha0 and Dm are used directly and the raceway
# radius defaults to Dm/2 + D/2, equal to the table's Ro (docs/model.md §2).
ball_diameter_mm: 12.5
ball_count: 19
pitch_diameter_mm: 89.5
free_contact_angle_deg: 25.0
inner_groove_radius_mm: 6.54
outer_groove_radius_mm: 6.54
elastic_modulus_mpa: 2.06e5
poisson_ratio: 0.3
density_kg_m3: 7850.0
