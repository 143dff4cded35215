"""US customary ↔ SI conversion constants (exact definitions; used only at the edges)."""
FT_M = 0.3048                 # international foot
SLUG_KG = 14.5939029          # slug (lbf·s²/ft)
LBF_N = 4.4482216             # pound-force
RANKINE_PER_K = 1.8           # °R = K × 1.8
SLUGFT3_KGM3 = SLUG_KG / FT_M ** 3   # slug/ft³ → kg/m³
PSF_PA = LBF_N / FT_M ** 2           # lbf/ft² → Pa
SLUGFT2_KGM2 = SLUG_KG * FT_M ** 2   # slug·ft² → kg·m²
