# Harris' 218 angular-contact ball bearing, paper Table 4.
# Ri = 51.3969 mm and Ro = 73.8632 mm in the table are raceway radii; they agree
# with alpha0 = 40 deg (docs/model.md §2). Ro is the outer raceway radius
# used for the defect arc length b = Ro * theta_b. "Pitch radius" 125.2601 mm in
# the table is a pitch diameter.
ball_diameter_mm: 22.225
ball_count: 16
pitch_diameter_mm: 125.2601
free_contact_angle_deg: 40.0
inner_groove_radius_mm: 11.62812
outer_groove_radius_mm: 11.62812
elastic_modulus_mpa: 2.075e5
poisson_ratio: 0.3
density_kg_m3: 7800.0
outer_raceway_radius_mm: 73.8632
