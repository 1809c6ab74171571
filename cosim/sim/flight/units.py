"""JSBSim speaks feet, slugs and knots; these convert at the airframe's boundary (and nowhere else)."""

FT_M = 0.3048  # m per ft
LBF_N = 4.4482216152605  # N per lbf
SLUG_KG = 14.593902937  # kg per slug
PSF_PA = 47.880258888889  # Pa per lbf/ft^2
SLUGFT3_KGM3 = 515.378818  # kg/m^3 per slug/ft^3
KT_MPS = 0.514444444  # m/s per knot
